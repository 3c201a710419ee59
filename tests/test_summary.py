"""The summary schema: a version, and readers that fail loudly on a missing key."""

import pytest

from bayes_gpdm import BayesGPDMError
from bayes_gpdm.experiment.summary import SCHEMA_VERSION, model_section
from bayes_gpdm.report import verdict


def _summary():
    post = {"median": 0.5, "ci90": [0.4, 0.6]}
    model = {
        "metrics": {
            "simulations": {
                "foot_skating_ratio": post,
                "cycle_persistence": post,
                "diverged": {"mean": 0.0, "median": 0.0, "ci90": [0.0, 0.0]},
            }
        },
        "loo": {"elpd": -1.0, "se": 1.0, "max_k": 0.2, "good_k": 0.7, "reliable": True},
        "diagnostics": {"warnings": []},
    }
    return {"schema_version": SCHEMA_VERSION, "unswitched": model, "switched": dict(model)}


def test_model_section_reads_a_path_and_names_a_missing_key():
    s = _summary()
    assert model_section(s, "switched", "metrics", "simulations", "foot_skating_ratio")["median"]
    with pytest.raises(BayesGPDMError, match="switched/metrics/mean_rollouts"):
        model_section(s, "switched", "metrics", "mean_rollouts")
    with pytest.raises(BayesGPDMError, match="summary has no switched "):
        model_section({"unswitched": {}}, "switched")
    assert model_section({"switched": {"loo": None}}, "switched", "loo") is None


def test_verdict_fails_on_a_renamed_key_instead_of_skipping_the_sentence():
    s = _summary()
    assert verdict.verdict(s)  # a complete summary reads
    del s["switched"]["loo"]  # e.g. a key renamed by a later version
    with pytest.raises(BayesGPDMError, match="switched/loo"):
        verdict.verdict(s)


def test_the_comparison_note_says_how_each_models_refits_were_done():
    from bayes_gpdm.report.page import refits_sentence

    assert refits_sentence({"unswitched": {"loo": {"refitted": []}}}) == ""
    text = refits_sentence(
        {
            "unswitched": {"loo": {"refitted": [3, 1, 2], "importance": [3, 1]}},
            "switched": {"loo": {"refitted": [5], "importance": [5]}},
        }
    )
    assert "unswitched 3 (2 by importance sampling, 1 by MCMC refit)" in text
    assert "switched 1 (1 by importance sampling, 0 by MCMC refit)" in text
