"""The seam of a clip closed into a cycle: measured, and a jump left open.

The references are computed here with numpy on the features the models see and the latent
map's column scales: the closing step ``|(q_0 - q_{n-1}) / c|`` and the largest step
``max_t |(q_{t+1} - q_t) / c|``; the transitions by counting (``n - 1`` for an open clip, ``n``
for a closed one).
"""

import dataclasses
import warnings

import numpy as np
import pytest

import bayes_gpdm  # noqa: F401
from bayes_gpdm.contacts import label_contacts
from bayes_gpdm.errors import BayesGPDMError
from bayes_gpdm.experiment.fit import (
    CompareSettings,
    closure_record,
    fit_models,
    resolve_cyclic,
)
from bayes_gpdm.features.seam import SEAM_FACTOR, Seam, SeamWarning, clip_seam
from bayes_gpdm.motion.deepmimic import load_clip

#: Small settings (two latent dimensions, short rollouts), despiked as by default.
SMALL = CompareSettings(latent_dim=2, num_steps=20)


def _numpy_seam(values, scale):
    q = np.asarray(values, dtype=np.float64) / np.asarray(scale, dtype=np.float64)
    steps = np.sqrt(np.sum((q[1:] - q[:-1]) ** 2, axis=1))
    return float(np.sqrt(np.sum((q[0] - q[-1]) ** 2))), float(steps.max())


def test_clip_seam_against_numpy():
    rng = np.random.default_rng(3)
    # a smooth loop: a circle in two columns, noise in a third; the last frame one step short
    t = np.linspace(0.0, 2 * np.pi, 25, endpoint=False)
    q = np.column_stack([np.cos(t), np.sin(t), 0.01 * rng.standard_normal(25)])
    scale = np.array([0.5, 2.0, 1.0])
    s = clip_seam(q, scale)
    closing, largest = _numpy_seam(q, scale)
    np.testing.assert_allclose([s.closing_step, s.max_step], [closing, largest], rtol=1e-12)
    assert not s.is_jump and s.factor == SEAM_FACTOR == 1.5
    # unscaled: the plain Euclidean distances
    u = clip_seam(q)
    np.testing.assert_allclose(u.closing_step, np.linalg.norm(q[0] - q[-1]), rtol=1e-12)
    # a half circle: it ends opposite where it began (closing step 2, steps ~ 2 pi / 25)
    half = q[:13]
    h = clip_seam(half, scale)
    closing, largest = _numpy_seam(half, scale)
    np.testing.assert_allclose([h.closing_step, h.max_step], [closing, largest], rtol=1e-12)
    assert h.is_jump and h.ratio == pytest.approx(closing / largest)
    # the threshold is strict: exactly 1.5x is not a jump
    line = np.array([[0.0], [1.0], [2.0], [0.5]])  # steps 1, 1, 1.5; closing 0.5
    assert clip_seam(line).max_step == 1.5 and not clip_seam(line).is_jump
    edge = np.array([[0.0], [1.0], [1.5]])  # steps 1, 0.5; closing 1.5 = 1.5 x 1
    assert not clip_seam(edge).is_jump and clip_seam(edge, factor=1.49).is_jump
    # a still clip closes smoothly
    assert not clip_seam(np.zeros((4, 2))).is_jump
    with pytest.raises(BayesGPDMError, match="num_frames >= 2"):
        clip_seam(np.zeros((1, 3)))
    with pytest.raises(BayesGPDMError, match="scale"):
        clip_seam(q, scale[:2])


def test_resolve_cyclic_cases():
    jump, smooth = Seam(2.3, 0.93), Seam(0.874, 0.797)
    with pytest.warns(SeamWarning) as rec:
        assert resolve_cyclic("take.bvh", True, jump)[0] is False
    text = str(rec[0].message)
    assert "'take.bvh'" in text and "2.3" in text and "0.93" in text and "--cyclic" in text
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a smooth loop, an open clip and --no-cyclic are quiet
        assert resolve_cyclic("walk", True, smooth) == (True, f"cyclic: {smooth.describe()}")
        assert resolve_cyclic("take.bvh", False, jump)[0] is False
        assert resolve_cyclic("take.bvh", True, jump, False)[0] is False
        assert resolve_cyclic("take.bvh", False, smooth, True)[0] is True
    # --cyclic keeps a jump closed, and says so
    with pytest.warns(SeamWarning, match=r"'take.bvh' is closed .* as asked \(--cyclic\)"):
        assert resolve_cyclic("take.bvh", False, jump, True)[0] is True


@pytest.fixture(scope="module")
def walk_and_turn():
    """The bundled walk and turn_right0, both marked cyclic (DeepMimic "wrap")."""
    walk, turn = load_clip("walk"), load_clip("walker/turn_right0")
    assert walk.loop and turn.loop
    return walk, turn


@pytest.fixture(scope="module")
def fitted_own(walk_and_turn):
    """Both fitted with each clip's own flag; the warnings they gave."""
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        fm = fit_models(list(walk_and_turn), [label_contacts(m) for m in walk_and_turn], SMALL)
    return fm, [w for w in rec if issubclass(w.category, SeamWarning)]


def test_jump_left_open_smooth_walk_stays_closed(walk_and_turn, fitted_own):
    walk, turn = walk_and_turn
    fm, seam_warnings = fitted_own
    scale = np.asarray(fm.latent_map.scale)
    got = {}
    for c in fm.clips:
        closing, largest = _numpy_seam(c.features.values, scale)
        got[c.name] = closing / largest
        rec = closure_record(c)
        np.testing.assert_allclose([rec["seam_step"], rec["max_step"]], [closing, largest])
        assert rec["cyclic"] is c.cyclic
    # independent numbers: the walk closes within its steps, the turn far beyond
    assert got["walk"] < 1.5 < got["walker/turn_right0"]
    assert [c.cyclic for c in fm.clips] == [True, False]
    assert closure_record(fm.clips[1])["closure"].startswith("open: its closing step")
    # the transitions: the walk's 38 and its wrap, the turn's n - 1 and no wrap
    assert len(fm.unswitched.transitions[0][0]) == 39 + (turn.num_frames - 1)
    assert [len(s) for s in fm.segments] == [40, turn.num_frames]
    # one warning, naming the turn and both of its numbers, and how to force it closed
    assert len(seam_warnings) == 1
    text = str(seam_warnings[0].message)
    turn_clip = fm.clips[1]
    closing, largest = _numpy_seam(turn_clip.features.values, scale)
    assert "'walker/turn_right0'" in text and "--cyclic" in text
    assert f"{closing:.3g}" in text and f"{largest:.3g}" in text


def test_cyclic_true_keeps_a_jump_closed(walk_and_turn):
    walk, turn = walk_and_turn
    with pytest.warns(SeamWarning, match="walker/turn_right0"):
        fm = fit_models(
            [turn], [label_contacts(turn)], dataclasses.replace(SMALL, cyclic=True, latent_dim=1)
        )
    assert fm.clips[0].cyclic and fm.cyclic
    assert len(fm.unswitched.transitions[0][0]) == turn.num_frames  # n - 1 and the wrap
    assert fm.clips[0].seam.is_jump and closure_record(fm.clips[0])["cyclic"] is True
