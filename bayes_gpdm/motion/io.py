"""One entry point for every motion source: bundled clip names, BVH, ASF/AMC, DeepMimic files."""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..errors import BayesGPDMError, MotionFileError, UnknownClipError
from .deepmimic import list_clips, load_clip, read_deepmimic
from .motion import Motion
from .skeleton import EFFECTOR_ORDER, EndEffector
from .tpose import first_frame_check


def load_motion(
    source: str | Path,
    *,
    asf: str | Path | None = None,
    end_effectors: dict[str, str] | None = None,
    bvh_units: str | None = None,
    bvh_scale: float | None = None,
    drop_first_frame: bool | None = None,
    amc_frame_rate: float = 120.0,
    amc_missing_bones: str = "error",
) -> Motion:
    """Load a motion from a bundled clip name, a ``.bvh`` file, an ``.amc`` file (with ``asf``)
    or a DeepMimic ``.txt``/``.json`` file.

    Args:
        source: clip name (see :func:`bayes_gpdm.motion.deepmimic.list_clips`) or file path.
        asf: the ASF skeleton file, required for an AMC motion.
        end_effectors: map end-effector names (``left_foot``...) to joint names, for file
            skeletons whose joints do not carry the usual names. On a bundled or DeepMimic
            clip each named end effector moves to the origin of that joint (the others keep
            the humanoid's sole points); an unknown joint is an error for every source.
        bvh_units: BVH length unit (``m``, ``cm``, ``mm``, ``inch``, ``cmu``); guessed from
            the skeleton's size when neither this nor ``bvh_scale`` is given.
        bvh_scale: BVH length factor to metres (instead of ``bvh_units``).
        drop_first_frame: drop the first frame (a converter's T-pose), for every source; a
            cyclic DeepMimic clip is then no longer cyclic (its last frame led into the first).
            ``None`` (the default): dropped when :func:`~bayes_gpdm.motion.tpose.first_frame_check`
            finds a T-pose, with a :class:`TPoseWarning` that gives the numbers; ``False``: kept.
            ``Motion.first_frame`` says what was done.
        amc_frame_rate: AMC frame rate (the format does not store it; CMU is 120 Hz).
        amc_missing_bones: an AMC frame without a line for a bone with dofs is an error
            (``"error"``) or zero-filled with a warning (``"zero"``); see
            :func:`~bayes_gpdm.motion.asf_amc.read_amc`.

    """
    m = _read(
        source,
        asf,
        end_effectors,
        bvh_units,
        bvh_scale,
        bool(drop_first_frame),
        amc_frame_rate,
        amc_missing_bones,
    )
    if drop_first_frame is not None:  # asked: no check
        return replace(m, first_frame="dropped (as asked)") if drop_first_frame else m
    check = first_frame_check(m)
    if not check.is_tpose:
        return m
    warnings.warn(
        f"{source}: the first frame is a T-pose, not motion: {check.describe()}. It is "
        "dropped; keep it with drop_first_frame=False (--keep-first-frame).",
        TPoseWarning,
        stacklevel=2,
    )
    m = replace(m.slice(1), loop=False)
    return replace(m, first_frame=f"dropped: a T-pose ({check.describe()})")


class TPoseWarning(UserWarning):
    """A motion's first frame was found to be a T-pose and dropped (:func:`load_motion`)."""


def _read(
    source,
    asf,
    end_effectors,
    bvh_units,
    bvh_scale,
    drop_first_frame,
    amc_frame_rate,
    amc_missing_bones,
) -> Motion:
    """:func:`load_motion` with ``drop_first_frame`` a bool (no T-pose check)."""
    s = str(source)
    if asf is not None:
        from .asf_amc import read_asf_amc

        m = read_asf_amc(
            asf,
            s,
            end_effectors=end_effectors,
            frame_rate=amc_frame_rate,
            missing_bones=amc_missing_bones,
        )
        return m.slice(1) if drop_first_frame else m
    p = Path(s)
    suffix = p.suffix.lower()
    if s in list_clips():
        return _deepmimic_options(load_clip(s), end_effectors, drop_first_frame)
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
        return _deepmimic_options(read_deepmimic(p), end_effectors, drop_first_frame)
    if p.is_dir():
        raise MotionFileError(p, "is a folder, expected a motion file (.bvh, .amc, .txt, .json)")
    raise MotionFileError(p, f"unknown motion format {suffix!r} (expected .bvh, .amc, .txt, .json)")


def _deepmimic_options(
    motion: Motion, end_effectors: dict[str, str] | None, drop_first_frame: bool
) -> Motion:
    """A DeepMimic clip with the named end effectors moved to their joints, first frame dropped."""
    if end_effectors:
        sk = motion.skeleton
        effs = {e.name: e for e in sk.end_effectors}
        for name, joint in end_effectors.items():
            if name not in EFFECTOR_ORDER:
                raise BayesGPDMError(
                    f"unknown end effector {name!r}; expected one of {', '.join(EFFECTOR_ORDER)}"
                )
            effs[name] = EndEffector(name, sk.index(joint), np.zeros(3))
        ordered = sorted(effs.values(), key=lambda e: EFFECTOR_ORDER.index(e.name))
        motion = replace(motion, skeleton=sk.with_end_effectors(ordered))
    if drop_first_frame:
        if motion.num_frames < 2:
            raise BayesGPDMError(f"{motion.name}: drop_first_frame leaves no frames")
        # a cyclic clip's last frame runs on into the frame dropped: no longer a seamless loop
        motion = replace(motion.slice(1), loop=False)
    return motion
