"""Report colours designed in CAM16-UCS and checked under simulated colour blindness.

Every colour is designed in **CAM16-UCS** (Li et al. 2017), a perceptually uniform space with
coordinates ``(J', a', b')``: lightness ``J'`` in ``[0, 100]``, chroma ``M' = |(a', b')|`` and hue
angle ``h = atan2(b', a')`` in degrees, under colour-science's default sRGB viewing conditions
(64 lux ambient, 80 cd/m², D65 white). The colour difference of two colours is the Euclidean
distance there (``colour.difference.delta_E_CAM16UCS``)::

    ΔE(c₁, c₂) = ‖(J'₁, a'₁, b'₁) - (J'₂, a'₂, b'₂)‖₂

**Colour-vision deficiency (CVD).** A dichromat sees a colour as
``rgb_sim = clip(M_d · rgb_lin, 0, 1)``, with ``rgb_lin`` the *linear* sRGB values and ``M_d``
Machado et al.'s (2009) matrix at severity 1.0 (full protanopia, deuteranopia, tritanopia;
``colour.blindness.matrix_cvd_Machado2009``; colour-science warns that its tritan matrices are an
approximation, a "shift" model rather than a true tritanopia model). A palette's worst case is
the smallest pairwise ΔE over the four visions ``VISIONS`` (normal plus the three dichromacies),
computed on the 8-bit hex colours actually drawn.

**Contact-state colours** (:func:`state_palette`, :func:`state_colours`). ``n`` colours at equal
chroma ``M'`` and evenly spaced hues ``h_k = h₀ + 360·k/n``; the rotation ``h₀`` is chosen on a
0.5° grid to maximise the worst-case ΔE, and the chroma is the largest that keeps *every* colour
inside the sRGB gamut (linear sRGB in [0, 1] before any clipping). For ``n ≤ 4`` all colours have
the same lightness ``J' = STATE_LIGHTNESS``. At one lightness a dichromat sees (roughly) a single
chromatic axis, so five or more equal-lightness hues crowd onto a line: the best equal-lightness
rotation for five states reaches only ΔE ≈ 6 under deuteranopia and tritanopia, not a useful
separation. For ``n ≥ 5`` the lightness therefore alternates
``J'_k = J' + s·(+1, -1, +1, -1, …, 0 for odd n)`` around the hue circle with the documented
spread ``s = STATE_LIGHTNESS_SPREAD`` (``h₀`` is then searched over the whole circle, which covers
every cyclic shift of that pattern).

**Stated minimum.** Every state palette of up to six states, and the model pair, has worst-case
ΔE ≥ ``MIN_DELTA_E`` = 12 under all four visions; the functions raise
:class:`~bayes_gpdm.errors.BayesGPDMError` when a design misses its minimum. Measured with the
defaults (J' = 65, 8-bit hex): 2 states 51.4, 3 states 21.9, 4 foot states 13.9 (all three at
equal lightness), 5 states 15.9 and 6 states 15.1 (lightness spread ±10); the model pair 41.3.
The neutral grey and the model pair also stay ≥ ``MIN_DELTA_E`` from the foot colours. For
reference, ΔE ≈ 1 is about one just-noticeable difference in CAM16-UCS, and matplotlib's default
first four colours (tab10 blue, orange, green, red) fail the minimum: ΔE 5.0 under deuteranopia
and 1.3 under protanopia.

**Stable colours.** :func:`state_colours` is what every figure calls. The four foot states
``FOOT_STATES`` always get the colours of one fixed four-colour design (whatever subset or order of
them an alphabet holds), with left and right on opposite hues. Any other alphabet is designed from
its names *sorted*, so its colours depend on its set of names, never on their order.

**Other colours.** :func:`neutral_colour` is an sRGB grey at ``J' = NEUTRAL_LIGHTNESS`` for
unlabelled or model-only traces; :func:`model_colours` gives the two models a darker pair (J' =
``MODEL_LIGHTNESS``) that reads over the state-coloured points; :func:`sequential_ramp` is a
constant-hue ramp with strictly decreasing lightness (light to dark) for uncertainty bands, and
:func:`quantile_band_colours` assigns it to the 5-95 % band, the 25-75 % band and the median.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import colour
import numpy as np

from ..contacts.labels import FOOT_STATES
from ..errors import BayesGPDMError
from ..experiment import LEARNED, MODELS

#: The visions a palette is checked under; the last three are severity-1.0 dichromacies.
VISIONS = ("normal", "protanopia", "deuteranopia", "tritanopia")
with warnings.catch_warnings():  # colour warns that its tritan matrices are an approximation
    warnings.simplefilter("ignore")
    _CVD_MATRICES = {
        v: colour.blindness.matrix_cvd_Machado2009(name, 1.0)
        for v, name in (
            ("protanopia", "Protanomaly"),
            ("deuteranopia", "Deuteranomaly"),
            ("tritanopia", "Tritanomaly"),
        )
    }
#: Stated minimum pairwise ΔE (CAM16-UCS) of every state palette (n ≤ 6) under all VISIONS.
MIN_DELTA_E = 12.0
#: Lightness J' of the contact-state colours.
STATE_LIGHTNESS = 65.0
#: Lightness spread s (J' = STATE_LIGHTNESS ± s, alternating) used for five or more states.
STATE_LIGHTNESS_SPREAD = 10.0
#: Lightness J' of the two model colours (darker than the states: lines drawn over points).
MODEL_LIGHTNESS = 42.0
#: Lightness J' of the neutral grey.
NEUTRAL_LIGHTNESS = 84.0
#: Default hue (degrees, CAM16-UCS) of the sequential ramp: a blue.
DEFAULT_RAMP_HUE = 255.0
#: Default lightness range (light, dark) of the sequential ramp.
DEFAULT_RAMP_LIGHTNESS = (92.0, 35.0)
#: Hue-rotation grid step in degrees.
HUE_STEP = 0.5
#: Order in which the foot states take the hues h₀, h₀+90, h₀+180, h₀+270 (left/right opposite).
_FOOT_HUE_ORDER = ("left", "both", "right", "none")

_SRGB = colour.RGB_COLOURSPACES["sRGB"]


class PaletteDesign(NamedTuple):
    """One designed palette.

    Attributes:
        hex: ``num_colours`` colours as ``"#rrggbb"``.
        jab: designed CAM16-UCS coordinates ``(num_colours, 3)`` (before 8-bit rounding).
        rgb_linear: linear sRGB of ``jab`` ``(num_colours, 3)``, unclipped (all in [0, 1]).
        hues: hue angles in degrees ``(num_colours,)``.
        chroma: the common chroma ``M'``.
        min_delta_e: worst pairwise ΔE of the hex colours per vision in ``VISIONS``.
    """

    hex: tuple[str, ...]
    jab: np.ndarray
    rgb_linear: np.ndarray
    hues: np.ndarray
    chroma: float
    min_delta_e: dict[str, float]


# --- conversions -------------------------------------------------------------------------------


def _quiet(fn):
    """Run a colour-science conversion with its domain warnings off (gamut is checked here)."""

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return fn(*args, **kwargs)

    return wrapped


@_quiet
def jab_to_linear_rgb(jab: np.ndarray) -> np.ndarray:
    """CAM16-UCS ``(..., 3)`` -> linear sRGB ``(..., 3)``, unclipped: J'a'b' -> XYZ -> M·XYZ."""
    xyz = colour.CAM16UCS_to_XYZ(np.asarray(jab, dtype=np.float64))
    return colour.XYZ_to_RGB(xyz, _SRGB, apply_cctf_encoding=False)


@_quiet
def linear_rgb_to_jab(rgb: np.ndarray) -> np.ndarray:
    """Linear sRGB ``(..., 3)`` -> CAM16-UCS ``(..., 3)``: rgb -> XYZ = M_RGB→XYZ·rgb -> J'a'b'."""
    xyz = colour.RGB_to_XYZ(np.asarray(rgb, dtype=np.float64), _SRGB, apply_cctf_decoding=False)
    return colour.XYZ_to_CAM16UCS(xyz)


def linear_rgb_to_hex(rgb: np.ndarray) -> tuple[str, ...]:
    """Linear sRGB ``(n, 3)`` -> ``"#rrggbb"`` (clip, sRGB transfer function, round to 8 bit)."""
    encoded = np.clip(_SRGB.cctf_encoding(np.clip(np.asarray(rgb, np.float64), 0.0, 1.0)), 0, 1)
    codes = np.rint(encoded * 255).astype(int)
    return tuple("#{:02x}{:02x}{:02x}".format(*c) for c in codes)


def hex_to_linear_rgb(colours: Sequence[str]) -> np.ndarray:
    """``"#rrggbb"`` strings -> linear sRGB ``(n, 3)`` (8-bit codes / 255, sRGB decoding)."""
    out = []
    for c in colours:
        s = c[1:] if isinstance(c, str) and c.startswith("#") else None
        if s is None or len(s) != 6 or any(ch not in "0123456789abcdefABCDEF" for ch in s):
            raise BayesGPDMError(f"colour {c!r} is not a hex string '#rrggbb'")
        out.append([int(s[i : i + 2], 16) / 255 for i in (0, 2, 4)])
    return _SRGB.cctf_decoding(np.asarray(out, dtype=np.float64).reshape(-1, 3))


def hex_to_jab(colours: Sequence[str]) -> np.ndarray:
    """``"#rrggbb"`` strings -> CAM16-UCS ``(n, 3)``."""
    return linear_rgb_to_jab(hex_to_linear_rgb(colours))


def colour_hue(colour_hex: str) -> float:
    """CAM16-UCS hue angle ``h = atan2(b', a')`` of one hex colour, in degrees in [0, 360)."""
    _, a, b = hex_to_jab([colour_hex])[0]
    return float(np.degrees(np.arctan2(b, a)) % 360)


def simulate_cvd(rgb: np.ndarray, vision: str) -> np.ndarray:
    """A dichromat's view of linear sRGB ``(..., 3)``: ``clip(M_d · rgb, 0, 1)`` (Machado 2009)."""
    if vision not in VISIONS:
        raise BayesGPDMError(f"unknown vision {vision!r}; expected one of {VISIONS}")
    rgb = np.asarray(rgb, dtype=np.float64)
    if vision == "normal":
        return rgb
    return np.clip(rgb @ _CVD_MATRICES[vision].T, 0.0, 1.0)


def _polar(lightness: np.ndarray, chroma: np.ndarray, hue_deg: np.ndarray) -> np.ndarray:
    """(J', M', h) -> (J', a', b') with a' = M' cos h, b' = M' sin h."""
    h = np.radians(hue_deg)
    lightness, chroma, h = np.broadcast_arrays(lightness, chroma, h)
    return np.stack([lightness, chroma * np.cos(h), chroma * np.sin(h)], axis=-1)


def _in_gamut(rgb: np.ndarray, tol: float = 0.0) -> np.ndarray:
    return np.all((rgb >= -tol) & (rgb <= 1 + tol), axis=-1)


def max_chroma(lightness, hue_deg, *, upper: float = 80.0, iterations: int = 40) -> np.ndarray:
    """Largest chroma M' with (J', M', h) inside the sRGB gamut, by bisection (broadcasts).

    The in-gamut set along one (J', h) ray is taken to be an interval ``[0, M'_max]``; callers
    re-check the gamut of the colours they build.
    """
    lightness, hue_deg = np.broadcast_arrays(
        np.asarray(lightness, float), np.asarray(hue_deg, float)
    )
    lo = np.zeros(lightness.shape)
    hi = np.full(lightness.shape, float(upper))
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        ok = _in_gamut(jab_to_linear_rgb(_polar(lightness, mid, hue_deg)))
        lo = np.where(ok, mid, lo)
        hi = np.where(ok, hi, mid)
    return lo


# --- colour differences ------------------------------------------------------------------------


def _pairwise_min(jab: np.ndarray) -> np.ndarray:
    """Smallest pairwise Euclidean distance over the colour axis ``-2`` of ``(..., n, 3)``."""
    n = jab.shape[-2]
    if n < 2:
        return np.full(jab.shape[:-2], np.inf)
    i, j = np.triu_indices(n, 1)
    return np.linalg.norm(jab[..., i, :] - jab[..., j, :], axis=-1).min(axis=-1)


def min_delta_e_linear(rgb: np.ndarray) -> dict[str, np.ndarray]:
    """Worst pairwise ΔE per vision of linear sRGB palettes ``(..., n, 3)``: ``{vision: (...)}``."""
    return {v: _pairwise_min(linear_rgb_to_jab(simulate_cvd(rgb, v))) for v in VISIONS}


def cvd_report(colours: Sequence[str] | Mapping[str, str]) -> dict[str, float]:
    """Smallest pairwise ΔE (CAM16-UCS) of hex colours under each vision in ``VISIONS``.

    Args:
        colours: hex strings, or a ``{name: hex}`` mapping (its values are used).

    Returns:
        ``{"normal": ΔE_min, "protanopia": …, "deuteranopia": …, "tritanopia": …}``
        (``inf`` for fewer than two colours).
    """
    values = list(colours.values()) if isinstance(colours, Mapping) else list(colours)
    rgb = hex_to_linear_rgb(values)
    return {v: float(d) for v, d in min_delta_e_linear(rgb).items()}


# --- state palettes ----------------------------------------------------------------------------


def _lightness_pattern(n: int, spread: float) -> np.ndarray:
    """``(+s, -s, +s, -s, …)`` around the hue circle, with 0 for the last of an odd ``n``."""
    pattern = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    if n % 2 == 1:
        pattern[-1] = 0.0
    return spread * pattern if n > 1 else np.zeros(1)


@functools.lru_cache(maxsize=64)
def best_design(
    n: int, lightness: float, spread: float, chroma: float | None, hue_step: float
) -> PaletteDesign:
    period = 360.0 if spread > 0 else 360.0 / n  # equal lightness: rotations by 360/n are equal
    offsets = np.arange(0.0, period, hue_step)
    hues = (offsets[:, None] + 360.0 * np.arange(n) / n) % 360  # (num_offsets, n)
    js = np.broadcast_to(lightness + _lightness_pattern(n, spread), hues.shape)
    cmax = max_chroma(js, hues).min(axis=-1)  # common chroma: the smallest in-gamut maximum
    common = cmax if chroma is None else np.minimum(cmax, chroma)
    # step just inside the boundary so that the 8-bit rounding stays in gamut
    common = np.maximum(common - 0.05, 0.0)
    rgb = jab_to_linear_rgb(_polar(js, common[:, None], hues))
    worst = np.min(np.stack(list(min_delta_e_linear(rgb).values())), axis=0)
    best = int(np.argmax(worst))  # first maximum: deterministic
    jab = _polar(js[best], common[best], hues[best])
    rgb_best = jab_to_linear_rgb(jab)
    if not _in_gamut(rgb_best).all():
        raise BayesGPDMError(f"palette of {n} colours left the sRGB gamut (internal error)")
    hexes = linear_rgb_to_hex(rgb_best)
    return PaletteDesign(
        hex=hexes,
        jab=jab,
        rgb_linear=rgb_best,
        hues=hues[best].copy(),
        chroma=float(common[best]),
        min_delta_e=cvd_report(hexes),
    )


def _check_names(states: Sequence[str], what: str) -> tuple[str, ...]:
    if isinstance(states, str):
        raise BayesGPDMError(f"{what} must be a sequence of names, got the string {states!r}")
    names = tuple(states)
    if not names:
        raise BayesGPDMError(f"{what} is empty; expected at least one state name")
    if not all(isinstance(s, str) and s for s in names):
        raise BayesGPDMError(f"{what} must hold non-empty strings, got {list(names)!r}")
    if len(set(names)) != len(names):
        raise BayesGPDMError(f"{what} has repeated names: {list(names)!r}")
    return names


def design_state_palette(
    num_states: int,
    *,
    lightness: float = STATE_LIGHTNESS,
    lightness_spread: float | None = None,
    chroma: float | None = None,
    min_delta_e: float = MIN_DELTA_E,
) -> PaletteDesign:
    """Design ``num_states`` colours of equal chroma and evenly spaced hues (see the module text).

    Args:
        num_states: number of colours (≥ 1).
        lightness: centre lightness J' in (0, 100).
        lightness_spread: alternating lightness offset s; ``None``: 0 for ≤ 4 states, else
            ``STATE_LIGHTNESS_SPREAD``.
        chroma: wanted chroma M'; reduced to the largest common in-gamut chroma when larger.
            ``None``: the largest in gamut.
        min_delta_e: stated minimum of the worst pairwise ΔE over ``VISIONS``.

    Raises:
        BayesGPDMError: bad arguments, or the best design's worst ΔE is below ``min_delta_e``.
    """
    if not isinstance(num_states, int | np.integer) or num_states < 1:
        raise BayesGPDMError(f"num_states must be a positive integer, got {num_states!r}")
    spread = (
        (0.0 if num_states <= 4 else STATE_LIGHTNESS_SPREAD)
        if lightness_spread is None
        else float(lightness_spread)
    )
    if spread < 0:
        raise BayesGPDMError(f"lightness_spread must be >= 0, got {lightness_spread}")
    if not (0 < lightness - spread and lightness + spread < 100):
        raise BayesGPDMError(
            f"lightness {lightness} ± spread {spread} must stay inside (0, 100) (CAM16-UCS J')"
        )
    if chroma is not None and not chroma > 0:
        raise BayesGPDMError(f"chroma must be positive or None, got {chroma}")
    design = best_design(int(num_states), float(lightness), spread, chroma, HUE_STEP)
    worst = min(design.min_delta_e.values())
    if worst < min_delta_e:
        raise BayesGPDMError(
            f"the best {num_states}-colour palette at J'={lightness}±{spread} reaches worst-case "
            f"ΔE {worst:.2f} over {VISIONS}, below the required {min_delta_e}; use fewer states, "
            "a larger lightness_spread or a smaller min_delta_e"
        )
    return design


def state_palette(
    states: Sequence[str],
    *,
    lightness: float = STATE_LIGHTNESS,
    lightness_spread: float | None = None,
    chroma: float | None = None,
    min_delta_e: float = MIN_DELTA_E,
) -> dict[str, str]:
    """``{state: "#rrggbb"}`` for ``states`` in order: state ``k`` takes hue ``h₀ + 360k/n``.

    Keywords as :func:`design_state_palette`. Figures should call :func:`state_colours`, which
    makes the mapping independent of the alphabet's order.
    """
    names = _check_names(states, "states")
    design = design_state_palette(
        len(names),
        lightness=lightness,
        lightness_spread=lightness_spread,
        chroma=chroma,
        min_delta_e=min_delta_e,
    )
    return dict(zip(names, design.hex, strict=True))


@functools.lru_cache(maxsize=1)
def foot_colours() -> dict[str, str]:
    """The fixed colours of the four foot states (left and right on opposite hues)."""
    pal = state_palette(_FOOT_HUE_ORDER)
    return {s: pal[s] for s in FOOT_STATES}


def state_colours(alphabet: Sequence[str]) -> dict[str, str]:
    """The colour of every state of ``alphabet``, the same in every figure: ``{state: hex}``.

    The foot states (any subset of ``FOOT_STATES``, in any order) take :func:`foot_colours`;
    any other alphabet is :func:`state_palette` of its sorted names. The returned dict follows
    ``alphabet``'s order.
    """
    names = _check_names(alphabet, "alphabet")
    if set(names) <= set(FOOT_STATES):
        fixed = foot_colours()
    else:
        fixed = state_palette(sorted(names))
    return {s: fixed[s] for s in names}


#: Candidate hues of the third model's colour (:func:`model_colours`).
LEARNED_CANDIDATES = 6


@functools.lru_cache(maxsize=1)
def model_colours() -> dict[str, str]:
    """``{"unswitched": hex, "switched": hex, "learned": hex}``.

    The two models of every run are a two-colour design at J' = ``MODEL_LIGHTNESS`` (hues
    opposite). The third, shown only with learned states, is the colour of a
    :data:`LEARNED_CANDIDATES`-hue design around that lightness (alternately
    ``STATE_LIGHTNESS_SPREAD`` lighter and darker) that stays farthest (worst pairwise ΔE over
    every vision of ``VISIONS``) from the colours it is drawn beside: the two models', the foot
    states' and the neutral grey. No hue at the models' own lightness stays ``MIN_DELTA_E``
    from all of them (at most 8.9 for 3 to 8 hues), so the third differs in lightness too.
    """
    two = state_palette(MODELS, lightness=MODEL_LIGHTNESS)
    beside = [*two.values(), *foot_colours().values(), neutral_colour()]
    names = tuple(f"hue{k}" for k in range(LEARNED_CANDIDATES))
    candidates = state_palette(names, lightness=MODEL_LIGHTNESS).values()
    third = max(candidates, key=lambda c: min(cvd_report([*beside, c]).values()))
    return two | {LEARNED: third}


@functools.lru_cache(maxsize=1)
def neutral_colour() -> str:
    """An sRGB grey (R = G = B) whose CAM16-UCS lightness is ``NEUTRAL_LIGHTNESS``."""
    lo, hi = 0.0, 1.0
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if linear_rgb_to_jab(np.full(3, mid))[0] < NEUTRAL_LIGHTNESS:
            lo = mid
        else:
            hi = mid
    return linear_rgb_to_hex(np.full((1, 3), 0.5 * (lo + hi)))[0]


# --- sequential ramp ---------------------------------------------------------------------------


def sequential_ramp(
    n: int,
    *,
    hue: float = DEFAULT_RAMP_HUE,
    lightness: tuple[float, float] = DEFAULT_RAMP_LIGHTNESS,
    chroma: float = 30.0,
) -> list[str]:
    """``n`` colours of one hue with lightness falling linearly from ``lightness[0]`` to ``[1]``.

    Colour ``k`` is ``(J'_k, M'_k, h)`` with ``J'_k = L₀ + (L₁ - L₀)·k/(n-1)`` and
    ``M'_k = min(chroma, 0.95·M'_max(J'_k, h))`` (gamut-limited, so pale steps are less saturated).

    Raises:
        BayesGPDMError: ``n < 1``, lightness not strictly decreasing inside (0, 100), or
            ``chroma < 0``.
    """
    if not isinstance(n, int | np.integer) or n < 1:
        raise BayesGPDMError(f"n must be a positive integer, got {n!r}")
    light, dark = (float(x) for x in lightness)
    if not (100 > light > dark > 0):
        raise BayesGPDMError(
            f"lightness must be (light, dark) with 100 > light > dark > 0, got {lightness}"
        )
    if chroma < 0:
        raise BayesGPDMError(f"chroma must be >= 0, got {chroma}")
    return list(designed_ramp(int(n), float(hue) % 360, light, dark, float(chroma)))


@functools.lru_cache(maxsize=64)
def designed_ramp(n: int, hue: float, light: float, dark: float, chroma: float) -> tuple[str, ...]:
    """The colours of :func:`sequential_ramp` (checked arguments), kept per argument set: the
    gamut bisection takes ~0.08 s and a report's figures ask for the same few ramps ~100 times.
    """
    js = np.array([light]) if n == 1 else np.linspace(light, dark, n)
    hues = np.full(n, hue)
    ms = np.minimum(chroma, 0.95 * max_chroma(js, hues))
    return linear_rgb_to_hex(jab_to_linear_rgb(_polar(js, ms, hues)))


def quantile_band_colours(*, hue: float = DEFAULT_RAMP_HUE) -> dict[str, str]:
    """Band colours from a 3-step ramp: ``{"q05_q95": light, "q25_q75": mid, "median": dark}``."""
    light, mid, dark = sequential_ramp(3, hue=hue)
    return {"q05_q95": light, "q25_q75": mid, "median": dark}


def ramp_colormap(
    *, hue: float = DEFAULT_RAMP_HUE, n: int = 256, name: str = "bayes_gpdm_ramp", **kwargs
):
    """A matplotlib ``ListedColormap`` of :func:`sequential_ramp` (light to dark)."""
    from matplotlib.colors import ListedColormap

    return ListedColormap(sequential_ramp(n, hue=hue, **kwargs), name=name)


__all__ = [
    "DEFAULT_RAMP_HUE",
    "FOOT_STATES",
    "MIN_DELTA_E",
    "MODELS",
    "MODEL_LIGHTNESS",
    "NEUTRAL_LIGHTNESS",
    "STATE_LIGHTNESS",
    "STATE_LIGHTNESS_SPREAD",
    "VISIONS",
    "PaletteDesign",
    "colour_hue",
    "cvd_report",
    "design_state_palette",
    "foot_colours",
    "hex_to_jab",
    "model_colours",
    "neutral_colour",
    "quantile_band_colours",
    "ramp_colormap",
    "sequential_ramp",
    "simulate_cvd",
    "state_colours",
    "state_palette",
]
