"""``bayes-gpdm study CONFIG``: every cell on Dask, then the pooled answer and its page.

:func:`run` checks the output folder, takes its lock (one study per folder), runs the
unfinished cells (:func:`~bayes_gpdm.study.engine.run_study`), and writes::

    <out>/index.html      the study page (:mod:`~bayes_gpdm.study.page`)
    <out>/study.json      every number of it (:func:`study_summary`)
    <out>/cells/<name>/   each cell's report folder (the same files as ``bayes-gpdm report``)
    <out>/cells/<name>.error.json   a failed cell's error and traceback

``study.json`` and ``index.html`` are written atomically, after the cells; a rerun skips the
finished cells and writes both again from every cell's folder.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from ..errors import BayesGPDMError
from ..serialize import to_jsonable
from .cells import Cell, CellResult, cell_record, study_cells
from .config import StudyConfig
from .pooled import clip_effect, pooled_effects

#: Names a study folder holds (anything else in it is a user's file).
STUDY_FILES = ("index.html", "study.json", "cells")


def check_study_folder(out: Path, *, force: bool = False) -> None:
    """``out`` is new, empty or an earlier study's (a ``study.json`` and only study files);
    otherwise :class:`BayesGPDMError` naming a file that is not a study's. With ``force`` a
    folder of other files is used too: a study adds ``cells/``, ``study.json`` and
    ``index.html`` and never removes a file of the folder.
    """
    if not out.exists():
        return
    if not out.is_dir():
        raise BayesGPDMError(f"--out {out}: exists and is not a folder")
    if force:
        return
    entries = sorted(p.name for p in out.iterdir())
    foreign = [e for e in entries if e not in STUDY_FILES]
    if entries and (foreign or "study.json" not in entries and "cells" not in entries):
        what = f"e.g. {foreign[0]!r}" if foreign else "no study.json"
        raise BayesGPDMError(
            f"--out {out}: the folder holds files that are not a bayes_gpdm study ({what}); "
            "give a new or empty folder, or an earlier study's (or --force to add the study "
            "to it)"
        )


def _cell_entry(cell: Cell, result: CellResult) -> dict:
    from ..report.verdict import failed_checks

    entry = cell_record(cell) | {
        "status": result.status,
        "seconds": result.seconds,
        "worker": result.worker,
        "cell_in_worker": result.cell_in_worker,
        "error": result.error,
    }
    path = Path(cell.folder) / "summary.json"
    if result.status != "error" and path.exists():
        summary = json.loads(path.read_text(encoding="utf-8"))
        entry["failed_checks"] = failed_checks(summary)
        entry["report_wall_s"] = summary["report"]["wall_time_s"]
        entry["stage_seconds"] = summary["report"].get("stage_seconds")
    return entry


def study_summary(config: StudyConfig, cells, results, *, wall_time_s: float, client_info=None):
    """The document of ``study.json``: the config, every cell (inputs, status, time, failed
    checks), per variant (the grid point less the seed) the per-clip effects and the pooled ones
    (:mod:`~bayes_gpdm.study.pooled`), and the wall time.
    """
    entries = [_cell_entry(c, r) for c, r in zip(cells, results, strict=True)]
    variants: dict[str, dict] = {}
    for c, e in zip(cells, entries, strict=True):
        key = json.dumps(c.variant, sort_keys=True)
        v = variants.setdefault(key, {"variant": c.variant, "folders": {}})
        if e["status"] != "error":
            v["folders"].setdefault(c.source.clip, []).append(c.folder)
    out_variants = []
    for v in variants.values():
        per_clip = {clip: clip_effect(f) for clip, f in v["folders"].items()}
        out_variants.append(
            {"variant": v["variant"], "clips": per_clip, "pooled": pooled_effects(per_clip)}
        )
    return to_jsonable(
        {
            "config": str(config.path),
            "out": str(config.out),
            "clips": [s.clip for s in config.sources],
            "grid": config.grid,
            "settings": config.settings,
            "cells": entries,
            "variants": out_variants,
            "wall_time_s": round(wall_time_s, 1),
            "cell_seconds_sum": round(sum(r.seconds for r in results), 1),
            "cluster": client_info or {},
        }
    )


def run(
    config: StudyConfig,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    log="stderr",
    force: bool = False,
) -> Path:
    """Run the study ``config`` and write its folder (module docstring); the page's path.

    Raises:
        BayesGPDMError: the output folder holds other files, another study runs on it, or the
            scheduler cannot be reached.
    """
    from ..files import hold_lock, write_text
    from .engine import dashboard_link, open_client, run_study
    from .page import render_study_page

    log = sys.stderr if log == "stderr" else log
    out = config.out
    check_study_folder(out, force=force)
    cells = study_cells(config)
    with open_client(scheduler, workers) as client:  # an unreachable scheduler: nothing written
        link = dashboard_link(client)
        if link and log is not None:
            print(f"study: Dask dashboard at {link}", file=log, flush=True)
        info = {
            "scheduler": client.scheduler.address,
            "workers": len(client.scheduler_info().get("workers", {})),
            "dashboard": link,
        }
        out.parent.mkdir(parents=True, exist_ok=True)
        with hold_lock(out.parent / f".{out.name}.study.lock", f"--out {out}"):
            check_study_folder(out, force=force)
            (out / "cells").mkdir(parents=True, exist_ok=True)
            t0 = time.perf_counter()
            results = run_study(cells, client, progress=progress, log=log)
            doc = study_summary(
                config, cells, results, wall_time_s=time.perf_counter() - t0, client_info=info
            )
            write_text(out / "study.json", json.dumps(doc, indent=2))
            write_text(out / "index.html", render_study_page(doc))
    return out / "index.html"


__all__ = ["STUDY_FILES", "check_study_folder", "run", "study_summary"]
