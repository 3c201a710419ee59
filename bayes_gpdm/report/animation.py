"""A side-by-side stick-figure animation (GIF) of generated motions.

Each model's world points ``(num_steps, num_points, 3)`` (joints in skeleton order, then end
effectors, as :func:`~bayes_gpdm.kinematics.fk.forward_kinematics` returns them; y up) are drawn
in a side view: the vertical axis is height ``y``; the horizontal axis is the position along the
motion's main direction of travel ``u = (x, z) · d̂``, with ``d̂`` the first principal axis of the
root's horizontal path (the x axis when the root hardly moves). The view follows the root:
frame ``t`` shows ``u - u_root(t) ∈ [-w/2, w/2]`` (fixed axes, the root at 0), with ground
ticks every 0.5 m of ``u`` that slide backwards, so that forward travel is visible. Bones join
each point to its parent (:func:`point_parents`).

Frames are subsampled to at most ``max_frames`` (every ``k``-th step, ``k = ⌈T / max_frames⌉``)
and played at ``fps / k`` frames per second, so the GIF runs in real time. The axes, labels and
ground line are drawn once; each frame restores that background and draws only the moving
artists (matplotlib blitting: redrawing the whole figure per frame took a minute of the report
for 250 frames). The frames share one palette (:func:`write_gif`) and the file is written
atomically (:func:`~bayes_gpdm.files.atomic_path`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
from matplotlib.animation import PillowWriter
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

from ..errors import BayesGPDMError
from ..files import atomic_path
from .palette import model_colours, neutral_colour, sequential_ramp

#: Spacing of the moving ground ticks, metres.
GROUND_TICK_M = 0.5
#: Resolution of the frames (pixels per inch).
ANIMATION_DPI = 100
#: Colours of the GIF's one shared palette.
PALETTE_SIZE = 64
#: Palette entries with every channel at least this are drawn pure white (the background).
WHITE_FROM = 245


def write_gif(frames, path: str | os.PathLike, fps: float) -> None:
    """Write PIL images as a looping GIF at ``fps`` with one palette and no dithering.

    Per-frame quantisation dithers the anti-aliased lines, so consecutive frames differ
    everywhere and the GIF barely compresses; with one median-cut palette (fitted on a few
    frames spread over the animation) and nearest-colour mapping, unchanged pixels stay equal
    and Pillow stores only each frame's changed region.
    """
    rgb = [f.convert("RGB") for f in frames]
    picks = sorted({0, len(rgb) // 3, (2 * len(rgb)) // 3, len(rgb) - 1})
    w, h = rgb[0].size
    sheet = Image.new("RGB", (w, h * len(picks)))
    for k, i in enumerate(picks):
        sheet.paste(rgb[i], (0, k * h))
    pal = sheet.quantize(
        colors=PALETTE_SIZE, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE
    )
    # near-white entries (the background, split by median cut) become exactly white; the
    # nearest-colour lookup is approximate, so every such entry must be white
    colours = np.asarray(pal.getpalette()[: 3 * PALETTE_SIZE]).reshape(-1, 3)
    colours[np.all(colours >= WHITE_FROM, axis=1)] = 255
    pal = Image.new("P", (1, 1))
    pal.putpalette(colours.astype(np.uint8).ravel().tolist())
    frames = [f.quantize(palette=pal, dither=Image.Dither.NONE) for f in rgb]
    frames[0].save(
        path,
        save_all=True,
        append_images=frames[1:],
        format="GIF",
        duration=int(round(1000 / fps)),
        loop=0,
    )


class SharedPaletteWriter(PillowWriter):
    """matplotlib's :class:`PillowWriter` writing its frames with :func:`write_gif` (one
    palette for all frames, no dithering).
    """

    def finish(self):
        write_gif(self._frames, self.outfile, self.fps)


def point_parents(skeleton) -> np.ndarray:
    """Parent point of every row of the kinematics output: joints' parents, then each end
    effector's joint (``-1`` for the root).
    """
    parents = [int(p) for p in skeleton.parents]
    parents += [int(e.joint) for e in skeleton.end_effectors]
    return np.asarray(parents, dtype=np.int64)


def travel_direction(root_xz: np.ndarray) -> np.ndarray:
    """Unit ``(2,)`` first principal axis of a horizontal path ``(T, 2)``, pointing forward."""
    p = np.asarray(root_xz, float)
    c = p - p.mean(axis=0)
    if p.shape[0] < 2 or not np.any(np.abs(c) > 1e-6):
        return np.array([1.0, 0.0])
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    d = vt[0]
    if np.dot(p[-1] - p[0], d) < 0:
        d = -d
    return d / np.linalg.norm(d)


def frame_indices(num_steps: int, max_frames: int) -> np.ndarray:
    """Every ``k``-th step, ``k = ⌈num_steps / max_frames⌉``: at most ``max_frames`` indices."""
    if num_steps < 1 or max_frames < 1:
        raise BayesGPDMError(
            f"need num_steps >= 1 and max_frames >= 1, got {num_steps}, {max_frames}"
        )
    k = math.ceil(num_steps / max_frames)
    return np.arange(0, num_steps, k)


def _check(positions_by_model, parents) -> tuple[dict[str, np.ndarray], np.ndarray]:
    if not isinstance(positions_by_model, Mapping) or not positions_by_model:
        raise BayesGPDMError("positions_by_model must be a non-empty {name: (T, P, 3)} mapping")
    out = {}
    for name, p in positions_by_model.items():
        p = np.asarray(p, dtype=np.float64)
        if p.ndim != 3 or p.shape[2] != 3:
            raise BayesGPDMError(f"positions of {name!r} must be (num_steps, num_points, 3)")
        if not np.all(np.isfinite(p)):
            raise BayesGPDMError(f"positions of {name!r} hold NaN or inf")
        out[name] = p
    shapes = {p.shape[:2] for p in out.values()}
    if len(shapes) != 1:
        raise BayesGPDMError(f"all models need the same (num_steps, num_points); got {shapes}")
    parents = np.asarray(parents, dtype=np.int64)
    P = next(iter(out.values())).shape[1]
    if parents.shape != (P,) or np.any(parents >= np.arange(P)) or np.any(parents < -1):
        raise BayesGPDMError(
            f"parents must be ({P},) with -1 <= parents[i] < i (see point_parents), "
            f"got shape {parents.shape}"
        )
    return out, parents


def skeleton_gif(
    positions_by_model: Mapping[str, np.ndarray],
    parents: Sequence[int],
    path: str | os.PathLike,
    *,
    fps: float,
    max_frames: int = 300,
    width_px: int = 800,
    height_px: int = 320,
    view_width_m: float = 2.4,
    foot_points: Mapping[str, int] | None = None,
    contact_heights: Mapping[str, float] | None = None,
) -> Path:
    """Write a GIF of the models' stick figures side by side; returns ``path``.

    Args:
        positions_by_model: ``{name: (num_steps, num_points, 3)}`` world points (y up), e.g.
            ``pc.models[m].median_positions``; all of one shape.
        parents: parent point of every point (``-1`` for the root), see :func:`point_parents`.
        path: output ``.gif``.
        fps: frame rate of the motion (steps per second).
        max_frames: most frames in the GIF.
        width_px: GIF width in pixels.
        height_px: GIF height in pixels.
        view_width_m: horizontal extent of each view, metres.
        foot_points: ``{foot: point index}`` drawn as dots.
        contact_heights: ``{foot: height (m)}`` below which a foot dot is drawn dark (in
            contact); light otherwise. Without it every foot dot is dark.

    Raises:
        BayesGPDMError: bad shapes, non-finite points, ``fps <= 0``, tiny sizes.
    """
    pos, parents = _check(positions_by_model, parents)
    if not fps > 0:
        raise BayesGPDMError(f"fps must be > 0, got {fps}")
    if width_px < 100 or height_px < 80:
        raise BayesGPDMError(f"GIF size {width_px}x{height_px} px is too small (min 100x80)")
    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise BayesGPDMError(f"path must end in .gif, got {path.name!r}")
    idx = frame_indices(next(iter(pos.values())).shape[0], int(max_frames))
    step = int(idx[1] - idx[0]) if idx.size > 1 else 1
    views, y_lim = _side_views(pos)
    fig = Figure(figsize=(width_px / ANIMATION_DPI, height_px / ANIMATION_DPI), dpi=ANIMATION_DPI)
    canvas = FigureCanvasAgg(fig)
    axes = np.atleast_1d(fig.subplots(1, len(pos)))
    fig.subplots_adjust(left=0.07, right=0.99, bottom=0.15, top=0.9, wspace=0.2)
    style = _Style.default()
    heights = contact_heights or {}  # none given: every foot is in contact (points are finite)
    feet = {f: (k, heights.get(f, np.inf)) for f, k in (foot_points or {}).items()}
    draws = [
        _panel(ax, n, views[n], parents, feet, y_lim, 0.5 * view_width_m, fps, style)
        for ax, n in zip(axes, pos, strict=True)
    ]
    canvas.draw()  # the static background: axes, labels, ground line (moving artists excluded)
    background = canvas.copy_from_bbox(fig.bbox)
    frames = []
    for t in idx:
        canvas.restore_region(background)
        for draw in draws:
            for artist in draw(t):
                fig.draw_artist(artist)
        frames.append(Image.fromarray(np.asarray(canvas.buffer_rgba())).convert("RGB"))
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        write_gif(frames, tmp, float(fps) / step)
    return path


def _side_views(pos: Mapping[str, np.ndarray]):
    """Side-view coordinates ``{name: (u, y)}``, each ``(T, P)``, and the height range.

    ``u`` is the position along the model's travel direction (:func:`travel_direction` of the
    root's horizontal path), ``y`` the height; the range ``(y_min, y_max)`` covers every model
    and the ground.
    """
    views = {}
    for n, p in pos.items():
        d = travel_direction(p[:, 0, [0, 2]])
        views[n] = (p[..., 0] * d[0] + p[..., 2] * d[1], p[..., 1])
    y_max = max(float(v[1].max()) for v in views.values())
    y_min = min(0.0, min(float(v[1].min()) for v in views.values()))
    return views, (y_min, y_max)


class _Style(NamedTuple):
    """The animation's colours: per model, the ground, and foot dots in and out of contact."""

    models: Mapping[str, str]
    ground: str
    dark: str
    light: str

    @classmethod
    def default(cls) -> _Style:
        dark, light = sequential_ramp(2, lightness=(80.0, 30.0))[::-1]
        return cls(model_colours(), neutral_colour(), dark, light)

    def model(self, name: str) -> str:
        return self.models.get(name, self.dark)


def _panel(ax, name, view, parents, feet, y_lim, half, fps, style: _Style):
    """Lay out one model's axes; returns ``draw(t)``, which poses the figure at step ``t`` and
    returns the moving artists to draw (they are ``animated``: not part of the background).

    The view follows the root: ``u - u_root(t) ∈ [-half, half]`` on fixed axes, with ground
    ticks every :data:`GROUND_TICK_M` of ``u``. ``feet`` is ``{foot: (point index, contact
    height)}``: a foot dot is dark (in contact) at or below that height.
    """
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlim(-half, half)
    ax.set_ylim(y_lim[0] - 0.05, y_lim[1] + 0.15)
    ax.set_title(name, fontsize=10, color=style.model(name))
    ax.set_xlabel("along travel, from the root (m)", fontsize=8)
    ax.set_ylabel("height (m)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.axhline(0.0, color=style.ground, lw=1.5, zorder=0)
    (ticks,) = ax.plot([], [], "|", color=style.ground, ms=8, zorder=0)
    children = [i for i in range(parents.size) if parents[i] >= 0]
    # every bone in one line, segments apart by NaN breaks: one artist to draw per frame
    (bones,) = ax.plot([], [], "-", color=style.model(name), lw=2, solid_capstyle="round")
    ends = np.stack([children, parents[children]], axis=1).astype(np.int64)  # (bones, 2) points
    dots = {f: ax.plot([], [], "o", ms=5, color=style.dark, zorder=3)[0] for f in feet}
    text = ax.text(0.02, 0.95, "", transform=ax.transAxes, fontsize=8, va="top")
    moving = [ticks, bones, *dots.values(), text]
    for artist in moving:
        artist.set_animated(True)

    def draw(t):
        c = float(view[0][t][0])
        u, y = view[0][t] - c, view[1][t]
        g = GROUND_TICK_M * np.arange(
            math.floor((c - half) / GROUND_TICK_M), math.ceil((c + half) / GROUND_TICK_M) + 1
        )
        ticks.set_data(g - c, np.zeros(g.size))
        gap = np.full((ends.shape[0], 1), np.nan)
        bones.set_data(
            np.hstack([u[ends], gap]).ravel(), np.hstack([y[ends], gap]).ravel()
        )  # [u_child, u_parent, NaN] per bone
        for f, dot in dots.items():
            k, height = feet[f]
            dot.set_data([u[k]], [y[k]])
            dot.set_color(style.dark if y[k] <= height else style.light)
        text.set_text(f"t = {t / fps:5.2f} s")
        return moving

    return draw


__all__ = [
    "ANIMATION_DPI",
    "GROUND_TICK_M",
    "PALETTE_SIZE",
    "SharedPaletteWriter",
    "frame_indices",
    "point_parents",
    "skeleton_gif",
    "travel_direction",
    "write_gif",
]
