"""Acclaim ASF/AMC files (the CMU motion-capture database format): skeletons and clips.

An ASF file describes a skeleton, an AMC file the frames of one clip on it. :func:`read_asf`
parses an ASF into an :class:`AcclaimSkeleton` (the file's own description, in file units);
:func:`read_amc` reads an AMC against it into a :class:`~bayes_gpdm.motion.motion.Motion`;
:func:`read_asf_amc` does both.

**The Acclaim convention.** Column vectors. Every Euler rotation in these files is about fixed
(world) axes, first letter applied first: angles ``(a1, a2, a3)`` in the order ``XYZ`` give
``R = Rz(a3) Ry(a2) Rx(a1)`` (:func:`~bayes_gpdm.motion.rotations.from_euler` with
``intrinsic=False``).

* Bone ``b`` has an axis frame ``C_b``: the rotation of its ``axis`` angles in the order written
  after them. Per frame it has a motion rotation ``M_b``: the rotation of its ``rx``/``ry``/``rz``
  values in the order these appear in its ``dof`` line (axes it lacks do not rotate).
* Its world orientation is ``W_b = W_parent C_b M_b C_b^-1``. For the root,
  ``W_root = C_root M_root C_root^-1``, with ``C_root`` from the root ``orientation`` in the root
  ``axis`` order and ``M_root`` from the ``RX``/``RY``/``RZ`` values of the AMC ``root`` line, in
  the order of the root ``order`` line.
* The root sits at ``p_root = position + T``: the root ``position`` plus the ``TX``/``TY``/``TZ``
  values of the AMC ``root`` line, on fixed axes.
* Bone ``b`` starts where its parent bone ends (a child of the root starts at ``p_root``) and ends
  at ``start_b + W_b d_b l_b``, with ``d_b`` its unit ``direction`` (world frame, rest pose) and
  ``l_b`` its ``length``.
* Translation dofs ``tx``/``ty``/``tz`` of a bone (rare) move its start by ``W_parent C_b t_b``,
  ``t_b`` read in the bone's axis frame and applied before the bone's rotation. Bone length dofs
  (``l``) are not supported: :func:`read_asf` rejects them.

**As a Skeleton.** Joint 0 is ``"root"`` (kind ``"free"``): ``root_translation = s p_root`` and
``rotations[:, 0] = W_root``. Every bone is a joint named after it, placed at the bone's start,
whose parent is the joint of the parent bone. Its local rotation is ``Q_b = C_b M_b C_b^-1``, so
every rest frame is world aligned and ``W_b = W_parent Q_b`` is the Acclaim orientation. Its rest
offset is therefore the parent bone's vector ``s d_p l_p`` (zero for children of the root); with
translation dofs, ``joint_translations[:, b] = s (d_p l_p + C_b t_b)``. Kinds: 2 or 3 rotational
dofs give ``"spherical"``, 1 gives ``"revolute"`` about ``C_b e`` (``e`` the dof's axis), none
gives ``"fixed"``. Each leaf bone (one without children) gets an extra ``"fixed"`` joint
``<bone>_end`` at its end (offset ``s d_b l_b``), so every bone's end is a joint position.

**Units.** File lengths divided by the ``:units`` ``length`` value ``L`` (default 1) are inches,
so ``s = 0.0254 / L`` metres per file unit (CMU: ``length 0.45``, 1 unit ~= 5.64 cm); ``s``
applies to bone lengths, the root position and the root and bone translations. ASF angles (bone
``axis``, root ``orientation``) are degrees unless ``:units`` says ``angle rad``; ``limits`` are
kept as written. AMC values are in the unit its header names (``:DEGREES`` or ``:RADIANS``); that
header wins over the ASF ``angle``, which applies only to an AMC that names no unit. The world is
y up (as in CMU data). An AMC has no frame rate: ``frame_rate`` (CMU nominal: 120 Hz) sets it.

**Parsing.** ``#`` starts a comment; commas and parentheses are white space (as the Acclaim
specification says); keywords and axis letters are case-insensitive, bone names are not; any line
ending (LF, CRLF, CR) is accepted. ASF sections other than ``:name``, ``:units``, ``:root``,
``:bonedata`` and ``:hierarchy`` (``:version``, ``:documentation``, vendor sections) are skipped,
as are unknown keywords inside a section (``id``, ``bodymass``, ``cofmass``, vendor fields). A bone
needs ``name``, ``direction`` and ``length``; ``axis`` defaults to ``0 0 0 XYZ``. Every bone must
hang from the root in ``:hierarchy``. An AMC holds header lines (``:FULLY-SPECIFIED``,
``:DEGREES``...), then frames: a line holding only the frame number (consecutive numbers), then
one line ``bone v1 v2 ...`` per bone with exactly one value per dof (the ``order`` tokens for the
``root``). Every bone with dofs (and the root) needs its line in every frame: a frame that lacks
one is an error naming the frame's line and the bones, unless ``missing_bones="zero"``, which
fills them with zeros and warns with the number of frames filled. A last frame with fewer bone
lines than the frame before it is taken for a truncated file and rejected either way.
Malformed input raises :class:`~bayes_gpdm.errors.MotionFileError` naming the file and the line.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import BayesGPDMError, MotionFileError, UnknownJointError
from ..files import read_input
from . import rotations as rot
from .motion import Motion
from .skeleton import Skeleton, detect_end_effectors

#: Metres per inch: Acclaim lengths are inches once divided by the ``:units`` ``length``.
INCH = 0.0254
#: Name of the root in ``:hierarchy`` and in AMC files, and of joint 0 of the skeleton.
ROOT = "root"

_ROOT_CHANNELS = ("TX", "TY", "TZ", "RX", "RY", "RZ")
_BONE_DOFS = ("rx", "ry", "rz", "tx", "ty", "tz", "l")
_REQUIRED_SECTIONS = (":root", ":bonedata", ":hierarchy")
_PARSED_SECTIONS = (":name", ":units", *_REQUIRED_SECTIONS)
_SEPARATORS = str.maketrans(",()", "   ")


# --- The parsed ASF ------------------------------------------------------------------------------


@dataclass(frozen=True)
class AcclaimUnits:
    """The ``:units`` section.

    Attributes:
        mass: mass multiplier (kept, unused).
        length: the ``length`` value ``L``: file lengths divided by it are inches.
        angle: ``"deg"`` or ``"rad"``, the unit of the ASF's angles.

    """

    mass: float = 1.0
    length: float = 1.0
    angle: str = "deg"

    @property
    def metres_per_unit(self) -> float:
        """Metres per file length unit, ``0.0254 / length``."""
        return INCH / self.length

    @property
    def degrees(self) -> bool:
        return self.angle == "deg"


@dataclass(frozen=True)
class AcclaimRoot:
    """The ``:root`` section.

    Attributes:
        order: channels of the AMC ``root`` line, e.g. ``("TX", "TY", "TZ", "RX", "RY", "RZ")``;
            the rotation channels also give the order of the root rotation.
        axis: Euler order of ``orientation``, a permutation of ``"XYZ"``.
        position: rest position, file length units.
        orientation: rest orientation angles, ASF angle units.

    """

    order: tuple[str, ...]
    axis: str = "XYZ"
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class AcclaimBone:
    """One ``begin``/``end`` block of ``:bonedata``, linked to its parent by ``:hierarchy``.

    Attributes:
        name: bone name.
        parent: name of the parent bone, or ``"root"``.
        direction: unit direction of the bone in the world frame of the rest pose.
        length: bone length, file length units.
        axis: the ``axis`` angles, ASF angle units.
        axis_order: Euler order of ``axis``, a permutation of ``"XYZ"``.
        dof: the ``dof`` tokens in file order (lower case: ``rx ry rz tx ty tz``).
        limits: one ``(low, high)`` pair per dof, as written (may be infinite), or empty.

    """

    name: str
    parent: str
    direction: tuple[float, float, float]
    length: float
    axis: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis_order: str = "XYZ"
    dof: tuple[str, ...] = ()
    limits: tuple[tuple[float, float], ...] = ()

    @property
    def vector(self) -> np.ndarray:
        """``direction * length``: from the bone's start to its end in the rest pose, file units."""
        return np.asarray(self.direction) * self.length


@dataclass(frozen=True)
class AcclaimSkeleton:
    """A parsed ASF file.

    Attributes:
        name: the ``:name`` value, else the file stem.
        units: the ``:units`` section.
        root: the ``:root`` section.
        bones: every bone, parents before children (depth first, children in ``:hierarchy``
            order).
        path: the file it was read from.

    """

    name: str
    units: AcclaimUnits
    root: AcclaimRoot
    bones: tuple[AcclaimBone, ...]
    path: str | None = None

    @property
    def bone_names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.bones)

    def bone(self, name: str) -> AcclaimBone:
        for b in self.bones:
            if b.name == name:
                return b
        raise UnknownJointError(f"no bone {name!r} in {self.path or self.name}")


# --- Lines and numbers ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Line:
    """A non-blank line: its 1-based number and its tokens (comments and separators removed)."""

    number: int
    tokens: tuple[str, ...]

    @property
    def key(self) -> str:
        return self.tokens[0].lower()

    @property
    def args(self) -> tuple[str, ...]:
        return self.tokens[1:]


def _read_lines(path: Path, what: str) -> tuple[list[_Line], int]:
    """The non-blank lines of a file that should hold ``what``, and its number of lines."""
    raw = read_input(path, what).decode("utf-8-sig", errors="replace").splitlines()
    lines = []
    for number, text in enumerate(raw, start=1):
        tokens = text.split("#", 1)[0].translate(_SEPARATORS).split()
        if tokens:
            lines.append(_Line(number, tuple(tokens)))
    return lines, len(raw)


def _number(path: Path, line: int, what: str, token: str, *, allow_inf: bool = False) -> float:
    """``token`` as a float; raises on a non-number, NaN, and infinity unless ``allow_inf``."""
    try:
        value = float(token)
    except ValueError:
        raise MotionFileError(path, f"{what}: {token!r} is not a number", line=line) from None
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        raise MotionFileError(path, f"{what}: {token!r} is not a finite number", line=line)
    return value


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _vector3(path: Path, line: int, what: str, tokens: tuple[str, ...]) -> tuple[float, ...]:
    if len(tokens) != 3:
        raise MotionFileError(path, f"{what} needs 3 numbers, got {len(tokens)}", line=line)
    return tuple(_number(path, line, what, t) for t in tokens)


def _one_arg(path: Path, ln: _Line) -> str:
    if len(ln.args) != 1:
        raise MotionFileError(
            path, f"{ln.key!r} needs one value, got {len(ln.args)}", line=ln.number
        )
    return ln.args[0]


def _euler_order(path: Path, line: int, token: str) -> str:
    """An Euler order token (``XYZ``, ``zyx``...) as upper case; raises if not a permutation."""
    order = token.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise MotionFileError(
            path, f"{token!r} is not a rotation order (a permutation of XYZ)", line=line
        )
    return order


# --- ASF sections --------------------------------------------------------------------------------


def _split_sections(path: Path, lines: list[_Line]) -> dict[str, tuple[_Line, list[_Line]]]:
    """The ASF's parsed sections by keyword (``":root"``...): header line and body lines."""
    sections: dict[str, tuple[_Line, list[_Line]]] = {}
    body: list[_Line] | None = None
    for ln in lines:
        if ln.key.startswith(":"):
            if ln.key in _PARSED_SECTIONS and ln.key in sections:
                raise MotionFileError(
                    path,
                    f"second {ln.key} section (the first is on line {sections[ln.key][0].number})",
                    line=ln.number,
                )
            body = []
            if ln.key in _PARSED_SECTIONS:
                sections[ln.key] = (ln, body)
        elif body is None:
            raise MotionFileError(
                path,
                f"{ln.tokens[0]!r} before the first section keyword (such as :version)",
                line=ln.number,
            )
        else:
            body.append(ln)
    return sections


def _parse_units(path: Path, body: list[_Line]) -> AcclaimUnits:
    units = AcclaimUnits()
    for ln in body:
        if ln.key in ("mass", "length"):
            value = _number(path, ln.number, ln.key, _one_arg(path, ln))
            if value <= 0:
                raise MotionFileError(
                    path, f"{ln.key} must be positive, got {value}", line=ln.number
                )
            if ln.key == "length" and not math.isfinite(INCH / value):
                raise MotionFileError(
                    path, f"length {value} is too small (metres per unit overflow)", line=ln.number
                )
            units = replace(units, **{ln.key: value})
        elif ln.key == "angle":
            unit = _one_arg(path, ln).lower()
            if not unit.startswith(("deg", "rad")):
                raise MotionFileError(
                    path, f"angle unit must be deg or rad, got {unit!r}", line=ln.number
                )
            units = replace(units, angle=unit[:3])
    return units


def _parse_root(path: Path, header: _Line, body: list[_Line]) -> AcclaimRoot:
    fields: dict[str, object] = {}
    for ln in body:
        if ln.key == "order":
            order = tuple(t.upper() for t in ln.args)
            bad = [t for t in order if t not in _ROOT_CHANNELS]
            if bad or len(set(order)) != len(order):
                raise MotionFileError(
                    path,
                    f"root order must list distinct channels among {' '.join(_ROOT_CHANNELS)}, "
                    f"got {' '.join(ln.args)}",
                    line=ln.number,
                )
            fields["order"] = order
        elif ln.key == "axis":
            fields["axis"] = _euler_order(path, ln.number, _one_arg(path, ln))
        elif ln.key in ("position", "orientation"):
            fields[ln.key] = _vector3(path, ln.number, ln.key, ln.args)
    if "order" not in fields:
        raise MotionFileError(
            path,
            ":root has no 'order' line (the channels of the AMC root line)",
            line=header.number,
        )
    return AcclaimRoot(**fields)


def _bone_blocks(path: Path, body: list[_Line]) -> list[tuple[_Line, list[_Line]]]:
    """The ``begin`` line and the lines inside of every ``begin``/``end`` block of :bonedata."""
    blocks: list[tuple[_Line, list[_Line]]] = []
    inside: list[_Line] | None = None
    for ln in body:
        if ln.key == "begin":
            if inside is not None:
                raise MotionFileError(
                    path,
                    f"'begin' inside the bone begun on line {blocks[-1][0].number} (missing 'end')",
                    line=ln.number,
                )
            inside = []
            blocks.append((ln, inside))
        elif ln.key == "end":
            if inside is None:
                raise MotionFileError(path, "'end' without 'begin'", line=ln.number)
            inside = None
        elif inside is None:
            raise MotionFileError(
                path, f"{ln.tokens[0]!r} outside a bone's begin/end block", line=ln.number
            )
        else:
            inside.append(ln)
    if inside is not None:
        raise MotionFileError(path, "the bone begun here has no 'end'", line=blocks[-1][0].number)
    return blocks


def _join_continuations(path: Path, lines: list[_Line]) -> list[_Line]:
    """Lines of a bone block with ``limits`` continuation lines (numbers only) appended."""
    joined: list[_Line] = []
    for ln in lines:
        if _is_number(ln.tokens[0]):
            if not joined or joined[-1].key != "limits":
                raise MotionFileError(
                    path, f"numbers without a keyword: {' '.join(ln.tokens)}", line=ln.number
                )
            joined[-1] = _Line(joined[-1].number, joined[-1].tokens + ln.tokens)
        else:
            joined.append(ln)
    return joined


def _parse_dof(path: Path, ln: _Line) -> tuple[str, ...]:
    dof = tuple(t.lower() for t in ln.args)
    bad = [t for t in dof if t not in _BONE_DOFS]
    if bad or len(set(dof)) != len(dof):
        raise MotionFileError(
            path,
            f"dof must list distinct tokens among rx ry rz tx ty tz, got {' '.join(ln.args)}",
            line=ln.number,
        )
    if "l" in dof:
        raise MotionFileError(path, "bone length dofs ('l') are not supported", line=ln.number)
    return dof


def _parse_limits(path: Path, ln: _Line) -> tuple[tuple[float, float], ...]:
    values = [_number(path, ln.number, "limits", t, allow_inf=True) for t in ln.args]
    if len(values) % 2:
        raise MotionFileError(
            path, f"limits need (low high) pairs, got {len(values)} numbers", line=ln.number
        )
    return tuple(zip(values[::2], values[1::2], strict=True))


def _parse_bone(path: Path, begin: _Line, lines: list[_Line]) -> AcclaimBone:
    """One bone block; its ``parent`` is left empty for :func:`_link_bones` to fill."""
    fields: dict[str, object] = {}
    where: dict[str, int] = {}
    for ln in _join_continuations(path, lines):
        where[ln.key] = ln.number
        if ln.key == "name":
            fields["name"] = _one_arg(path, ln)
        elif ln.key == "direction":
            fields["direction"] = _vector3(path, ln.number, "direction", ln.args)
        elif ln.key == "length":
            fields["length"] = _number(path, ln.number, "length", _one_arg(path, ln))
        elif ln.key == "axis":
            if len(ln.args) != 4:
                raise MotionFileError(
                    path,
                    "axis needs three angles and a rotation order, e.g. 'axis 0 0 20 XYZ'",
                    line=ln.number,
                )
            fields["axis"] = _vector3(path, ln.number, "axis", ln.args[:3])
            fields["axis_order"] = _euler_order(path, ln.number, ln.args[3])
        elif ln.key == "dof":
            fields["dof"] = _parse_dof(path, ln)
        elif ln.key == "limits":
            fields["limits"] = _parse_limits(path, ln)
    label = f"bone {fields['name']!r}" if "name" in fields else "this bone"
    missing = [k for k in ("name", "direction", "length") if k not in fields]
    if missing:
        raise MotionFileError(path, f"{label} has no {' and no '.join(missing)}", line=begin.number)
    length = fields["length"]
    if length < 0:
        raise MotionFileError(path, f"{label}: negative length {length}", line=where["length"])
    d = np.asarray(fields["direction"], dtype=np.float64)
    big = float(np.abs(d).max())
    d = d / big if big > 0 else d  # scaled first: |d|^2 overflows past ~1e154 (fuzzing)
    norm = float(np.linalg.norm(d))
    if norm == 0 and length > 0:
        raise MotionFileError(path, f"{label}: zero direction", line=where["direction"])
    if norm > 0:
        fields["direction"] = tuple(float(v) / norm for v in d)
    n_dof, n_lim = len(fields.get("dof", ())), len(fields.get("limits", ()))
    if n_lim and n_lim != n_dof:
        raise MotionFileError(
            path, f"{label}: {n_lim} limits for {n_dof} dofs", line=where["limits"]
        )
    return AcclaimBone(parent="", **fields)


def _parse_bonedata(path: Path, body: list[_Line]) -> list[AcclaimBone]:
    bones: list[AcclaimBone] = []
    seen: dict[str, int] = {}
    for begin, lines in _bone_blocks(path, body):
        bone = _parse_bone(path, begin, lines)
        if bone.name == ROOT:
            raise MotionFileError(path, f"a bone may not be called {ROOT!r}", line=begin.number)
        if bone.name in seen:
            raise MotionFileError(
                path,
                f"bone {bone.name!r} is defined twice (first on line {seen[bone.name]})",
                line=begin.number,
            )
        seen[bone.name] = begin.number
        bones.append(bone)
    return bones


def _parse_hierarchy(
    path: Path, body: list[_Line], names: set[str]
) -> tuple[dict[str, list[str]], dict[str, tuple[str, int]]]:
    """Children of every node (file order) and, per bone, its parent and the line naming it."""
    children: dict[str, list[str]] = {}
    parent: dict[str, tuple[str, int]] = {}
    for ln in body:
        if ln.key in ("begin", "end") and not ln.args:
            continue
        head, *kids = ln.tokens
        if head != ROOT and head not in names:
            raise MotionFileError(path, f"unknown bone {head!r} in :hierarchy", line=ln.number)
        for kid in kids:
            if kid == ROOT:
                raise MotionFileError(path, "the root cannot be a child", line=ln.number)
            if kid not in names:
                raise MotionFileError(path, f"unknown bone {kid!r} in :hierarchy", line=ln.number)
            if kid in parent:
                raise MotionFileError(
                    path,
                    f"bone {kid!r} already has parent {parent[kid][0]!r} (line {parent[kid][1]})",
                    line=ln.number,
                )
            parent[kid] = (head, ln.number)
            children.setdefault(head, []).append(kid)
    return children, parent


def _depth_first(children: dict[str, list[str]]) -> list[str]:
    """Bones reachable from the root, parents before children, siblings in file order."""
    order: list[str] = []
    stack = list(reversed(children.get(ROOT, [])))
    while stack:
        name = stack.pop()
        order.append(name)
        stack.extend(reversed(children.get(name, [])))
    return order


def _chain_above(start: str, parent: dict[str, tuple[str, int]]) -> list[str]:
    """The parent chain from ``start`` (a bone that does not reach the root) up to a bone
    without a parent, or round a cycle back to the first bone repeated (not included).
    """
    chain = [start]
    while chain[-1] in parent and parent[chain[-1]][0] not in chain:
        chain.append(parent[chain[-1]][0])
    return chain


def _link_bones(
    path: Path, bones: list[AcclaimBone], header: _Line, body: list[_Line]
) -> tuple[AcclaimBone, ...]:
    """The bones with their parents, ordered depth first from the root."""
    by_name = {b.name: b for b in bones}
    children, parent = _parse_hierarchy(path, body, set(by_name))
    order = _depth_first(children)
    for b in bones:
        if b.name in order:
            continue
        chain = _chain_above(b.name, parent)
        if chain[-1] not in parent:  # hangs from a bone that hangs from nothing
            below = f" (the parent of {chain[-2]!r})" if len(chain) > 1 else ""
            raise MotionFileError(
                path, f"bone {chain[-1]!r}{below} is not in :hierarchy", line=header.number
            )
        cycle = chain[chain.index(parent[chain[-1]][0]) :]
        raise MotionFileError(
            path,
            f"cycle in :hierarchy: {' -> '.join(reversed([*cycle, cycle[0]]))}",
            line=min(parent[c][1] for c in cycle),
        )
    return tuple(replace(by_name[n], parent=parent[n][0]) for n in order)


def read_asf(path: str | Path) -> AcclaimSkeleton:
    """Read an Acclaim skeleton (ASF) file.

    Args:
        path: the ASF file.

    Returns:
        The parsed skeleton, in the file's units (see the module docstring).

    Raises:
        MotionFileError: on malformed input, naming the file and the line.

    """
    path = Path(path)
    lines, n_lines = _read_lines(path, "an Acclaim skeleton (.asf)")
    if not lines:
        raise MotionFileError(
            path,
            "no content (empty, or only comments): expected an Acclaim skeleton with "
            ":root, :bonedata and :hierarchy sections",
        )
    sections = _split_sections(path, lines)
    for key in _REQUIRED_SECTIONS:
        if key not in sections:
            raise MotionFileError(
                path,
                f"no {key} section (an ASF needs :root, :bonedata and :hierarchy)",
                line=n_lines,
            )
    name = " ".join(sections[":name"][0].args) if ":name" in sections else ""
    units = sections.get(":units")
    bones = _parse_bonedata(path, sections[":bonedata"][1])
    return AcclaimSkeleton(
        name=name or path.stem,
        units=_parse_units(path, units[1]) if units else AcclaimUnits(),
        root=_parse_root(path, *sections[":root"]),
        bones=_link_bones(path, bones, *sections[":hierarchy"]),
        path=str(path),
    )


# --- AMC frames ----------------------------------------------------------------------------------


def _channels(asf: AcclaimSkeleton) -> dict[str, tuple[str, ...]]:
    """The channels of every AMC line name: the root ``order`` and each bone's ``dof``."""
    return {ROOT: asf.root.order} | {b.name: b.dof for b in asf.bones}


def _is_frame_number(ln: _Line) -> bool:
    return len(ln.tokens) == 1 and ln.tokens[0].isascii() and ln.tokens[0].isdigit()


def _parse_amc(
    path: Path, channels: dict[str, tuple[str, ...]], missing_bones: str
) -> tuple[list[dict[str, tuple[float, ...]]], bool | None]:
    """The values of every frame by line name, and whether the header says degrees (or None)."""
    lines, n_lines = _read_lines(path, "an Acclaim motion (.amc)")
    if not lines:
        raise MotionFileError(
            path,
            "no content (empty, or only comments): expected Acclaim motion frames "
            "(a frame number line, then one line per bone)",
        )
    frames: list[dict[str, tuple[float, ...]]] = []
    heads: list[_Line] = []  # each frame's number line
    degrees = None
    number = -1
    for ln in lines:
        if ln.key.startswith(":"):
            if frames:
                raise MotionFileError(
                    path, f"header {ln.tokens[0]} after frame data", line=ln.number
                )
            if ln.key in (":degrees", ":radians"):
                degrees = ln.key == ":degrees"
            continue
        if _is_frame_number(ln):
            if frames and int(ln.tokens[0]) != number + 1:
                raise MotionFileError(
                    path,
                    f"frame number {ln.tokens[0]} out of sequence (expected {number + 1})",
                    line=ln.number,
                )
            number = int(ln.tokens[0])
            frames.append({})
            heads.append(ln)
            continue
        if not frames:
            raise MotionFileError(
                path, f"{ln.tokens[0]!r} before the first frame number", line=ln.number
            )
        frame, bone, values = frames[-1], ln.tokens[0], ln.args
        if bone not in channels:
            raise MotionFileError(
                path,
                f"unknown bone {bone!r} (not in the ASF)",
                line=ln.number,
                frame=len(frames) - 1,
            )
        if bone in frame:
            raise MotionFileError(
                path,
                f"bone {bone!r} appears twice in frame {number}",
                line=ln.number,
                frame=len(frames) - 1,
            )
        expected = channels[bone]
        if len(values) != len(expected):
            raise MotionFileError(
                path,
                f"bone {bone!r} has {len(expected)} dofs ({' '.join(expected) or 'none'}) "
                f"but {len(values)} values",
                line=ln.number,
                frame=len(frames) - 1,
            )
        frame[bone] = tuple(_number(path, ln.number, f"bone {bone!r}", v) for v in values)
    if not frames:
        raise MotionFileError(path, "no frames (no frame number line)", line=n_lines)
    if len(frames) > 1 and len(frames[-1]) < len(frames[-2]):
        raise MotionFileError(
            path,
            f"the last frame ({number}) has {len(frames[-1])} bone lines, the one before "
            f"{len(frames[-2])}: the file seems truncated",
            line=n_lines,
            frame=len(frames) - 1,
        )
    _check_missing_bones(path, frames, heads, channels, missing_bones)
    return frames, degrees


#: What :func:`read_amc` does with a frame that lacks a bone line.
MISSING_BONES = ("error", "zero")


def _check_missing_bones(path, frames, heads, channels, missing_bones: str) -> None:
    """Raise on frames without a line for a bone with dofs, or warn that they are zero-filled."""
    required = [name for name, ch in channels.items() if ch]
    short = [(t, [b for b in required if b not in f]) for t, f in enumerate(frames)]
    short = [(t, bones) for t, bones in short if bones]
    if not short:
        return
    t, bones = short[0]
    count = f"{len(short)} of {len(frames)} frames lack bone lines"
    names = ", ".join(repr(b) for b in bones[:4]) + (
        f" and {len(bones) - 4} more" if len(bones) > 4 else ""
    )
    if missing_bones == "error":
        raise MotionFileError(
            path,
            f"frame {heads[t].tokens[0]} has no line for {names} ({count}); every bone with "
            "dofs needs a line "
            "in every frame (missing_bones='zero', --amc-missing zero: fill them with zeros)",
            line=heads[t].number,
            frame=t,
        )
    warnings.warn(
        f"{path}: {count} (the first, frame {heads[t].tokens[0]} on line {heads[t].number}, "
        f"lacks {names}); their values are set to zero",
        stacklevel=4,
    )


def _value_arrays(
    frames: list[dict[str, tuple[float, ...]]], channels: dict[str, tuple[str, ...]]
) -> dict[str, np.ndarray]:
    """``(num_frames, num_channels)`` values per line name, zero where a frame lacks the line
    (which :func:`_check_missing_bones` allowed).
    """
    out = {name: np.zeros((len(frames), len(ch))) for name, ch in channels.items()}
    for t, frame in enumerate(frames):
        for name, values in frame.items():
            out[name][t] = values
    return out


# --- Conversion to Skeleton and Motion -----------------------------------------------------------


def _euler(angles: np.ndarray, order: str, degrees: bool) -> np.ndarray:
    """Fixed-axis Euler rotations ``(..., 4)``, first axis of ``order`` applied first."""
    angles = np.asarray(angles, dtype=np.float64)
    if not order:
        return np.broadcast_to([1.0, 0.0, 0.0, 0.0], (*angles.shape[:-1], 4)).copy()
    return rot.from_euler(angles, order, degrees=degrees, intrinsic=False)


def _split_channels(tokens: tuple[str, ...], kind: str) -> tuple[list[int], str]:
    """Columns of the rotation (``kind="r"``) or translation (``"t"``) channels and their axes."""
    picked = [(i, t[1].lower()) for i, t in enumerate(tokens) if t[0].lower() == kind]
    return [i for i, _ in picked], "".join(a for _, a in picked)


def _motion_rotation(values: np.ndarray, tokens: tuple[str, ...], degrees: bool) -> np.ndarray:
    """``M`` per frame ``(n, 4)`` from the rotation channels of ``values`` ``(n, len(tokens))``."""
    columns, axes = _split_channels(tokens, "r")
    return _euler(values[:, columns], axes, degrees)


def _translation(values: np.ndarray, tokens: tuple[str, ...]) -> np.ndarray:
    """``(n, 3)`` translation from the translation channels (missing axes zero)."""
    out = np.zeros((values.shape[0], 3))
    for column, axis in zip(*_split_channels(tokens, "t"), strict=True):
        out[:, "xyz".index(axis)] = values[:, column]
    return out


def _conjugate_by(c: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``C M C^-1`` as quaternions, ``c`` ``(4,)`` and ``m`` ``(n, 4)``."""
    return rot.multiply(rot.multiply(c, m), rot.conjugate(c))


def _axis_frame(bone: AcclaimBone, degrees: bool) -> np.ndarray:
    """``C_b`` as a quaternion."""
    return _euler(bone.axis, bone.axis_order, degrees)


def _joint_kind(bone: AcclaimBone, c: np.ndarray) -> tuple[str, np.ndarray]:
    """Kind and (revolute) axis in the parent frame of the joint of ``bone``."""
    _, axes = _split_channels(bone.dof, "r")
    if len(axes) >= 2:
        return "spherical", np.zeros(3)
    if len(axes) == 1:
        return "revolute", rot.to_matrix(c) @ np.eye(3)["xyz".index(axes)]
    return "fixed", np.zeros(3)


def _joint_names(asf: AcclaimSkeleton) -> list[str]:
    """Joint names in skeleton order: root, then each bone followed by its ``_end`` if a leaf."""
    parents = {b.parent for b in asf.bones}
    names = [ROOT]
    for b in asf.bones:
        names.append(b.name)
        if b.name not in parents:
            names.append(f"{b.name}_end")
    return names


def skeleton_from_asf(asf: AcclaimSkeleton) -> Skeleton:
    """The :class:`Skeleton` of a parsed ASF, in metres, without end effectors.

    See the module docstring for the joints, their offsets, kinds and axes.
    """
    names = _joint_names(asf)
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise MotionFileError(asf.path, f"bone names clash with the added end joints: {dup}")
    index = {n: j for j, n in enumerate(names)}
    scale = asf.units.metres_per_unit
    parents = np.full(len(names), -1)
    offsets = np.zeros((len(names), 3))
    axes = np.zeros((len(names), 3))
    kinds = ["free"] + ["fixed"] * (len(names) - 1)
    for b in asf.bones:
        j = index[b.name]
        parents[j] = index[b.parent]
        if b.parent != ROOT:
            offsets[j] = asf.bone(b.parent).vector * scale
        kinds[j], axes[j] = _joint_kind(b, _axis_frame(b, asf.units.degrees))
        end = index.get(f"{b.name}_end")
        if end is not None:
            parents[end] = j
            offsets[end] = b.vector * scale
    name = Path(asf.path).stem if asf.path else asf.name
    return Skeleton(tuple(names), parents, offsets, tuple(kinds), axes, name=name)


def _root_rotation(asf: AcclaimSkeleton, values: np.ndarray, degrees: bool) -> np.ndarray:
    """``W_root = C_root M_root C_root^-1`` per frame, ``(n, 4)``."""
    root = asf.root
    c = _euler(root.orientation, root.axis, asf.units.degrees)
    return _conjugate_by(c, _motion_rotation(values, root.order, degrees))


def _root_translation(asf: AcclaimSkeleton, values: np.ndarray) -> np.ndarray:
    """``s (position + T)`` per frame, ``(n, 3)`` metres."""
    p = np.asarray(asf.root.position) + _translation(values, asf.root.order)
    return p * asf.units.metres_per_unit


def _local_rotations(
    asf: AcclaimSkeleton, skeleton: Skeleton, values: dict[str, np.ndarray], degrees: bool
) -> np.ndarray:
    """``(n, num_joints, 4)``: ``W_root``, ``C_b M_b C_b^-1`` per bone, identity at ``_end``."""
    rotations = np.zeros((values[ROOT].shape[0], skeleton.num_joints, 4))
    rotations[..., 0] = 1.0
    rotations[:, 0] = _root_rotation(asf, values[ROOT], degrees)
    for b in asf.bones:
        m = _motion_rotation(values[b.name], b.dof, degrees)
        rotations[:, skeleton.index(b.name)] = _conjugate_by(_axis_frame(b, asf.units.degrees), m)
    return rotations


def _joint_translations(
    asf: AcclaimSkeleton, skeleton: Skeleton, values: dict[str, np.ndarray]
) -> np.ndarray | None:
    """``(n, num_joints, 3)`` offsets plus ``s C_b t_b`` of translating bones, or None if none."""
    moving = [b for b in asf.bones if _split_channels(b.dof, "t")[0]]
    if not moving:
        return None
    n = values[ROOT].shape[0]
    out = np.broadcast_to(skeleton.offsets, (n, *skeleton.offsets.shape)).copy()
    for b in moving:
        c = rot.to_matrix(_axis_frame(b, asf.units.degrees))
        t = _translation(values[b.name], b.dof)
        out[:, skeleton.index(b.name)] += t @ c.T * asf.units.metres_per_unit
    return out


def read_amc(
    path: str | Path,
    asf: AcclaimSkeleton | str | Path,
    *,
    end_effectors: dict[str, str] | None = None,
    require_feet: bool = True,
    name: str | None = None,
    frame_rate: float = 120.0,
    missing_bones: str = "error",
) -> Motion:
    """Read an Acclaim motion (AMC) file played on an ASF skeleton.

    Args:
        path: the AMC file.
        asf: the skeleton, parsed (:func:`read_asf`) or as the path of its ASF file.
        end_effectors: end-effector name -> joint name, to override or complete the search by
            the usual names (``lfoot``, ``ltoes``, ``lhand``/``lwrist``...); see
            :func:`~bayes_gpdm.motion.skeleton.detect_end_effectors`.
        require_feet: raise if no left or right foot is found.
        name: the motion's name; the AMC file stem by default.
        frame_rate: frames per second (an AMC does not say; CMU clips are 120 Hz).
        missing_bones: a frame without a line for a bone with dofs is an error (``"error"``),
            or ``"zero"``: those values are zero, with a warning counting the frames.

    Returns:
        The clip, in metres and radians, y up (see the module docstring for the joints).

    Raises:
        MotionFileError: on malformed input, naming the file and the line.
        EndEffectorNotFoundError: if ``require_feet`` and no foot is found.

    """
    if not (math.isfinite(frame_rate) and frame_rate > 0):
        raise BayesGPDMError(f"frame_rate must be positive, got {frame_rate}")
    if missing_bones not in MISSING_BONES:
        raise BayesGPDMError(f"missing_bones must be one of {MISSING_BONES}, got {missing_bones!r}")
    path = Path(path)
    if not isinstance(asf, AcclaimSkeleton):
        asf = read_asf(asf)
    channels = _channels(asf)
    frames, degrees = _parse_amc(path, channels, missing_bones)
    values = _value_arrays(frames, channels)
    skeleton = detect_end_effectors(
        skeleton_from_asf(asf), end_effectors, source=asf.path, require_feet=require_feet
    )
    degrees = asf.units.degrees if degrees is None else degrees
    return Motion(
        skeleton=skeleton,
        frame_time=1.0 / frame_rate,
        root_translation=_root_translation(asf, values[ROOT]),
        rotations=_local_rotations(asf, skeleton, values, degrees),
        joint_translations=_joint_translations(asf, skeleton, values),
        name=name or path.stem,
    )


def read_asf_amc(asf_path: str | Path, amc_path: str | Path, **kwargs) -> Motion:
    """Read an ASF skeleton and an AMC motion on it: ``read_amc(amc_path, asf_path, **kwargs)``."""
    return read_amc(amc_path, read_asf(asf_path), **kwargs)
