"""Output of the benchmarks: table cells, table heads, the JSON record and where it goes.

Shared by :mod:`.speed` and :mod:`.uncertainty`: numbers in a cell by :func:`fmt`, a head row and
its rule by :func:`header`, a record written atomically (:func:`write_json_atomic`, through
:func:`bayes_gpdm.files.write_text`) and shown as JSON or as the benchmark's table (:func:`show`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any


def fmt(v, spec: str = ".3g") -> str:
    """A table cell: ``-`` for ``None``, ``yes``/``no`` for a bool, a number with ``spec``."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | float):
        return f"{v:{spec}}"
    return str(v)


def header(head: str) -> list[str]:
    """The head row of a table and a rule of its width."""
    return [head, "-" * len(head)]


def write_file(path: str | os.PathLike, text: str) -> None:
    """:func:`bayes_gpdm.files.write_text` (atomic), creating the folder if needed."""
    from ..files import write_text

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    write_text(path, text)


def write_json_atomic(obj: Mapping[str, Any], path: str | os.PathLike) -> None:
    """Write ``obj`` as indented strict JSON atomically."""
    write_file(path, json.dumps(obj, indent=2, allow_nan=False) + "\n")


def show(record: Mapping[str, Any], *, as_json: bool, table: Callable[[Mapping], str]) -> None:
    """Print ``record`` on stdout: indented strict JSON, or ``table(record)``."""
    print(json.dumps(record, indent=2, allow_nan=False) if as_json else table(record))


__all__ = ["fmt", "header", "show", "write_file", "write_json_atomic"]
