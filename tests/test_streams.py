"""Named random streams: fixed numbers, no two streams of a report alike, same seed same numbers."""

import jax
import numpy as np
import pytest

import bayes_gpdm  # noqa: F401
from bayes_gpdm import BayesGPDMError
from bayes_gpdm.experiment.sample import QUICK, PosteriorSettings
from bayes_gpdm.experiment.streams import STREAMS, Streams, canonical_entropy, classifier_stream


def _report_entropies(seed: int, settings: PosteriorSettings) -> dict:
    """Every numpy entropy a report uses: samplers append their ensemble index (see
    ``inference.ensemble``); the draw pickers and the corner plot use the stream itself."""
    st = Streams(seed)
    # with report --states, the third model's (learned) streams too
    samplers = ("emcee/unswitched", "emcee/switched", "emcee/learned")
    samplers += tuple(classifier_stream(m, "emcee") for m in ("switched", "learned"))
    ents = {
        (name, k): st.entropy(name) + [k]
        for name in samplers
        for k in range(settings.num_ensembles)
    }
    pickers = ("draws/unswitched", "draws/switched", "draws/learned", "report/corner")
    pickers += tuple(classifier_stream(m, "draws") for m in ("switched", "learned"))
    for name in pickers:
        ents[(name,)] = st.entropy(name)
    ents[("states",)] = st.entropy("states")
    ents[("arhmm",)] = st.entropy("arhmm")
    return ents


@pytest.mark.parametrize("seed", [0, 1, 7, 2**31 - 1])
@pytest.mark.parametrize("settings", [QUICK, PosteriorSettings()])
def test_no_two_streams_of_a_report_collide(seed, settings):
    ents = _report_entropies(seed, settings)
    canon = {k: canonical_entropy(v) for k, v in ents.items()}
    assert len(set(canon.values())) == len(canon)
    # and the generators they give really differ
    firsts = [np.random.default_rng(v).integers(2**62) for v in ents.values()]
    assert len(set(firsts)) == len(firsts)


def test_canonical_entropy_finds_numpys_trailing_zero_collision():
    # the negative control: hand-numbered [seed, 6] and [seed, 6, 0] are one stream to NumPy
    a, b = [3, 6], [3, 6, 0]
    assert np.random.default_rng(a).random() == np.random.default_rng(b).random()
    assert canonical_entropy(a) == canonical_entropy(b)
    assert canonical_entropy([3, 6, 1]) != canonical_entropy(a)


def test_stream_numbers_are_fixed_and_distinct():
    assert len(set(STREAMS.values())) == len(STREAMS)
    # the experiment's streams keep the numbers of earlier versions (same seed, same numbers)
    assert [STREAMS[n] for n in ("emcee/unswitched", "emcee/switched", "emcee/classifier")] == [
        0,
        1,
        2,
    ]
    assert STREAMS["predictive"] == 3
    assert [STREAMS[f"draws/{m}"] for m in ("classifier", "unswitched", "switched")] == [4, 5, 6]


def test_streams_are_reproducible_and_keys_differ_by_name_and_index():
    a, b = Streams(5), Streams(5)
    assert a.rng("draws/switched").random() == b.rng("draws/switched").random()
    assert a.rng("draws/switched").random() != Streams(6).rng("draws/switched").random()
    keys = [a.key("predictive"), a.key("bench/heldout", 0), a.key("bench/heldout", 1)]
    data = {tuple(np.asarray(jax.random.key_data(k)).ravel()) for k in keys}
    assert len(data) == 3
    assert np.array_equal(
        jax.random.key_data(a.key("predictive")),
        jax.random.key_data(jax.random.fold_in(jax.random.key(5), 3)),
    )
    with pytest.raises(BayesGPDMError, match="unknown random stream"):
        a.rng("no/such/stream")
