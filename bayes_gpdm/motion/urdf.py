"""A URDF reader for articulated humanoids (links as joints of a :class:`Skeleton`).

Each URDF link becomes one skeleton joint placed at the link frame; the skeleton joint is named
after the URDF joint that carries the link (the root after the root link). A chain of fixed
joints with identity origins directly below the base is collapsed into the root (the DeepMimic
humanoid has ``base --fixed--> root``). Joint types map as: ``spherical`` -> spherical,
``revolute``/``continuous`` -> revolute (axis in the parent frame), ``fixed`` -> fixed.
Offsets are multiplied by ``scale`` (the DeepMimic humanoid is used at 0.25).

Movable joints must have an identity ``rpy`` in their origin: a skeleton here has no rest
rotations, so a rotated joint frame would have to be folded into every frame's rotation.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MotionFileError
from ..files import read_input
from .skeleton import Skeleton

_KIND = {
    "spherical": "spherical",
    "revolute": "revolute",
    "continuous": "revolute",
    "fixed": "fixed",
}


@dataclass(frozen=True)
class UrdfGeometry:
    """A link's first collision shape: ``kind`` (box, sphere, capsule, cylinder), origin, size."""

    kind: str
    origin: np.ndarray
    size: np.ndarray


def _vec(elem, attr, default, path, name):
    if elem is None or elem.get(attr) is None:
        return np.array(default, dtype=np.float64)
    try:
        v = np.array([float(x) for x in elem.get(attr).split()], dtype=np.float64)
    except ValueError:
        raise MotionFileError(
            path, f"{name}: {attr}={elem.get(attr)!r} is not a list of numbers"
        ) from None
    if v.shape != (len(default),):
        raise MotionFileError(path, f"{name}: {attr} needs {len(default)} numbers, got {v.size}")
    return v


def read_urdf(path: str | Path, *, scale: float = 1.0, name: str | None = None):
    """Read a URDF into a :class:`Skeleton` (without end effectors) and its collision shapes.

    Returns:
        ``(skeleton, geometry)`` where ``geometry`` maps a skeleton joint name to the
        :class:`UrdfGeometry` of its link's first collision shape (scaled), if any.

    """
    path = Path(path)
    data = read_input(path, "a URDF robot description (XML)")
    try:
        # some URDFs (the bundled humanoid among them) end in stray NUL bytes after </robot>
        root = ET.fromstring(data.rstrip(b"\x00 \t\r\n"))
    except ET.ParseError as e:
        raise MotionFileError(path, f"not a readable URDF (XML) file: {e}") from None
    links = {link.get("name"): link for link in root.findall("link")}
    joints = root.findall("joint")
    child_of = {}
    children: dict[str, list] = {k: [] for k in links}
    for j in joints:
        jn = j.get("name")
        p = j.find("parent")
        c = j.find("child")
        if p is None or c is None or p.get("link") not in links or c.get("link") not in links:
            raise MotionFileError(path, f"joint {jn!r}: parent/child link missing or unknown")
        child_of[c.get("link")] = j
        children[p.get("link")].append(j)
    bases = [k for k in links if k not in child_of]
    if len(bases) != 1:
        raise MotionFileError(path, f"expected one root link, found {bases}")
    base = bases[0]
    # collapse fixed identity joints below the base into the root
    while len(children[base]) == 1 and children[base][0].get("type") == "fixed":
        j = children[base][0]
        o = j.find("origin")
        if np.any(_vec(o, "xyz", [0, 0, 0], path, j.get("name"))) or np.any(
            _vec(o, "rpy", [0, 0, 0], path, j.get("name"))
        ):
            break
        base = j.find("child").get("link")

    names, parents, offsets, kinds, axes, geometry = [], [], [], [], [], {}

    def visit(link, joint, parent_index):
        jn = "root" if joint is None else joint.get("name")
        idx = len(names)
        names.append(jn)
        parents.append(parent_index)
        if joint is None:
            kinds.append("free")
            offsets.append(np.zeros(3))
            axes.append(np.zeros(3))
        else:
            jtype = joint.get("type")
            if jtype not in _KIND:
                raise MotionFileError(path, f"joint {jn!r}: unsupported type {jtype!r}")
            o = joint.find("origin")
            xyz = _vec(o, "xyz", [0, 0, 0], path, jn)
            rpy = _vec(o, "rpy", [0, 0, 0], path, jn)
            if _KIND[jtype] != "fixed" and np.any(np.abs(rpy) > 1e-12):
                raise MotionFileError(
                    path,
                    f"joint {jn!r}: movable joints with a rotated origin (rpy) are not supported",
                )
            kinds.append(_KIND[jtype])
            offsets.append(xyz * scale)
            if _KIND[jtype] == "revolute":
                a = _vec(joint.find("axis"), "xyz", [1, 0, 0], path, jn)
                axes.append(a / np.linalg.norm(a))
            else:
                axes.append(np.zeros(3))
        g = _geometry(links[link], path, scale)
        if g is not None:
            geometry[jn] = g
        for cj in children[link]:
            visit(cj.find("child").get("link"), cj, idx)

    visit(base, None, -1)
    sk = Skeleton(
        tuple(names),
        np.array(parents),
        np.array(offsets),
        tuple(kinds),
        np.array(axes),
        (),
        name or path.stem,
    )
    return sk, geometry


def _geometry(link, path, scale) -> UrdfGeometry | None:
    col = link.find("collision")
    if col is None:
        return None
    o = _vec(col.find("origin"), "xyz", [0, 0, 0], path, link.get("name")) * scale
    g = col.find("geometry")
    if g is None or len(g) == 0:
        return None
    shape = g[0]
    if shape.tag == "box":
        size = _vec(shape, "size", [0, 0, 0], path, link.get("name")) * scale
    elif shape.tag == "sphere":
        size = np.array([float(shape.get("radius", 0.0))]) * scale
    elif shape.tag in ("capsule", "cylinder"):
        size = np.array([float(shape.get("radius", 0.0)), float(shape.get("length", 0.0))]) * scale
    else:
        return None
    return UrdfGeometry(shape.tag, o, size)
