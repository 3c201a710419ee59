"""The cells of a study: one experiment each, keyed by a hash of everything it depends on.

A cell is one clip at one grid point (:func:`grid_points`): the report's experiment
(:func:`~bayes_gpdm.report.build.build_report`) trained on that clip with the grid point's
settings and seed, scored on its source's held-out clips, written to
``<out>/cells/<name>/`` with the same files as ``bayes-gpdm report`` (the page, ``summary.json``,
InferenceData...), atomically and resumably: the report's own staging renames a complete folder
into place, and its chains resume after an interruption.

The folder's name ends with the cell's key (:func:`cell_key`), a hash of the clip's bytes (and
its labels', skeleton's and held-out clips'), the reading options, the settings and the seed. A
study rerun skips every cell whose folder holds a finished report of that key
(:func:`is_finished`); a change of any input gives a new key and a new cell. A cell that raises
is recorded in ``<out>/cells/<name>.error.json`` (message and traceback; removed when the cell
later succeeds) and the study goes on.

:func:`run_cell` is what a Dask worker runs; it takes and returns plain, picklable values.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from ..errors import BayesGPDMError
from ..serialize import to_jsonable
from .config import GRID_KEYS, Source, StudyConfig, settings_for


@dataclass(frozen=True)
class Cell:
    """One task of a study.

    Attributes:
        source: the clip and how to read it.
        point: the grid point (``{key: value}`` for every key of
            :data:`~bayes_gpdm.study.config.GRID_KEYS`).
        settings: the ``[settings]`` overrides.
        folder: the cell's result folder.
        key: :func:`cell_key` of the above.
    """

    source: Source
    point: dict
    settings: dict
    folder: str
    key: str

    @property
    def name(self) -> str:
        return Path(self.folder).name

    @property
    def variant(self) -> dict:
        """The grid point less its seed: cells of one variant and clip differ only in seed."""
        return {k: v for k, v in self.point.items() if k != "seed"}


@dataclass(frozen=True)
class CellResult:
    """What a cell's run reports back (plain values).

    Attributes:
        name: the cell's folder name.
        status: ``"done"`` (run now), ``"skipped"`` (finished before) or ``"error"``.
        seconds: wall time of the run in the worker (0 for skipped).
        error: the error's message (for ``"error"``).
        worker: ``host:pid`` of the process that ran it.
        cell_in_worker: how many cells this worker process ran before this one (compiled
            functions of earlier cells of the same shapes are reused).
    """

    name: str
    status: str
    seconds: float = 0.0
    error: str | None = None
    worker: str = ""
    cell_in_worker: int = 0


def grid_points(grid: dict) -> list[dict]:
    """Every combination of the grid's values, in the keys' order of
    :data:`~bayes_gpdm.study.config.GRID_KEYS` (the last key varies fastest); ``models`` is not
    an axis: every cell fits all of them, paired.
    """
    keys = [k for k in GRID_KEYS if k in grid and k != "models"]
    return [
        dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(grid[k] for k in keys))
    ]


def _file_digest(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _identity(name: str) -> dict:
    """A clip by name (bundled) or by its path and the hash of its bytes (a file)."""
    if os.path.isabs(name):
        return {"file": name, "sha256": _file_digest(name)}
    return {"clip": name}


def cell_key(source: Source, point: dict, settings: dict) -> str:
    """Hash (16 hex digits) of everything a cell's numbers depend on: the clip's and held-out
    clips' identities (a file by its bytes), the files among the options (labels, ASF) by their
    bytes, every other option, the grid point and the settings overrides.
    """
    files = {k: _identity(v) for k, v in source.options.items() if k in ("labels", "asf")}
    doc = {
        "clip": _identity(source.clip),
        "heldout": [_identity(h) for h in source.heldout],
        "options": {k: v for k, v in source.options.items() if k not in files} | files,
        "point": point,
        "settings": settings,
    }
    text = json.dumps(to_jsonable(doc), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _slug(source: Source, point: dict) -> str:
    from ..report.build import clip_slug

    return f"{clip_slug(source.clip)}-seed{point['seed']}"


def study_cells(config: StudyConfig) -> list[Cell]:
    """Every cell of the study: the sources' clips (outer) by the grid points (inner)."""
    cells = []
    for src in config.sources:
        for point in grid_points(config.grid):
            key = cell_key(src, point, config.settings)
            folder = config.out / "cells" / f"{_slug(src, point)}-{key}"
            cells.append(Cell(src, point, dict(config.settings), str(folder), key))
    return cells


def is_finished(cell: Cell) -> bool:
    """The cell's folder holds a finished report of this cell (its ``summary.json`` with this
    key): the report's staging renames only complete folders into place.
    """
    try:
        summary = json.loads((Path(cell.folder) / "summary.json").read_text(encoding="utf-8"))
        return summary["report"]["inputs"]["cell"] == cell.key
    except (OSError, ValueError, KeyError, TypeError):
        return False


def error_path(cell: Cell) -> Path:
    """Where a failed cell's error is recorded: ``<out>/cells/<name>.error.json``."""
    return Path(cell.folder).with_name(f"{cell.name}.error.json")


def read_source(name: str, options: dict):
    """The motion ``name`` read with a source's options (resampled to ``fps`` when given)."""
    from ..motion.io import load_motion
    from ..motion.resample import resample

    m = load_motion(
        name,
        asf=options.get("asf"),
        end_effectors=dict(options.get("end_effector", {})),
        bvh_units=options.get("units"),
        bvh_scale=options.get("scale"),
        drop_first_frame=options.get("drop_first_frame"),  # absent: dropped if a T-pose
        amc_frame_rate=float(options.get("amc_rate", 120.0)),
        amc_missing_bones=options.get("amc_missing", "error"),
    )
    return resample(m, float(options["fps"])) if options.get("fps") else m


def cell_inputs(cell: Cell) -> dict:
    """The cell as ``summary.json`` echoes it (``report.inputs``): the clip, held-out clips,
    options, grid point, settings and key.
    """
    return to_jsonable(
        {
            "study_cell": True,
            "cell": cell.key,
            "source": [cell.source.clip],
            "heldout": list(cell.source.heldout),
            "options": cell.source.options,
            "grid_point": cell.point,
            "settings_overrides": cell.settings,
        }
    )


_CELLS_RUN = [0]  # cells this process ran (the compiled-function reuse a worker gives)


def run_cell(cell: Cell) -> CellResult:
    """Run one cell to its folder (what a worker executes); a finished cell is skipped.

    Errors of the cell's own (a bad file, a failed fit: any :class:`Exception`) are recorded
    in :func:`error_path` and returned as ``status="error"``; a killed process is the
    scheduler's to retry (the report resumes its chains).
    """
    import socket

    import jax

    from ..config import require_float64
    from ..contacts import label_contacts, read_labels_csv, rename_states
    from ..files import write_text
    from ..report.build import build_report

    jax.config.update("jax_enable_x64", True)
    require_float64()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    if is_finished(cell):
        return CellResult(cell.name, "skipped", worker=worker)
    before = _CELLS_RUN[0]
    _CELLS_RUN[0] += 1
    t0 = time.perf_counter()
    err = error_path(cell)
    try:
        opts = cell.source.options
        motion = read_source(cell.source.clip, opts)
        labels = (
            read_labels_csv(opts["labels"], motion.num_frames)
            if opts.get("labels")
            else label_contacts(motion)
        )
        if opts.get("rename"):
            labels = rename_states(labels, dict(opts["rename"]))
        heldout = [read_source(h, opts) for h in cell.source.heldout]
        settings = settings_for(
            cell.settings, cell.point, cyclic=opts.get("cyclic"), rename=opts.get("rename")
        )
        build_report(
            motion.with_contacts(labels),
            labels,
            cell.folder,
            seed=int(cell.point["seed"]),
            settings=settings,
            heldout=heldout or None,
            preset=str(cell.point["preset"]),
            inputs=cell_inputs(cell),
        )
    except Exception as e:  # a cell's own failure: recorded, the study goes on
        seconds = round(time.perf_counter() - t0, 2)
        message = f"{type(e).__name__}: {e}" if not isinstance(e, BayesGPDMError) else str(e)
        record = {
            "cell": cell.key,
            "clip": cell.source.clip,
            "grid_point": cell.point,
            "error": message,
            "traceback": traceback.format_exc(),
            "seconds": seconds,
            "worker": worker,
        }
        err.parent.mkdir(parents=True, exist_ok=True)
        write_text(err, json.dumps(to_jsonable(record), indent=2))
        return CellResult(cell.name, "error", seconds, message, worker, before)
    err.unlink(missing_ok=True)
    return CellResult(cell.name, "done", round(time.perf_counter() - t0, 2), None, worker, before)


def cell_record(cell: Cell) -> dict:
    """The cell's entry of ``study.json``: its inputs and folder (relative to the study)."""
    return {
        "name": cell.name,
        "key": cell.key,
        "clip": cell.source.clip,
        "heldout": list(cell.source.heldout),
        "grid_point": dict(cell.point),
        "folder": f"cells/{cell.name}",
        "source_entry": cell.source.entry,
    }


__all__ = [
    "Cell",
    "CellResult",
    "cell_inputs",
    "cell_key",
    "cell_record",
    "error_path",
    "grid_points",
    "is_finished",
    "read_source",
    "run_cell",
    "study_cells",
]
