"""The unswitched-versus-switched experiment, as stages with frozen, typed results.

``fit → sample → predict → score → summarise``: each stage takes the previous stage's result
and returns an immutable one (see the stage modules). :data:`MODELS` names the models compared,
in the order every table and figure shows them.
"""

#: The models of the experiment, in display order: one state (the paper's GPDM) and one GP per
#: contact state with a classifier choosing the state.
MODELS = ("unswitched", "switched")
#: The levels of the posterior predictive, in display order (see
#: :mod:`~bayes_gpdm.experiment.predict`): θ draws, function draws, the full process.
KINDS = ("mean_rollouts", "functions", "simulations")

__all__ = ["KINDS", "MODELS"]
