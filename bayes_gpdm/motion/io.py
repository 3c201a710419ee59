"""One entry point for every motion source: bundled clip names, BVH, ASF/AMC, DeepMimic files."""

from __future__ import annotations

from pathlib import Path

from ..errors import BayesGPDMError, MotionFileError, UnknownClipError
from .deepmimic import list_clips, load_clip, read_deepmimic
from .motion import Motion


def load_motion(
    source: str | Path,
    *,
    asf: str | Path | None = None,
    end_effectors: dict[str, str] | None = None,
    bvh_units: str | None = None,
    bvh_scale: float | None = None,
    drop_first_frame: bool = False,
    amc_frame_rate: float = 120.0,
) -> Motion:
    """Load a motion from a bundled clip name, a ``.bvh`` file, an ``.amc`` file (with ``asf``)
    or a DeepMimic ``.txt``/``.json`` file.

    Args:
        source: clip name (see :func:`bayes_gpdm.motion.deepmimic.list_clips`) or file path.
        asf: the ASF skeleton file, required for an AMC motion.
        end_effectors: map end-effector names (``left_foot``...) to joint names, for file
            skeletons whose joints do not carry the usual names.
        bvh_units: BVH length unit (``m``, ``cm``, ``mm``, ``inch``, ``cmu``); guessed from
            the skeleton's size when neither this nor ``bvh_scale`` is given.
        bvh_scale: BVH length factor to metres (instead of ``bvh_units``).
        drop_first_frame: drop a converter's T-pose first frame (BVH, AMC).
        amc_frame_rate: AMC frame rate (the format does not store it; CMU is 120 Hz).

    """
    s = str(source)
    if asf is not None:
        from .asf_amc import read_asf_amc

        m = read_asf_amc(asf, s, end_effectors=end_effectors, frame_rate=amc_frame_rate)
        return m.slice(1) if drop_first_frame else m
    p = Path(s)
    suffix = p.suffix.lower()
    if s in list_clips():
        return load_clip(s)
    if not p.exists():
        if suffix in (".bvh", ".amc", ".asf", ".txt", ".json"):
            raise MotionFileError(p, "no such file")
        raise UnknownClipError(
            f"{s!r} is neither a bundled clip nor an existing file; bundled clips are: "
            f"{', '.join(list_clips())}"
        )
    if suffix == ".bvh":
        from .bvh import read_bvh

        return read_bvh(
            p,
            scale=bvh_scale,
            units=bvh_units,
            drop_first_frame=drop_first_frame,
            end_effectors=end_effectors,
        )
    if suffix == ".amc":
        raise BayesGPDMError(f"{p}: an AMC motion needs its ASF skeleton (asf=... / --asf)")
    if suffix in (".txt", ".json"):
        return read_deepmimic(p)
    if p.is_dir():
        raise MotionFileError(p, "is a folder, expected a motion file (.bvh, .amc, .txt, .json)")
    raise MotionFileError(p, f"unknown motion format {suffix!r} (expected .bvh, .amc, .txt, .json)")
