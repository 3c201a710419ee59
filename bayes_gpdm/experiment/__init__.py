"""The unswitched-versus-switched experiment, as stages with frozen, typed results.

``fit → sample → predict → score → summarise``: each stage takes the previous stage's result
and returns an immutable one (see the stage modules). :data:`MODELS` names the models every run
compares, :data:`LEARNED` the third one that ``report --states`` adds, in the order every table
and figure shows them (:func:`models_of`).
"""

from collections.abc import Container

#: The models of every run, in display order: one state (the paper's GPDM) and one GP per
#: contact state with a classifier choosing the state.
MODELS = ("unswitched", "switched")
#: The third model, with learned states (``report --states``): the switched GPDM on the learned
#: states' posterior-mode labels instead of the contact states (switched by inference).
LEARNED = "learned"
#: Every model a run can have, in display order.
ALL_MODELS = (*MODELS, LEARNED)
#: The levels of the posterior predictive, in display order (see
#: :mod:`~bayes_gpdm.experiment.predict`): θ draws, function draws, the full process.
KINDS = ("mean_rollouts", "functions", "simulations")


def models_of(container: Container[str]) -> tuple[str, ...]:
    """The names of :data:`ALL_MODELS` that ``container`` has (a summary, a ``models`` mapping),
    in display order.

    >>> models_of({"switched": 1, "unswitched": 2, "learned_states": 3})
    ('unswitched', 'switched')
    >>> models_of({"learned": 0, "switched": 1, "unswitched": 2})
    ('unswitched', 'switched', 'learned')
    """
    return tuple(m for m in ALL_MODELS if m in container)


__all__ = ["ALL_MODELS", "KINDS", "LEARNED", "MODELS", "models_of"]
