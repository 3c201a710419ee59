"""Importing the package has no side effect on the user's matplotlib: the backend stays theirs.

The check runs in a fresh interpreter (this process has long chosen its backend): it selects the
``svg`` backend, imports every module of ``bayes_gpdm`` (``pkgutil.walk_packages``; the
``__main__`` modules are left out, importing one runs the command line), and prints the backend.
A module calling ``matplotlib.use("Agg")`` at import, as ``report/latent_plot.py`` and
``report/animation.py`` once did, switches it and fails the test.
"""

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
