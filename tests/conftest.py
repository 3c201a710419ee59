import sys
from pathlib import Path

import pytest
from hypothesis import settings

sys.path.insert(0, str(Path(__file__).parent))

import bayes_gpdm  # noqa: E402,F401  (turns on float64 as a user's import does)
from bayes_gpdm.motion.deepmimic import list_clips, load_clip  # noqa: E402

# JAX compiles on first call and CI machines are shared: no per-example deadline.
settings.register_profile("bayes_gpdm", deadline=None, max_examples=50)
settings.load_profile("bayes_gpdm")

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="session")
def walk():
    return load_clip("walk")


@pytest.fixture(scope="session")
def run_clip():
    return load_clip("run")


@pytest.fixture(scope="session")
def all_clips():
    return {name: load_clip(name) for name in list_clips()}
