"""The latent trajectory coloured by contact state, with the mean rollouts of both models.

Figures are built with the object-oriented API (:class:`matplotlib.figure.Figure`, no pyplot), so
importing this module never selects or switches the user's matplotlib backend.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..errors import BayesGPDMError
from ..files import atomic_path
from .palette import model_colours, neutral_colour, state_colours

#: Line colour of a rollout whose name is not one of the two models.
OTHER_ROLLOUT_COLOUR = "#333333"
#: Resolution of the saved image (pixels per inch).
LATENT_DPI = 110


def plot_latent_states(
    latents: np.ndarray,
    states: np.ndarray,
    alphabet,
    path: str | Path,
    *,
    rollouts: dict[str, np.ndarray] | None = None,
    colors=None,
    title: str = "",
) -> Path:
    """Save :func:`latent_states_figure` to ``path`` (written atomically, at ``LATENT_DPI``).

    Args:
        latents: training latents ``(num_frames, latent_dim)``.
        states: state index per frame.
        alphabet: state names.
        path: output image in an existing folder; the format follows its suffix.
        rollouts: optional ``{name: (num_steps, latent_dim)}`` mean rollouts drawn as lines, in
            :func:`~bayes_gpdm.report.palette.model_colours` for a model's name
            (``OTHER_ROLLOUT_COLOUR`` otherwise) and a line style per rollout.
        colors: one colour per state (default: :func:`~bayes_gpdm.report.palette.state_colours`,
            the same colour for a state in every figure).
        title: figure title.
    """
    path = Path(path)
    if not path.parent.is_dir():  # never mkdir -p: a typo would create folders anywhere
        raise BayesGPDMError(f"{path}: the folder {path.parent} does not exist")
    fig = latent_states_figure(
        latents, states, alphabet, rollouts=rollouts, colors=colors, title=title
    )
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=LATENT_DPI)
    return path


def latent_states_figure(
    latents: np.ndarray,
    states: np.ndarray,
    alphabet,
    *,
    rollouts: dict[str, np.ndarray] | None = None,
    colors=None,
    title: str = "",
) -> Figure:
    """A figure of the first two (and three) latent coordinates, points coloured by state.

    One axis per pair of :func:`latent_pairs`, drawn by :func:`draw_latent_states`; the
    arguments are those of :func:`plot_latent_states`.
    """
    num_pairs = len(latent_pairs(latents.shape[1]))
    fig = Figure(figsize=(4.2 * num_pairs, 4))
    axes = fig.subplots(1, num_pairs, squeeze=False)
    draw_latent_states(axes[0], latents, states, alphabet, rollouts=rollouts, colors=colors)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def latent_pairs(latent_dim: int) -> list[tuple[int, int]]:
    """The coordinate pairs drawn: (1,2), (1,3), (2,3) for three or more latent dimensions."""
    if latent_dim >= 3:
        return [(0, 1), (0, 2), (1, 2)]
    return [(0, 1)] if latent_dim == 2 else [(0, 0)]


def draw_latent_states(
    axes,
    latents: np.ndarray,
    states: np.ndarray,
    alphabet,
    *,
    rollouts: dict[str, np.ndarray] | None = None,
    colors=None,
    legend: bool = True,
) -> None:
    """Draw latent projections into ``axes`` (one per pair of :func:`latent_pairs`).

    Training points are coloured by state (one scatter collection per state present, in
    ``alphabet`` order), joined by a neutral line; rollouts are lines in the model colours.

    Args:
        axes: matplotlib axes, at least ``len(latent_pairs(latent_dim))``.
        latents: ``(num_frames, latent_dim)``.
        states: state index per frame into ``alphabet``.
        alphabet: state names.
        rollouts: ``{name: (num_steps, latent_dim)}`` lines.
        colors: one colour per state of ``alphabet`` (default :func:`state_colours`).
        legend: draw a legend on the first axis.
    """
    if colors is None:
        by_state = state_colours(tuple(alphabet))
        colors = [by_state[name] for name in alphabet]
    line_colours = model_colours()
    latents = np.asarray(latents)
    states = np.asarray(states)
    pairs = latent_pairs(latents.shape[1])
    for ax, (i, j) in zip(axes, pairs, strict=False):
        ax.plot(latents[:, i], latents[:, j], color=neutral_colour(), lw=1, zorder=1)
        for k, name in enumerate(alphabet):
            sel = states == k
            if sel.any():
                ax.scatter(
                    latents[sel, i], latents[sel, j], s=18, color=colors[k], label=name, zorder=3
                )
        for n, (name, z) in enumerate((rollouts or {}).items()):
            z = np.asarray(z)
            ax.plot(
                z[:, i],
                z[:, j],
                lw=1.0,
                ls=["-", "--", ":"][n % 3],
                color=line_colours.get(name, OTHER_ROLLOUT_COLOUR),
                alpha=0.9,
                label=f"{name} rollout",
                zorder=2,
            )
        ax.set_xlabel(f"latent z{i + 1} (PCA units)")
        ax.set_ylabel(f"latent z{j + 1} (PCA units)")
    if legend and len(axes):
        axes[0].legend(fontsize=8, loc="best")
