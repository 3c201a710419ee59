"""The researcher notebooks: paired with their jupytext sources, stored without outputs, and run.

* sync: every ``notebooks/*.ipynb`` has the cells (type and source) of ``jupytext.read`` of its
  percent-format ``.py`` twin, and the ``python3`` kernelspec;
* stripped: no stored outputs or execution counts;
* executed (marker ``notebooks``): each notebook runs end to end with nbclient under the ``ci``
  preset (``BAYES_GPDM_NOTEBOOK_PRESET=ci``), in a fresh kernel of this interpreter, working
  folder and temporary folder inside ``tmp_path`` (``scripts/execute_notebooks.py``, which
  ``make docs`` uses too); no cell may fail, every notebook must draw
  its figures (PNG outputs of the headless inline backend) and write its files (the NetCDF of
  02, the report of 04).
"""

import importlib.util
from pathlib import Path

import jupytext
import nbformat
import pytest

# float64, and XLA_FLAGS / PJRT_NPROC in os.environ, which the notebook kernels inherit
import bayes_gpdm  # noqa: F401

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
# the one way the notebooks are executed, shared with make docs
_spec = importlib.util.spec_from_file_location(
    "execute_notebooks", ROOT / "scripts" / "execute_notebooks.py"
)
execute_notebooks = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(execute_notebooks)
NAMES = (
    "01_walk_switching",
    "02_hyperparameter_posterior",
    "03_latent_trajectory_posterior",
    "04_your_own_data",
)
#: Figures each notebook draws (PNG outputs), at least.
MIN_FIGURES = {
    "01_walk_switching": 5,
    "02_hyperparameter_posterior": 4,
    "03_latent_trajectory_posterior": 3,
    "04_your_own_data": 1,  # and the report's animation (a GIF)
}


def _ipynb(name: str):
    return nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)


def test_every_notebook_is_listed():
    assert sorted(p.stem for p in NOTEBOOKS.glob("*.ipynb")) == sorted(NAMES)
    assert sorted(p.stem for p in NOTEBOOKS.glob("*.py")) == sorted(NAMES)
    readme = (NOTEBOOKS / "README.md").read_text()
    for name in NAMES:
        assert f"{name}.py" in readme and f"{name}.ipynb" in readme


@pytest.mark.parametrize("name", NAMES)
def test_ipynb_matches_its_py_source(name):
    source = jupytext.read(NOTEBOOKS / f"{name}.py")
    stored = _ipynb(name)
    assert [(c.cell_type, c.source) for c in stored.cells] == [
        (c.cell_type, c.source) for c in source.cells
    ], f"{name}.ipynb is out of date: run jupytext --to ipynb notebooks/{name}.py"
    assert stored.metadata["kernelspec"]["name"] == "python3"
    assert source.metadata["kernelspec"]["name"] == "python3"


@pytest.mark.parametrize("name", NAMES)
def test_ipynb_is_stored_without_outputs(name):
    for cell in _ipynb(name).cells:
        if cell.cell_type == "code":
            assert cell.outputs == [], f"{name}: a code cell has stored outputs"
            assert cell.execution_count is None, f"{name}: a code cell has an execution count"


@pytest.mark.parametrize("name", NAMES)
def test_preset_is_read_once_in_a_visible_cell(name):
    cells = [c for c in _ipynb(name).cells if c.cell_type == "code"]
    reading = [i for i, c in enumerate(cells) if "BAYES_GPDM_NOTEBOOK_PRESET" in c.source]
    assert reading == [0], f"{name}: the first code cell alone must read the preset"


def _execute(name: str, tmp_path: Path):
    nb = _ipynb(name)
    return nb, execute_notebooks.execute(nb, preset="ci", work_dir=tmp_path)


def _outputs(nb):
    return [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]


@pytest.mark.notebooks
@pytest.mark.parametrize("name", NAMES)
def test_notebook_runs_under_the_ci_preset(name, tmp_path):
    nb, seconds = _execute(name, tmp_path)
    outputs = _outputs(nb)
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "preset 'ci'" in text
    figures = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(figures) >= MIN_FIGURES[name], f"{name}: {len(figures)} figures"
    if name == "02_hyperparameter_posterior":
        assert list(tmp_path.glob("bayes_gpdm_02_*/walk_unswitched_theta.nc"))
    if name == "04_your_own_data":
        (index,) = tmp_path.glob("bayes_gpdm_04_*/report/index.html")
        folder = index.parent
        for f in ("summary.json", "unswitched.nc", "switched.nc", "animation.gif", "labels.csv"):
            assert (folder / f).is_file(), f
        assert "push" in (folder / "labels.csv").read_text()
        assert any("image/gif" in o.get("data", {}) for o in outputs)
    print(f"{name}: {seconds:.0f} s under the ci preset")
