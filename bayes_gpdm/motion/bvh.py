"""Reading and writing BVH (Biovision hierarchy) motion files.

A BVH file has a ``HIERARCHY`` section (``ROOT``/``JOINT``/``End Site`` blocks with an ``OFFSET``
and a ``CHANNELS`` list each) and a ``MOTION`` section (``Frames:``, ``Frame Time:``, then one line
of channel values a frame, in the order the ``CHANNELS`` lists appear in the file).

Conventions of the reader, chosen to accept the files found in the wild (CMU conversions, studio
exports with 6 channels on every joint, Mixamo rigs):

* A joint's local transform is ``translate(t) @ rotate(R)``. ``R`` is the product of its rotation
  channels in the listed order (``Zrotation Xrotation Yrotation`` gives ``Rz @ Rx @ Ry``; angles in
  degrees); position channels are translation wherever they appear in the list.
* ``t`` is the ``OFFSET``, except on the axes a joint has position channels for. There the channel
  value is the translation itself (``position_channels="absolute"``, the reading of Blender,
  MotionBuilder and three.js, whose 6-channel exports repeat the offsets in the position channels)
  or is added to the offset (``position_channels="relative"``). The two agree when the offsets of
  joints with position channels are zero, as for the root of CMU files.
* Lengths are multiplied by a scale to get metres: given, named by a unit (:data:`UNITS`) or
  guessed from the size of the rest skeleton (:func:`guess_bvh_scale`).
* Every ``End Site`` becomes a ``"fixed"`` joint named ``<parent name>_end``. Joints with 2 or 3
  rotation channels are ``"spherical"``, with 1 ``"revolute"`` about that channel's axis, with none
  ``"fixed"``. Duplicate joint names get a suffix (``_2``, ``_3``, ...) with a warning.

Every malformed input raises :class:`~bayes_gpdm.errors.MotionFileError` naming the file and line.
"""

from __future__ import annotations

import logging
import math
import os
import re
import warnings
from dataclasses import dataclass, field
from io import StringIO
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import BayesGPDMError, MotionFileError
from ..files import read_input, write_text
from . import rotations as rot
from .motion import LengthUnit, Motion
from .skeleton import Skeleton, detect_end_effectors

logger = logging.getLogger(__name__)

#: Metres per file length unit. ``cmu``: the CMU mocap unit, 1/0.45 inch.
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": 0.0254 / 0.45}

#: Range of rest-skeleton sizes (metres) taken as a plausible human when guessing the unit.
PLAUSIBLE_HEIGHT = (1.0, 2.2)
_TYPICAL_HEIGHT = 1.7

_POSITION_MODES = ("absolute", "relative")
_AXES = "XYZ"
_CHANNELS = {f"{a}{kind}".lower(): (kind, a) for kind in ("position", "rotation") for a in _AXES}
_CHANNEL_NAMES = ", ".join(f"{a}{kind}" for kind in ("position", "rotation") for a in _AXES)
_TOKEN = re.compile(r"[{}]|[^\s{}]+")
_FRAMES = re.compile(r"frames\s*:?\s*(.*)$", re.IGNORECASE)
_FRAME_TIME = re.compile(r"frame\s*time\s*:?\s*(.*)$", re.IGNORECASE)


class UnitGuess(NamedTuple):
    """The length unit guessed for a BVH skeleton.

    Attributes:
        unit: a key of :data:`UNITS`.
        scale: metres per file unit.
        height: the rest skeleton's largest extent in metres at that scale.

    """

    unit: str
    scale: float
    height: float


# --- Reading -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Token:
    text: str
    line: int


@dataclass
class _Node:
    """A ROOT, JOINT or End Site as parsed, before names are made unique and units applied."""

    name: str
    parent: int
    line: int
    is_end: bool = False
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    channels: tuple[tuple[str, str], ...] = ()  # (kind, axis) pairs in file order
    first_column: int = 0


class _Cursor:
    """Tokens of the HIERARCHY section with the file name and line numbers for errors."""

    def __init__(self, tokens: list[_Token], path: str, end_line: int):
        self.tokens = tokens
        self.pos = 0
        self.path = path
        self.end_line = end_line
        self.num_columns = 0

    def error(self, message: str, line: int | None = None) -> MotionFileError:
        return MotionFileError(self.path, message, line=self.end_line if line is None else line)

    def next(self) -> _Token | None:
        if self.pos >= len(self.tokens):
            return None
        self.pos += 1
        return self.tokens[self.pos - 1]

    def rest_of_line(self, line: int) -> list[_Token]:
        """The tokens left on ``line`` up to a brace."""
        out = []
        while self.pos < len(self.tokens):
            tok = self.tokens[self.pos]
            if tok.line != line or tok.text in ("{", "}"):
                break
            out.append(tok)
            self.pos += 1
        return out

    def expect_open(self, after: _Token, what: str) -> None:
        tok = self.next()
        if tok is None or tok.text != "{":
            found = "the end of the hierarchy" if tok is None else repr(tok.text)
            raise self.error(f"expected '{{' after {what}, found {found}", _line(tok, after))


def _line(tok: _Token | None, fallback: _Token) -> int:
    return fallback.line if tok is None else tok.line


def read_bvh(
    path: str | os.PathLike,
    *,
    scale: float | None = None,
    units: str | None = None,
    drop_first_frame: bool = False,
    end_effectors: dict[str, str] | None = None,
    require_feet: bool = True,
    name: str | None = None,
    position_channels: str = "absolute",
) -> Motion:
    """Read a BVH file into a :class:`Motion` (metres, radians, quaternions).

    Args:
        path: the ``.bvh`` file.
        scale: metres per file length unit. Give either ``scale`` or ``units``, or neither to
            guess the unit from the rest skeleton's size (:func:`guess_bvh_scale`; the choice is
            logged, and a warning is issued when no unit gives a plausible human size).
        units: the file's length unit, a key of :data:`UNITS` (``"cm"``, ``"cmu"``, ...).
        drop_first_frame: drop the first frame (the T-pose that converters such as the CMU one
            put there).
        end_effectors: end-effector names mapped to joint names, to override or complete the
            search by the usual names (see :func:`~.skeleton.detect_end_effectors`).
        require_feet: raise when no left or right foot is found.
        name: the motion's name; the file stem by default.
        position_channels: ``"absolute"`` (a position channel gives the joint's translation on
            its axis, replacing the offset) or ``"relative"`` (it is added to the offset).

    Returns:
        The clip, joints in file order (depth first, End Sites included), ``joint_translations``
        set only when a non-root joint has position channels.

    Raises:
        MotionFileError: the file is malformed (the message names the file and line).
        EndEffectorNotFoundError: no feet found and ``require_feet``.

    """
    path = Path(path)
    if position_channels not in _POSITION_MODES:
        raise BayesGPDMError(
            f"position_channels must be one of {_POSITION_MODES}, got {position_channels!r}"
        )
    metres = _given_scale(scale, units)
    rows = _split_lines(_decode(read_input(path, "a BVH motion (.bvh)")))
    hierarchy, motion_rows, motion_line = _split_sections(rows, str(path))
    nodes, num_columns = _parse_hierarchy(hierarchy, str(path), motion_line)
    if motion_line is None:
        raise MotionFileError(str(path), "no MOTION section after the hierarchy", line=len(rows))
    if num_columns == 0:
        raise MotionFileError(str(path), "the hierarchy declares no channels", line=motion_line)
    frame_time, data = _parse_motion(motion_rows, str(path), motion_line, len(rows), nodes)
    if drop_first_frame:
        if data.shape[0] < 2:
            raise MotionFileError(
                str(path),
                "drop_first_frame leaves no frames: the file has one frame",
                line=motion_line,
            )
        data = data[1:]
    names = _unique_names(nodes, str(path))
    parents = np.array([n.parent for n in nodes])
    raw_offsets = np.array([n.offset for n in nodes])
    if metres is None:
        metres = _guessed_scale(raw_offsets, parents, str(path))
        guess = guess_bvh_scale(raw_offsets, parents)
        unit = LengthUnit(guess.unit, guess.scale, True, guess.height)
    else:
        guess = guess_bvh_scale(raw_offsets, parents)
        size = guess.height / guess.scale * metres
        unit = LengthUnit(units if units is not None else "scale", metres, False, size)
    skeleton = Skeleton(
        names=names,
        parents=parents,
        offsets=raw_offsets * metres,
        kinds=[_joint_kind(j, n) for j, n in enumerate(nodes)],
        axes=[_joint_axis(n) for n in nodes],
        name=path.stem,
    )
    skeleton = detect_end_effectors(
        skeleton, end_effectors, source=str(path), require_feet=require_feet
    )
    translations = (
        np.stack([_translations(n, data, position_channels) for n in nodes], axis=1) * metres
    )
    animated = any(_has_positions(n) for n in nodes[1:])
    return Motion(
        skeleton=skeleton,
        frame_time=frame_time,
        root_translation=translations[:, 0],
        rotations=np.stack([_rotations(n, data) for n in nodes], axis=1),
        joint_translations=translations if animated else None,
        name=path.stem if name is None else name,
        length_unit=unit,
    )


def guess_bvh_scale(offsets: np.ndarray, parents: np.ndarray) -> UnitGuess:
    """Guess the length unit of a BVH skeleton from its rest offsets (in file units).

    The rest skeleton's size is the largest extent, over x, y and z, of its rest joint positions
    (End Sites included): about the body height for a standing rest pose, and the arm span (about
    the same) for a T-pose. The unit is the one of :data:`UNITS` that makes that size a plausible
    human's (:data:`PLAUSIBLE_HEIGHT`, 1.0 to 2.2 m). The units are more than a factor 2.2 apart,
    so at most one qualifies; when none does, the unit bringing the size closest to 1.7 m (by
    ratio) is returned and ``height`` tells it is implausible.

    Args:
        offsets: ``(num_joints, 3)`` rest offsets in file units, each in its parent's frame.
        parents: ``(num_joints,)`` parent indices, every parent before its children, -1 for the
            root.

    Returns:
        The unit, its scale (metres per file unit) and the skeleton's size in metres with it.

    """
    offsets = np.asarray(offsets, dtype=np.float64)
    positions = np.zeros_like(offsets)
    for j, p in enumerate(parents):
        positions[j] = offsets[j] + (positions[p] if p >= 0 else 0.0)
    extent = float(np.ptp(positions, axis=0).max())
    if extent <= 0.0:
        return UnitGuess("m", 1.0, 0.0)
    lo, hi = PLAUSIBLE_HEIGHT
    plausible = [u for u, s in UNITS.items() if lo <= extent * s <= hi]
    unit = (
        plausible[0]
        if plausible
        else min(UNITS, key=lambda u: abs(math.log(extent * UNITS[u] / _TYPICAL_HEIGHT)))
    )
    return UnitGuess(unit, UNITS[unit], extent * UNITS[unit])


def _decode(data: bytes) -> str:
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def _split_lines(text: str) -> list[str]:
    """Lines of the text, any of LF, CRLF or CR ending a line (none after a final newline)."""
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    return lines[:-1] if lines[-1] == "" else lines


def _split_sections(
    rows: list[str], path: str
) -> tuple[list[_Token], list[tuple[int, str]], int | None]:
    """Hierarchy tokens, the non-blank ``(line, text)`` rows after MOTION, and MOTION's line."""
    tokens: list[_Token] = []
    for i, row in enumerate(rows):
        words = row.split()
        if words and words[0].upper() == "MOTION":
            if len(words) > 1:
                raise MotionFileError(path, f"unexpected {words[1]!r} after MOTION", line=i + 1)
            after = [(k, r.strip()) for k, r in enumerate(rows[i + 1 :], start=i + 2) if r.strip()]
            return tokens, after, i + 1
        tokens.extend(_Token(t, i + 1) for t in _TOKEN.findall(row))
    return tokens, [], None


def _parse_hierarchy(
    tokens: list[_Token], path: str, motion_line: int | None
) -> tuple[list[_Node], int]:
    """The joints in file order and the number of channels a frame has."""
    end_line = motion_line if motion_line is not None else (tokens[-1].line if tokens else 1)
    cur = _Cursor(tokens, path, end_line)
    first = cur.next()
    if first is None and motion_line is not None:
        raise cur.error(
            "not a BVH file: expected HIERARCHY first, found MOTION (the skeleton's hierarchy "
            "section is missing)",
            motion_line,
        )
    if first is None or first.text.upper() != "HIERARCHY":
        found = "an empty file" if first is None else repr(first.text)
        raise cur.error(
            f"not a BVH file: expected HIERARCHY first, found {found}",
            None if first is None else first.line,
        )
    head = cur.next()
    if head is None or head.text.upper() != "ROOT":
        found = "the end of the hierarchy" if head is None else repr(head.text)
        raise cur.error(f"expected ROOT after HIERARCHY, found {found}", _line(head, first))
    nodes: list[_Node] = []
    _parse_joint(cur, nodes, -1, head)
    extra = cur.next()
    if extra is not None:
        if extra.text.upper() == "ROOT":
            message = "a second ROOT: files with several skeletons are not supported"
        elif extra.text == "}":
            message = "unbalanced braces: '}' closes nothing"
        else:
            message = f"unexpected {extra.text!r} after the ROOT block (expected MOTION)"
        raise cur.error(message, extra.line)
    return nodes, cur.num_columns


def _parse_joint(cur: _Cursor, nodes: list[_Node], parent: int, head: _Token) -> None:
    """Parse a ROOT or JOINT block (``head`` is its keyword) and its children into ``nodes``."""
    keyword = head.text.upper()
    words = cur.rest_of_line(head.line)
    if not words:
        raise cur.error(f"{keyword} needs a joint name", head.line)
    node = _Node(" ".join(w.text for w in words), parent, head.line)
    cur.expect_open(head, f"{keyword} {node.name}")
    index = len(nodes)
    nodes.append(node)
    seen: set[str] = set()
    while True:
        tok = cur.next()
        if tok is None:
            raise cur.error(
                f"unbalanced braces: the block of joint {node.name!r} opened at line {head.line} "
                "is not closed"
            )
        key = tok.text.upper()
        if key == "}":
            break
        if key in ("OFFSET", "CHANNELS"):
            if key in seen:
                raise cur.error(f"joint {node.name!r} has a second {key}", tok.line)
            seen.add(key)
            if key == "OFFSET":
                node.offset = _parse_offset(cur, tok)
            else:
                node.channels = _parse_channels(cur, tok)
                node.first_column = cur.num_columns
                cur.num_columns += len(node.channels)
        elif key == "JOINT":
            _parse_joint(cur, nodes, index, tok)
        elif key == "END":
            _parse_end_site(cur, nodes, index, tok)
        else:
            raise cur.error(
                f"unknown keyword {tok.text!r} in joint {node.name!r} "
                "(expected OFFSET, CHANNELS, JOINT, End Site or '}')",
                tok.line,
            )
    if "OFFSET" not in seen:
        raise cur.error(f"joint {node.name!r} has no OFFSET", head.line)


def _parse_end_site(cur: _Cursor, nodes: list[_Node], parent: int, head: _Token) -> None:
    words = cur.rest_of_line(head.line)  # "Site", sometimes followed by a name we ignore
    if not words or words[0].text.upper() != "SITE":
        raise cur.error(f"expected 'End Site', found {head.text!r} alone", head.line)
    cur.expect_open(head, "End Site")
    offset = None
    while True:
        tok = cur.next()
        if tok is None:
            raise cur.error(
                f"unbalanced braces: the End Site block opened at line {head.line} is not closed"
            )
        if tok.text == "}":
            break
        if tok.text.upper() != "OFFSET" or offset is not None:
            raise cur.error(
                f"unexpected {tok.text!r} in an End Site (expected one OFFSET and '}}')", tok.line
            )
        offset = _parse_offset(cur, tok)
    if offset is None:
        raise cur.error("End Site has no OFFSET", head.line)
    nodes.append(_Node(nodes[parent].name + "_end", parent, head.line, True, offset))


def _parse_offset(cur: _Cursor, head: _Token) -> np.ndarray:
    words = cur.rest_of_line(head.line)
    if len(words) != 3:
        raise cur.error(f"OFFSET needs 3 numbers, got {len(words)}", head.line)
    values = [
        _parse_number(w.text, cur.path, head.line, f"OFFSET value {k + 1}")
        for k, w in enumerate(words)
    ]
    return np.array(values)


def _parse_channels(cur: _Cursor, head: _Token) -> tuple[tuple[str, str], ...]:
    words = [w.text for w in cur.rest_of_line(head.line)]
    if not words or not re.fullmatch(r"\d+", words[0]):
        found = repr(words[0]) if words else "nothing"
        raise cur.error(f"CHANNELS needs a channel count, found {found}", head.line)
    count, names = int(words[0]), words[1:]
    if count != len(names):
        raise cur.error(
            f"CHANNELS declares {count} channels but lists {len(names)}: {' '.join(names)}",
            head.line,
        )
    channels = []
    for name in names:
        channel = _CHANNELS.get(name.lower())
        if channel is None:
            raise cur.error(
                f"unknown channel {name!r} (expected one of {_CHANNEL_NAMES})", head.line
            )
        if channel in channels:
            raise cur.error(f"channel {name!r} is listed twice", head.line)
        channels.append(channel)
    return tuple(channels)


def _parse_number(text: str, path: str, line: int, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise MotionFileError(path, f"{what} is not a number: {text!r}", line=line) from None
    if not math.isfinite(value):
        raise MotionFileError(path, f"{what} is not finite: {text!r}", line=line)
    return value


def _parse_motion(
    rows: list[tuple[int, str]], path: str, motion_line: int, last_line: int, nodes: list[_Node]
) -> tuple[float, np.ndarray]:
    """Frame time and the ``(num_frames, num_channels)`` values of the MOTION section."""
    num_frames, frame_time, frames_line, rows = _parse_motion_header(
        rows, path, motion_line, last_line
    )
    labels = [f"{n.name} {a}{kind}" for n in nodes for kind, a in n.channels]
    if len(rows) < num_frames:
        raise MotionFileError(
            path,
            f"truncated file: {len(rows)} frame lines found, 'Frames:' (line {frames_line}) "
            f"declares {num_frames}",
            line=last_line,
        )
    if len(rows) > num_frames:
        raise MotionFileError(
            path,
            f"more frame lines than the {num_frames} declared by 'Frames:' (line {frames_line})",
            line=rows[num_frames][0],
        )
    data = np.empty((num_frames, len(labels)))
    for t, (line, text) in enumerate(rows):
        data[t] = _parse_frame(text, labels, path, line, t)
    return frame_time, data


def _parse_motion_header(
    rows: list[tuple[int, str]], path: str, motion_line: int, last_line: int
) -> tuple[int, float, int, list[tuple[int, str]]]:
    """``Frames:`` and ``Frame Time:`` (in either order): count, time, count's line, frame rows."""
    found: dict[str, tuple[float, int]] = {}
    for line, text in rows[:2]:
        frames, time = _FRAMES.match(text), _FRAME_TIME.match(text)
        if frames and "frames" not in found:
            found["frames"] = (_parse_frame_count(frames.group(1), path, line), line)
        elif time and "time" not in found:
            found["time"] = (_parse_frame_time(time.group(1), path, line), line)
        else:
            wanted = "'Frames:'" if "frames" not in found else "'Frame Time:'"
            raise MotionFileError(
                path, f"expected a {wanted} line after MOTION, found {text[:40]!r}", line=line
            )
    for key, label in (("frames", "'Frames:'"), ("time", "'Frame Time:'")):
        if key not in found:
            raise MotionFileError(
                path, f"missing {label} line after MOTION (line {motion_line})", line=last_line
            )
    (count, frames_line), (frame_time, _) = found["frames"], found["time"]
    return int(count), frame_time, frames_line, rows[2:]


def _parse_frame_count(text: str, path: str, line: int) -> int:
    if not re.fullmatch(r"\d+", text.strip()):
        raise MotionFileError(
            path, f"'Frames:' needs a whole number of frames, got {text.strip()!r}", line=line
        )
    count = int(text)
    if count == 0:
        raise MotionFileError(path, "the file has no frames ('Frames: 0')", line=line)
    return count


def _parse_frame_time(text: str, path: str, line: int) -> float:
    value = _parse_number(text.strip(), path, line, "'Frame Time:'")
    if value <= 0:
        raise MotionFileError(path, f"'Frame Time:' must be positive, got {value:g}", line=line)
    if not math.isfinite(1.0 / value):
        raise MotionFileError(
            path, f"'Frame Time:' {value:g} s is too small (infinite frame rate)", line=line
        )
    return value


def _parse_frame(text: str, labels: list[str], path: str, line: int, frame: int) -> np.ndarray:
    words = text.split()
    if len(words) != len(labels):
        raise MotionFileError(
            path,
            f"expected {len(labels)} values (one per channel), got {len(words)}",
            line=line,
            frame=frame,
        )
    try:
        values = np.array([float(w) for w in words])
    except ValueError:
        bad, problem = next(k for k, w in enumerate(words) if not _is_number(w)), "not a number"
    else:
        nonfinite = np.flatnonzero(~np.isfinite(values))
        if not nonfinite.size:
            return values
        bad, problem = int(nonfinite[0]), "not finite"
    message = f"value {bad + 1} ({labels[bad]}) is {problem}: {words[bad]!r}"
    raise MotionFileError(path, message, line=line, frame=frame)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _unique_names(nodes: list[_Node], path: str) -> tuple[str, ...]:
    """Joint names made unique; joints keep theirs before End Sites (``<parent>_end``) get one."""
    names: list[str | None] = [None] * len(nodes)
    used: set[str] = set()
    for is_end in (False, True):
        for j, node in enumerate(nodes):
            if node.is_end != is_end:
                continue
            names[j] = _unique(node.name, used)
            if names[j] != node.name and not is_end:
                warnings.warn(
                    f"{path}, line {node.line}: duplicate joint name {node.name!r} "
                    f"renamed {names[j]!r}",
                    stacklevel=3,
                )
            used.add(names[j])
    return tuple(names)


def _unique(name: str, used: set[str]) -> str:
    if name not in used:
        return name
    k = 2
    while f"{name}_{k}" in used:
        k += 1
    return f"{name}_{k}"


def _given_scale(scale: float | None, units: str | None) -> float | None:
    """Metres per file unit from ``scale`` or ``units``; ``None`` when neither is given."""
    if scale is not None and units is not None:
        raise BayesGPDMError("give either scale or units, not both")
    if scale is not None:
        if not (math.isfinite(scale) and scale > 0):
            raise BayesGPDMError(f"scale must be a positive number, got {scale!r}")
        return float(scale)
    if units is not None:
        if units not in UNITS:
            raise BayesGPDMError(f"unknown units {units!r}; expected one of {', '.join(UNITS)}")
        return UNITS[units]
    return None


def _guessed_scale(offsets: np.ndarray, parents: np.ndarray, path: str) -> float:
    """Metres per file unit guessed from the rest skeleton, logged (and warned if implausible)."""
    guess = guess_bvh_scale(offsets, parents)
    logger.info(
        "%s: guessed length unit %r (%g m per unit), rest skeleton %.2f m",
        path,
        guess.unit,
        guess.scale,
        guess.height,
    )
    lo, hi = PLAUSIBLE_HEIGHT
    if not lo <= guess.height <= hi:
        warnings.warn(
            f"{path}: no length unit gives a human-sized skeleton; using {guess.unit!r} "
            f"(skeleton {guess.height:.2f} m). Pass units= or scale= to read_bvh.",
            stacklevel=3,
        )
    return guess.scale


def _rotation_axes(node: _Node) -> str:
    return "".join(a for kind, a in node.channels if kind == "rotation")


def _has_positions(node: _Node) -> bool:
    return any(kind == "position" for kind, _ in node.channels)


def _joint_kind(index: int, node: _Node) -> str:
    if index == 0:
        return "free"
    return {0: "fixed", 1: "revolute"}.get(len(_rotation_axes(node)), "spherical")


def _joint_axis(node: _Node) -> np.ndarray:
    """The unit axis of a joint with one rotation channel, zeros otherwise."""
    axes = _rotation_axes(node)
    return np.eye(3)[_AXES.index(axes)] if len(axes) == 1 else np.zeros(3)


def _columns(node: _Node, kind: str) -> tuple[list[int], list[int]]:
    """Frame columns of a node's channels of ``kind`` and their axis indices (0, 1, 2)."""
    pairs = [
        (node.first_column + c, _AXES.index(a))
        for c, (k, a) in enumerate(node.channels)
        if k == kind
    ]
    return [c for c, _ in pairs], [a for _, a in pairs]


def _rotations(node: _Node, data: np.ndarray) -> np.ndarray:
    """``(num_frames, 4)`` local rotation: the rotation channels composed in the listed order."""
    columns, _ = _columns(node, "rotation")
    if not columns:
        return np.tile([1.0, 0.0, 0.0, 0.0], (data.shape[0], 1))
    return rot.from_euler(data[:, columns], _rotation_axes(node), degrees=True, intrinsic=True)


def _translations(node: _Node, data: np.ndarray, mode: str) -> np.ndarray:
    """``(num_frames, 3)`` local translation in file units (see the module docstring)."""
    out = np.tile(node.offset, (data.shape[0], 1))
    columns, axes = _columns(node, "position")
    if mode == "absolute":
        out[:, axes] = data[:, columns]
    else:
        out[:, axes] += data[:, columns]
    return out


# --- Writing -------------------------------------------------------------------------------------


def write_bvh(
    motion: Motion,
    path: str | os.PathLike,
    *,
    rotation_order: str = "ZXY",
    scale: float = 1.0,
    precision: int = 6,
    position_channels: str = "absolute",
) -> None:
    """Write a motion as a BVH file, atomically (a temporary file renamed over ``path``).

    The root gets ``CHANNELS 6 Xposition Yposition Zposition`` and three rotations, with
    ``OFFSET 0 0 0`` so that readers adding or replacing the offset agree. Every other joint gets
    three rotation channels in ``rotation_order`` (revolute and fixed joints too: their angles
    come out of their rotations), preceded by three position channels for the joints whose
    translation is animated (:meth:`Motion.animated_translation_joints`). A fixed joint without
    children and without animated translation becomes an ``End Site`` (its name is lost:
    :func:`read_bvh` names it ``<parent>_end``). Joints are written depth first; whitespace and
    braces in names become ``_``.

    Args:
        motion: the clip.
        path: the file to write.
        rotation_order: the Euler order of the rotation channels, a permutation of ``"XYZ"``.
        scale: file length units per metre (100 for centimetres).
        precision: decimals printed for every value (degrees and file units).
        position_channels: how readers are to combine position channels with offsets (see
            :func:`read_bvh`): ``"absolute"`` writes the translation itself, ``"relative"`` its
            difference from the rest offset.

    """
    order = rotation_order.upper()
    if sorted(order) != list(_AXES):
        raise BayesGPDMError(f"rotation_order must be a permutation of XYZ, got {rotation_order!r}")
    if not (math.isfinite(scale) and scale > 0):
        raise BayesGPDMError(f"scale must be a positive number, got {scale!r}")
    if position_channels not in _POSITION_MODES:
        raise BayesGPDMError(
            f"position_channels must be one of {_POSITION_MODES}, got {position_channels!r}"
        )
    hierarchy, columns = _format_hierarchy(motion, order, scale, precision, position_channels)
    buf = StringIO()
    np.savetxt(buf, _clean(np.concatenate(columns, axis=1), precision), fmt=f"%.{precision}f")
    text = (
        "HIERARCHY\n" + "".join(hierarchy) + "MOTION\n"
        f"Frames: {motion.num_frames}\nFrame Time: {motion.frame_time!r}\n" + buf.getvalue()
    )
    write_text(path, text)


def _format_hierarchy(
    motion: Motion, order: str, scale: float, precision: int, mode: str
) -> tuple[list[str], list[np.ndarray]]:
    """HIERARCHY lines and, per written joint, its ``(num_frames, k)`` channel values."""
    sk = motion.skeleton
    animated = set(motion.animated_translation_joints())
    names = _bvh_names(sk.names)
    rotation_channels = " ".join(f"{a}rotation" for a in order)
    position_channels = "Xposition Yposition Zposition"
    lines: list[str] = []
    columns: list[np.ndarray] = []

    def number(values) -> str:
        return " ".join(f"{v:.{precision}f}" for v in _clean(np.asarray(values), precision))

    def joint(j: int, depth: int) -> None:
        pad = "\t" * depth
        kids = sk.children(j)
        if j != 0 and sk.kinds[j] == "fixed" and not kids and j not in animated:
            lines.append(f"{pad}End Site\n{pad}{{\n")
            lines.append(f"{pad}\tOFFSET {number(sk.offsets[j] * scale)}\n{pad}}}\n")
            return
        keyword = "ROOT" if j == 0 else "JOINT"
        offset = np.zeros(3) if j == 0 else sk.offsets[j] * scale
        lines.append(f"{pad}{keyword} {names[j]}\n{pad}{{\n\t{pad}OFFSET {number(offset)}\n")
        if j == 0 or j in animated:
            lines.append(f"{pad}\tCHANNELS 6 {position_channels} {rotation_channels}\n")
            columns.append(_written_translation(motion, j, mode) * scale)
        else:
            lines.append(f"{pad}\tCHANNELS 3 {rotation_channels}\n")
        columns.append(rot.to_euler(motion.rotations[:, j], order, degrees=True, intrinsic=True))
        for k in kids:
            joint(k, depth + 1)
        lines.append(f"{pad}}}\n")

    joint(0, 0)
    return lines, columns


def _written_translation(motion: Motion, j: int, mode: str) -> np.ndarray:
    """``(num_frames, 3)`` position-channel values of joint ``j`` in metres."""
    if j == 0:
        return motion.root_translation
    offsets = motion.local_offsets()[:, j]
    return offsets if mode == "absolute" else offsets - motion.skeleton.offsets[j]


def _bvh_names(names: tuple[str, ...]) -> list[str]:
    """Names without whitespace or braces, unique, never empty."""
    used: set[str] = set()
    out = []
    for j, name in enumerate(names):
        clean = _unique(re.sub(r"[\s{}]+", "_", name.strip()) or f"joint{j}", used)
        used.add(clean)
        out.append(clean)
    return out


def _clean(values: np.ndarray, precision: int) -> np.ndarray:
    """Values rounded to ``precision`` decimals, without negative zeros."""
    return np.round(values, precision) + 0.0
