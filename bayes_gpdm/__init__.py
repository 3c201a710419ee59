"""bayes_gpdm: Bayesian Gaussian-process dynamical models of human motion with contact.

Pipeline: motion (I/O, skeletons) -> features (pose vector q_t) -> latent map -> GP dynamics
(+ contact switching and a GP classifier) -> inference (MCMC) -> posterior predictive -> metrics
-> report. JAX runs in float64 in this library: importing it turns on ``jax_enable_x64``, and
numerical entry points check it (see :func:`bayes_gpdm.config.require_float64`).
"""

import os

# XLA's CPU "concurrency optimized" scheduler (jax 0.10) sometimes deadlocks on programs that mix
# while loops with gradients (the GP classifier's implicit gradient hit it): every XLA thread
# idles and the call never returns. Turn it off unless the user already chose; this only takes
# effect when bayes_gpdm is imported before JAX starts its CPU backend.
_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler"
if _FLAG not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" {_FLAG}=false").strip()

# One thread in XLA's CPU intra-op pool (``PJRT_NPROC``; by default one per core) unless the
# user chose. jaxlib 0.10's batched LAPACK kernels (the Cholesky of a batch of posterior draws)
# split a large batch into tasks on that same pool and block until they finish, while XLA runs
# independent thunks side by side on the pool: when every pool thread is such a waiting kernel,
# nothing is left to run the tasks and the call never returns. The tiny report hung so in
# leave-one-out on the 2-core machine (gdb: both pool threads in ``ParallelBatchMap`` under
# ``lapack_dpotrf_ffi``, several states' factorisations side by side). With one pool thread the
# kernels run their batch inline. Read when JAX creates its CPU client (the first computation).
os.environ.setdefault("PJRT_NPROC", "1")

# JAX's CPU Cholesky and triangular solves call LAPACK through scipy's OpenBLAS, once per small
# matrix (a batch of posterior draws is a loop of such calls). OpenBLAS's own threads make these
# tiny calls slow, catastrophically so on a busy machine (a batch of eight 229 x 229 Cholesky
# factorisations: 5.4 s with 2 threads, 3.7 ms with one, measured on the 2-core dev machine).
# One OpenBLAS thread unless the user chose; effective only if numpy/scipy are not yet loaded.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax  # noqa: E402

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
from .version import __version__  # noqa: E402, F401  (the package version)
