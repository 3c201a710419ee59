"""pytest at the repository root: the doctests of the package (``--doctest-modules``), and one
JAX compilation cache for the whole run.

``bayes_gpdm/__main__.py`` runs the command line when imported, so it is not collected.

The compilation cache: the suite fits the same small models in many processes (two pytest-xdist
workers, the notebook kernels, the command-line subprocesses), and compiling is most of a small
fit's time. The first process of a run (the xdist controller, or pytest itself without ``-n``)
makes an empty folder and points JAX's persistent compilation cache at it through the
environment, before any JAX computation; every process the run starts inherits it, so a program
compiled once in the run is loaded from the folder by every later process. Every program is
cached (no minimum compile time or size). The folder starts empty on every run (CI measures
from cold) and is removed when the run ends. A ``JAX_COMPILATION_CACHE_DIR`` set by the user is
used as it is and kept.
"""

import os
import shutil
import sys
import tempfile

collect_ignore = ["bayes_gpdm/__main__.py"]

_CACHE_ENV = "JAX_COMPILATION_CACHE_DIR"
#: The cache folder this process made (removed at the end of the run), or None.
_made_cache = None
if _CACHE_ENV not in os.environ:
    _made_cache = tempfile.mkdtemp(prefix="bayes_gpdm-jax-cache-")
    os.environ[_CACHE_ENV] = _made_cache
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
if "jax" in sys.modules:  # imported before this file (a plugin): JAX read its environment already
    import jax

    jax.config.update("jax_compilation_cache_dir", os.environ[_CACHE_ENV])
    jax.config.update(
        "jax_persistent_cache_min_compile_time_secs",
        float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]),
    )
    jax.config.update(
        "jax_persistent_cache_min_entry_size_bytes",
        int(os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"]),
    )


def pytest_unconfigure(config):
    if _made_cache is not None and not hasattr(config, "workerinput"):
        shutil.rmtree(_made_cache, ignore_errors=True)
