"""scripts/check_imports.py on tiny fake trees: planted violations flagged, clean code passes."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "check_imports.py"


@pytest.fixture(scope="module")
def check():
    spec = importlib.util.spec_from_file_location("check_imports", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _tree(root: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


CLEAN = {
    "bayes_gpdm/__init__.py": "from .motion import Motion\n",
    "bayes_gpdm/errors.py": "class BayesGPDMError(Exception):\n    pass\n",
    "bayes_gpdm/config.py": "from .errors import BayesGPDMError\n",
    "bayes_gpdm/motion/__init__.py": "from .motion import Motion\n",
    "bayes_gpdm/motion/motion.py": (
        "from ..errors import BayesGPDMError\n"
        "from . import rotations\n"
        "class Motion:\n    __slots__ = ()\n"
        "def _helper():\n    return rotations.turn()\n"
    ),
    "bayes_gpdm/motion/rotations.py": "def turn():\n    return 1\n",
    "bayes_gpdm/report/__init__.py": (
        "import bayes_gpdm.motion.motion as mm\n"
        "from bayes_gpdm import motion\n"
        "def run():\n    from ..config import BayesGPDMError\n    return mm.Motion.__slots__\n"
    ),
    "tests/test_x.py": (
        "from typing import NamedTuple\n"
        "from bayes_gpdm.motion import motion\n"
        "class P(NamedTuple):\n    a: int\n"
        "def test():\n    assert P._fields == ('a',) and motion.Motion.__slots__ == ()\n"
    ),
    "scripts/tool.py": "import bayes_gpdm\nprint(bayes_gpdm.__name__)\n",
}


def test_a_clean_tree_passes(check, tmp_path):
    root = _tree(tmp_path, CLEAN)
    assert check.violations(root) == []
    done = subprocess.run([sys.executable, str(SCRIPT), str(root)], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr


def test_private_imports_and_attributes_are_flagged(check, tmp_path):
    root = _tree(
        tmp_path,
        {
            **CLEAN,
            # a sibling module of the same package still counts
            "bayes_gpdm/motion/io.py": "from .motion import _helper\n",
            "tests/test_y.py": (
                "from bayes_gpdm.motion import motion as m\n"
                "import bayes_gpdm.motion.rotations\n"
                "def test():\n"
                "    m._helper()\n"
                "    bayes_gpdm.motion.rotations._cache\n"
            ),
            "scripts/tool.py": "from bayes_gpdm.motion.motion import _helper as h\n",
        },
    )
    assert check.violations(root) == [
        "bayes_gpdm/motion/io.py:1: private name _helper imported from .motion",
        "tests/test_y.py:4: private name _helper used as m._helper",
        "tests/test_y.py:5: private name _cache used as bayes_gpdm.motion.rotations._cache",
        "scripts/tool.py:1: private name _helper imported from bayes_gpdm.motion.motion",
    ]


def test_upward_imports_and_cycles_are_flagged(check, tmp_path):
    root = _tree(
        tmp_path,
        {
            **CLEAN,
            # motion (layer 1) importing report (layer 13), inside a function: upward, and a cycle
            "bayes_gpdm/motion/rotations.py": (
                "def turn():\n    from ..report import run\n    return run\n"
            ),
            # errors and config share the base layer: allowed one way, a cycle both ways
            "bayes_gpdm/errors.py": (
                "from . import config\nclass BayesGPDMError(Exception):\n    pass\n"
            ),
            # a unit with no layer
            "bayes_gpdm/extra.py": "from .errors import BayesGPDMError\n",
        },
    )
    found = check.violations(root)
    assert found == [
        "bayes_gpdm/extra.py:1: unit extra has no layer in LAYERS",
        "bayes_gpdm/motion/rotations.py:2: upward import: motion (layer 1) imports report "
        "(layer 13)",
        "bayes_gpdm/config.py:1: import cycle between config, errors "
        "(bayes_gpdm/config.py:1; bayes_gpdm/errors.py:1)",
        "bayes_gpdm/motion/rotations.py:2: import cycle between motion, report "
        "(bayes_gpdm/motion/rotations.py:2; bayes_gpdm/report/__init__.py:1)",
    ]
    done = subprocess.run([sys.executable, str(SCRIPT), str(root)], capture_output=True, text=True)
    assert done.returncode == 1 and done.stdout.splitlines() == found


def test_the_layer_table_names_every_unit_of_the_package(check):
    package = SCRIPT.parent.parent / "bayes_gpdm"
    units = {p.stem for p in package.glob("*.py")} | {
        p.parent.name for p in package.glob("*/__init__.py")
    }
    assert units <= set(check.LAYER), units - set(check.LAYER)
