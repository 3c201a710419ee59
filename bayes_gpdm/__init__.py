"""bayes_gpdm: Bayesian Gaussian-process dynamical models of human motion with contact.

Pipeline: motion (I/O, skeletons) -> features (pose vector q_t) -> latent map -> GP dynamics
(+ contact switching and a GP classifier) -> inference (MCMC) -> posterior predictive -> metrics
-> report. JAX runs in float64 in this library: importing it turns on ``jax_enable_x64``, and
numerical entry points check it (see :func:`bayes_gpdm.config.require_float64`).
"""

import jax

jax.config.update("jax_enable_x64", True)

from .errors import BayesGPDMError, MotionFileError  # noqa: E402
from .motion import ContactLabels, EndEffector, Motion, Skeleton  # noqa: E402

__all__ = [
    "BayesGPDMError",
    "ContactLabels",
    "EndEffector",
    "Motion",
    "MotionFileError",
    "Skeleton",
]
__version__ = "0.1.0"
