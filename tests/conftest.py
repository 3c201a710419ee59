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


# --------------------------------------------------------------------------- xdist balance
# ``make test`` runs ``pytest -n 2 --dist loadgroup --no-loadscope-reorder``. Each test file is
# one group (one worker runs it whole, so a module's fixtures are built once, as with
# ``--dist loadfile``), except the files in SPLIT, whose tests go to groups of their own where
# no module fixture is shared between them. The groups are handed out longest first (their
# seconds in WEIGHT, measured on the 2-core CI machine; unlisted groups are short and keep
# their order), so that the two workers finish together instead of one waiting on a long file
# handed out last. Without ``--dist loadgroup`` nothing here changes the run.

#: Files whose tests may run apart: test name (before any ``[``) -> its own group.
SPLIT = {
    # each notebook runs in a kernel of its own; the cheap checks stay together
    "tests/test_notebooks.py": lambda name, param: (
        f"notebook-{param}" if name == "test_notebook_runs_under_the_ci_preset" else None
    ),
    # the two-clip report uses none of the file's fixtures
    "tests/test_multiclip.py": lambda name, param: (
        "multiclip-report" if name == "test_report_on_two_clips_with_two_heldout_clips" else None
    ),
    # each walk's point fit and rollouts use none of the file's fixtures
    "tests/test_compare.py": lambda name, param: (
        f"compare-walk-{param}"
        if name == "test_both_models_keep_walking_for_1000_steps_at_the_point_fit"
        else None
    ),
}

#: Seconds of the long groups in a full run on the 2-core machine (2 workers, shared compilation
#: cache): the durations pytest reported for the 1077 s and 1064 s runs of 2026-12-18 (setup and
#: call of the group's slow tests, plus a few seconds for its quick ones); groups without a
#: reported test keep their earlier weight scaled by 0.35, the median ratio of new to old for
#: the groups that have both; only their order matters.
WEIGHT = {
    "tests/test_study.py": 200,
    "tests/test_report.py": 170,  # the report fixture (96-103 s) and the same-seed rebuild
    "tests/test_bench_uncertainty.py": 120,
    "notebook-04_your_own_data": 120,
    "tests/test_multiclip.py": 110,
    "multiclip-report": 85,
    "tests/test_states_cli.py": 62,
    "tests/test_experiment.py": 60,
    "tests/test_docs.py": 60,  # the site's build (11 s) and its Chromium check (32 pages)
    "notebook-03_latent_trajectory_posterior": 55,
    "tests/test_latent_posterior.py": 50,
    "tests/test_seam.py": 45,
    "tests/test_fitc.py": 44,
    "tests/test_classifier_posterior.py": 45,
    "tests/test_predictive_pathwise.py": 66,
    "tests/test_features.py": 65,
    "tests/test_predictive_simulate.py": 56,
    "tests/test_switched.py": 47,
    "notebook-01_walk_switching": 42,
    "tests/test_cli.py": 40,
    "tests/test_bench_speed.py": 39,
    "tests/test_states.py": 38,
    "tests/test_loo_refit.py": 35,
    "tests/test_walks_keep_walking.py": 35,
    "tests/test_emcee_nuts_agree.py": 32,
    "tests/test_sbc.py": 30,
    "tests/test_compare.py": 30,
    "notebook-02_hyperparameter_posterior": 27,
    "compare-walk-walker/0walk_forward": 23,
    "compare-walk-walker/turn_left0": 23,
    "compare-walk-walker/turn_left1": 23,
    "compare-walk-walker/turn_right0": 23,
    "compare-walk-walker/turn_right1": 23,
    "tests/test_classifier.py": 23,
    "tests/test_kinematics.py": 21,
    "tests/test_ensemble.py": 19,
}


def _group(item) -> str:
    path = item.nodeid.split("::", 1)[0]
    split = SPLIT.get(path)
    if split is not None:
        name = getattr(item, "originalname", item.name)
        param = item.callspec.id if hasattr(item, "callspec") else None
        own = split(name, param)
        if own is not None:
            return own
    return path


def pytest_collection_modifyitems(config, items):
    if not getattr(config.option, "loadgroup", False):
        return
    for item in items:
        item.add_marker(pytest.mark.xdist_group(_group(item)))
    first_seen = {}
    for item in items:
        first_seen.setdefault(_group(item), len(first_seen))
    items.sort(key=lambda it: (-WEIGHT.get(_group(it), 0.0), first_seen[_group(it)]))
