"""Importing the package: no side effect on the user's matplotlib backend; the XLA flags it needs.

The backend check runs in a fresh interpreter (this process has long chosen its backend): it
selects the ``svg`` backend, imports every module of ``bayes_gpdm`` (``pkgutil.walk_packages``; the
``__main__`` modules are left out, importing one runs the command line), and prints the backend.
A module calling ``matplotlib.use("Agg")`` at import, as ``report/latent_plot.py`` and
``report/animation.py`` once did, switches it and fails the test.
"""

import os
import subprocess
import sys

SCRIPT = """
import importlib
import pkgutil

import matplotlib

matplotlib.use("svg")
import bayes_gpdm

names = [
    m.name
    for m in pkgutil.walk_packages(bayes_gpdm.__path__, "bayes_gpdm.")
    if not m.name.endswith(".__main__")
]
for name in names:
    importlib.import_module(name)
print(len(names), matplotlib.get_backend())
"""


def test_importing_every_module_keeps_the_matplotlib_backend():
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=300, check=False
    )
    assert done.returncode == 0, done.stderr
    count, backend = done.stdout.split()
    assert int(count) > 50  # every module, report/ included, was imported
    assert backend == "svg"


def _xla_settings_after_import(env_flags: str, nproc: str | None) -> tuple[list[str], str]:
    script = (
        "import os, bayes_gpdm; print(os.environ['XLA_FLAGS']); print(os.environ['PJRT_NPROC'])"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "PJRT_NPROC")}
    if env_flags:
        env["XLA_FLAGS"] = env_flags
    if nproc is not None:
        env["PJRT_NPROC"] = nproc
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120
    )
    assert done.returncode == 0, done.stderr
    flags, threads = done.stdout.strip().splitlines()
    return flags.split(), threads


def test_import_sets_the_xla_cpu_settings_and_keeps_the_users_own():
    # both deadlock workarounds (bayes_gpdm/__init__.py) reach a process that set nothing
    flags, threads = _xla_settings_after_import("", None)
    assert "--xla_cpu_enable_concurrency_optimized_scheduler=false" in flags
    assert threads == "1"  # one XLA intra-op thread: batched LAPACK kernels run inline
    # a user's explicit choice wins, and their other flags are kept
    flags, threads = _xla_settings_after_import(
        "--xla_cpu_enable_concurrency_optimized_scheduler=true --xla_dump_to=/tmp/x", "8"
    )
    assert "--xla_cpu_enable_concurrency_optimized_scheduler=true" in flags
    assert "--xla_cpu_enable_concurrency_optimized_scheduler=false" not in flags
    assert "--xla_dump_to=/tmp/x" in flags
    assert threads == "8"
