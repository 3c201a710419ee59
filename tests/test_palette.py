"""Palette tests: every separation is recomputed here with colour-science directly (hex -> linear
sRGB -> Machado 2009 -> XYZ -> CAM16-UCS -> delta_E_CAM16UCS), not through the module's helpers."""

import itertools
import warnings

import colour
import numpy as np
import pytest
from matplotlib.colors import ListedColormap, to_rgba

import bayes_gpdm  # noqa: F401  (before any bayes_gpdm module: float64 + XLA flag)
from bayes_gpdm.contacts.labels import FOOT_STATES
from bayes_gpdm.errors import BayesGPDMError
from bayes_gpdm.report import palette

SRGB = colour.RGB_COLOURSPACES["sRGB"]
DEFICIENCY = {
    "protanopia": "Protanomaly",
    "deuteranopia": "Deuteranomaly",
    "tritanopia": "Tritanomaly",
}
J_TOL = 0.5  # 8-bit rounding moves J' by well under half a unit at J' ≈ 40-90
TAB10_FIRST4 = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728"]
RED_GREEN = ["#ff0000", "#00a000"]


def ref_linear(hexes):
    """Hex -> linear sRGB with colour's own hex parser and sRGB decoding."""
    rgb = np.array([colour.notation.HEX_to_RGB(h) for h in hexes])
    return colour.cctf_decoding(rgb, function="sRGB")


def ref_jab(hexes, vision="normal"):
    """CAM16-UCS of hex colours as a dichromat of the given kind sees them."""
    lin = ref_linear(hexes)
    if vision != "normal":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = colour.blindness.matrix_cvd_Machado2009(DEFICIENCY[vision], 1.0)
        lin = np.clip(np.einsum("ij,nj->ni", m, lin), 0.0, 1.0)
    xyz = np.einsum("ij,nj->ni", SRGB.matrix_RGB_to_XYZ, lin)
    return colour.XYZ_to_CAM16UCS(xyz)


def ref_min_delta_e(hexes):
    """{vision: smallest pairwise delta_E_CAM16UCS} over the four visions."""
    out = {}
    for vision in ("normal", *DEFICIENCY):
        jab = ref_jab(hexes, vision)
        out[vision] = min(
            float(colour.difference.delta_E_CAM16UCS(jab[i], jab[j]))
            for i, j in itertools.combinations(range(len(hexes)), 2)
        )
    return out


def ref_hue(jab):
    return np.degrees(np.arctan2(jab[:, 2], jab[:, 1])) % 360


def names(n):
    return [f"s{k}" for k in range(n)]


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_state_palette_meets_stated_minimum_under_all_visions(n):
    hexes = list(state_hexes(n))
    got = ref_min_delta_e(hexes)
    assert set(got) == set(palette.VISIONS)
    for vision, de in got.items():
        assert de >= palette.MIN_DELTA_E, (n, vision, de, hexes)
    # the module's report agrees with the independent recomputation
    mine = palette.cvd_report(hexes)
    for vision in got:
        assert mine[vision] == pytest.approx(got[vision], rel=1e-6)


def state_hexes(n):
    if n == 4:  # the foot states, as every figure gets them
        return palette.state_colours(FOOT_STATES).values()
    return palette.state_palette(names(n)).values()


def test_six_states_still_meet_minimum_and_seven_raise():
    assert min(ref_min_delta_e(list(palette.state_palette(names(6)).values())).values()) >= 12
    with pytest.raises(BayesGPDMError, match="below the required"):
        palette.state_palette(names(7))
    with pytest.raises(BayesGPDMError, match="below the required"):
        palette.state_palette(names(4), min_delta_e=30.0)  # 4 states reach ~14, not 30


@pytest.mark.parametrize("n", [2, 3, 4])
def test_up_to_four_states_share_lightness_and_chroma(n):
    jab = ref_jab(list(state_hexes(n)))
    np.testing.assert_allclose(jab[:, 0], palette.STATE_LIGHTNESS, atol=J_TOL)
    chroma = np.hypot(jab[:, 1], jab[:, 2])
    assert chroma.max() - chroma.min() < 0.6
    assert chroma.min() > 15.0  # chromatic, not greys
    # hues evenly spaced: sorted gaps are all 360/n (to 8-bit rounding)
    gaps = np.diff(np.sort(ref_hue(jab)), append=np.sort(ref_hue(jab))[0] + 360)
    np.testing.assert_allclose(gaps, 360 / n, atol=1.5)


def test_five_states_use_the_documented_lightness_spread():
    jab = ref_jab(list(palette.state_palette(names(5)).values()))
    s = palette.STATE_LIGHTNESS_SPREAD
    want = palette.STATE_LIGHTNESS + s * np.array([1, -1, 1, -1, 0])
    # colours are in hue order h0 + 72k; the pattern is (+s, -s, +s, -s, 0)
    np.testing.assert_allclose(jab[:, 0], want, atol=J_TOL)


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_designs_lie_inside_the_srgb_gamut_before_clipping(n):
    d = palette.design_state_palette(n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        encoded = colour.XYZ_to_sRGB(colour.CAM16UCS_to_XYZ(d.jab))  # no clipping anywhere
    assert np.all(encoded >= 0.0) and np.all(encoded <= 1.0), encoded
    hex_rgb = np.array([colour.notation.HEX_to_RGB(h) for h in d.hex])
    np.testing.assert_allclose(hex_rgb, encoded, atol=0.5 / 255 + 1e-9)


def test_chosen_rotation_beats_every_coarse_rotation_at_its_chroma():
    d = palette.design_state_palette(4)
    best = min(ref_min_delta_e(list(d.hex)).values())
    for h0 in np.arange(0.0, 90.0, 5.0):
        h = np.radians(h0 + 90.0 * np.arange(4))
        jab = np.stack([np.full(4, 65.0), d.chroma * np.cos(h), d.chroma * np.sin(h)], -1)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            enc = colour.XYZ_to_sRGB(colour.CAM16UCS_to_XYZ(jab))
        if np.any(enc < 0) or np.any(enc > 1):
            continue  # not a candidate: out of gamut at this chroma
        hexes = ["#" + "".join(f"{int(round(c * 255)):02x}" for c in row) for row in enc]
        assert min(ref_min_delta_e(hexes).values()) <= best + 0.3, h0


def test_negative_controls_fail_the_stated_minimum():
    """The check can fail: matplotlib's default colours and a red/green pair do, deuteranopia."""
    tab = ref_min_delta_e(TAB10_FIRST4)
    assert tab["normal"] > palette.MIN_DELTA_E  # fine for normal vision ...
    assert tab["deuteranopia"] < palette.MIN_DELTA_E  # ... not for a deuteranope
    assert tab["protanopia"] < palette.MIN_DELTA_E
    rg = ref_min_delta_e(RED_GREEN)
    assert rg["normal"] > 50 and rg["deuteranopia"] < palette.MIN_DELTA_E
    assert palette.cvd_report(TAB10_FIRST4)["deuteranopia"] == pytest.approx(tab["deuteranopia"])


def test_model_pair_and_neutral_stay_apart_from_states_and_each_other():
    models = palette.model_colours()
    assert list(models) == ["unswitched", "switched", "learned"]
    feet = list(palette.foot_colours().values())
    neutral = palette.neutral_colour()
    every = feet + [neutral] + list(models.values())  # the third model's is chosen beside these
    for group in (list(models.values()), feet + [neutral], feet + list(models.values()), every):
        for vision, de in ref_min_delta_e(group).items():
            assert de >= palette.MIN_DELTA_E, (vision, de, group)
    jab = ref_jab(list(models.values()))
    np.testing.assert_allclose(jab[:2, 0], palette.MODEL_LIGHTNESS, atol=J_TOL)
    step = abs(jab[2, 0] - palette.MODEL_LIGHTNESS)  # the third: one lightness step away
    assert step == pytest.approx(palette.STATE_LIGHTNESS_SPREAD, abs=J_TOL)
    r, g, b = colour.notation.HEX_to_RGB(neutral)
    assert r == g == b  # an sRGB grey
    assert ref_jab([neutral])[0, 0] == pytest.approx(palette.NEUTRAL_LIGHTNESS, abs=J_TOL)


def test_sequential_ramp_is_monotone_in_lightness_at_constant_hue():
    ramp = palette.sequential_ramp(7, hue=255.0)
    jab = ref_jab(ramp)
    assert np.all(np.diff(jab[:, 0]) < -5.0)  # strictly darker, by ~9.5 J' a step
    assert jab[0, 0] == pytest.approx(92.0, abs=J_TOL)
    assert jab[-1, 0] == pytest.approx(35.0, abs=J_TOL)
    hue = ref_hue(jab)
    assert np.all(np.abs((hue - 255.0 + 180) % 360 - 180) < 3.0), hue
    other = ref_hue(ref_jab(palette.sequential_ramp(4, hue=30.0)))
    assert np.all(np.abs((other - 30.0 + 180) % 360 - 180) < 3.0), other


def test_quantile_bands_use_ramp_colours_that_stay_apart():
    bands = palette.quantile_band_colours()
    assert list(bands) == ["q05_q95", "q25_q75", "median"]
    assert list(bands.values()) == palette.sequential_ramp(3)
    for vision, de in ref_min_delta_e(list(bands.values())).items():
        assert de >= palette.MIN_DELTA_E, vision
    cmap = palette.ramp_colormap(n=16)
    assert isinstance(cmap, ListedColormap) and cmap.N == 16
    np.testing.assert_allclose(cmap(0), to_rgba(palette.sequential_ramp(16)[0]))


def test_design_is_deterministic():
    first = palette.state_palette(names(5))
    palette.best_design.cache_clear()
    again = palette.state_palette(names(5))
    assert first == again


def test_same_state_same_colour_across_alphabets():
    full = palette.state_colours(FOOT_STATES)
    assert len(set(full.values())) == 4
    for alphabet in (("right", "left"), ("none", "both", "left"), tuple(reversed(FOOT_STATES))):
        got = palette.state_colours(alphabet)
        assert list(got) == list(alphabet)
        assert got == {s: full[s] for s in alphabet}
    # left and right on opposite hues
    h = ref_hue(ref_jab([full["left"], full["right"]]))
    assert abs((h[0] - h[1]) % 360 - 180) < 1.5
    # a user alphabet: the colours depend on the set of names, not their order
    a = palette.state_colours(["push", "pull", "pause"])
    b = palette.state_colours(["pause", "push", "pull"])
    assert a == b and list(b) == ["pause", "push", "pull"]
    assert min(ref_min_delta_e(list(a.values())).values()) >= palette.MIN_DELTA_E


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: palette.state_colours([]), "empty"),
        (lambda: palette.state_colours("left"), "sequence of names"),
        (lambda: palette.state_colours(["a", "a"]), "repeated"),
        (lambda: palette.state_palette(["a", 3]), "non-empty strings"),
        (lambda: palette.design_state_palette(0), "positive integer"),
        (lambda: palette.design_state_palette(3, lightness=95.0, lightness_spread=10), "inside"),
        (lambda: palette.sequential_ramp(0), "positive integer"),
        (lambda: palette.sequential_ramp(3, lightness=(30.0, 80.0)), "light > dark"),
        (lambda: palette.cvd_report(["#12345"]), "hex string"),
        (lambda: palette.simulate_cvd(np.zeros(3), "achromatopsia"), "unknown vision"),
    ],
)
def test_bad_input_raises_with_a_message(call, match):
    with pytest.raises(BayesGPDMError, match=match):
        call()


def test_latent_plot_draws_with_the_palette(tmp_path):
    from PIL import Image

    from bayes_gpdm.report import latent_plot

    rng = np.random.default_rng(3)
    latents = rng.normal(size=(12, 3))
    alphabet = ("right", "left", "both", "none")
    states = np.arange(12) % 4
    rollouts = {"unswitched": latents[:5], "switched": latents[5:]}
    fig = latent_plot.latent_states_figure(latents, states, alphabet, rollouts=rollouts)
    ax = fig.axes[0]
    want = palette.state_colours(alphabet)
    faces = [tuple(c.get_facecolor()[0]) for c in ax.collections]
    assert faces == [to_rgba(want[s]) for s in alphabet]
    lines = {ln.get_label(): ln.get_color() for ln in ax.lines}
    assert lines["unswitched rollout"] == palette.model_colours()["unswitched"]
    assert lines["switched rollout"] == palette.model_colours()["switched"]
    out = latent_plot.plot_latent_states(
        latents, states, alphabet, tmp_path / "latent.png", rollouts=rollouts
    )
    width, height = fig.get_size_inches() * latent_plot.LATENT_DPI
    assert Image.open(out).size == (round(width), round(height))
    assert [p.name for p in tmp_path.iterdir()] == ["latent.png"]


def test_report_package_reexports_the_palette():
    import bayes_gpdm.report as report

    assert report.state_colours is palette.state_colours
    assert set(report.__all__) <= set(palette.__all__)
