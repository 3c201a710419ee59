"""The latent trajectory coloured by contact state, with the mean rollouts of both models."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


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
    """Save a figure of the first two (and three) latent coordinates, points coloured by state.

    Args:
        latents: training latents ``(num_frames, latent_dim)``.
        states: state index per frame.
        alphabet: state names.
        path: output image (written atomically).
        rollouts: optional ``{name: (num_steps, latent_dim)}`` mean rollouts drawn as lines.
        colors: one colour per state (default: matplotlib's qualitative cycle).
        title: figure title.
    """
    path = Path(path)
    colors = colors or [f"C{i}" for i in range(len(alphabet))]
    d = latents.shape[1]
    pairs = [(0, 1), (0, 2), (1, 2)] if d >= 3 else [(0, 1)] if d == 2 else [(0, 0)]
    fig, axes = plt.subplots(1, len(pairs), figsize=(4.2 * len(pairs), 4), squeeze=False)
    for ax, (i, j) in zip(axes[0], pairs, strict=True):
        ax.plot(latents[:, i], latents[:, j], color="0.75", lw=1, zorder=1)
        for k, name in enumerate(alphabet):
            sel = states == k
            if sel.any():
                ax.scatter(
                    latents[sel, i], latents[sel, j], s=18, color=colors[k], label=name, zorder=3
                )
        for n, (name, z) in enumerate((rollouts or {}).items()):
            ax.plot(
                z[:, i],
                z[:, j],
                lw=0.8,
                ls=["-", "--", ":"][n % 3],
                color="k",
                alpha=0.7,
                label=f"{name} rollout",
                zorder=2,
            )
        ax.set_xlabel(f"latent z{i + 1} (PCA units)")
        ax.set_ylabel(f"latent z{j + 1} (PCA units)")
    axes[0][0].legend(fontsize=8, loc="best")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=110)
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path
