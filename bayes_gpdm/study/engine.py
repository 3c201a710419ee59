"""Running a study's cells on Dask: a local cluster by default, any running scheduler by address.

:func:`open_client` gives a :class:`distributed.Client`: with no address, a
:class:`~distributed.LocalCluster` of worker *processes* on this machine (one thread each:
each process runs one cell at a time, so JAX, XLA and OpenBLAS get one thread per worker; the
environment that keeps them there is set before the workers start, :data:`WORKER_ENV`); with
an address (``tcp://host:8786``), that scheduler and its workers, with no code change. The
library's tasks take plain values and import :mod:`bayes_gpdm` in the worker, which turns on
float64 there (and :func:`~bayes_gpdm.study.cells.run_cell` checks it). Workers of a cluster
started elsewhere should run one thread each (``dask worker --nthreads 1``, one process per
core) with :data:`WORKER_ENV` in their environment, see the files the study reads (the same
paths, e.g. a shared file system) and have this package installed.

:func:`run_study` submits every unfinished cell (:func:`~bayes_gpdm.study.cells.is_finished`
cells are skipped without a task), shows a progress bar over cells, and returns each cell's
:class:`~bayes_gpdm.study.cells.CellResult`. A cell that raises is recorded and the others go
on; a worker process that dies mid-cell is the scheduler's to retry on another (Dask's
``distributed.scheduler.allowed-failures``, default 3), and the retry resumes the cell's chains.
A cell whose workers keep dying is recorded as an error too.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import time
from collections.abc import Iterator, Sequence

from ..errors import BayesGPDMError
from .cells import Cell, CellResult, is_finished, run_cell

#: Environment of local worker processes: one thread for XLA's CPU pool and for BLAS (a process
#: per core is the parallelism), no interactive matplotlib backend.
WORKER_ENV = {
    "PJRT_NPROC": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "MPLBACKEND": "Agg",
}
#: Seconds to wait for a scheduler named by address.
CONNECT_TIMEOUT_S = 10


def default_workers() -> int:
    """Local workers when none are asked for: one per core (at least 1)."""
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1)


@contextlib.contextmanager
def open_client(scheduler: str | None = None, workers: int | None = None) -> Iterator:
    """A Dask client: to the scheduler at ``scheduler``, or to a new local cluster of
    ``workers`` processes (default :func:`default_workers`), closed on exit.

    Raises:
        BayesGPDMError: the scheduler cannot be reached (naming the address), or ``workers``
            is given with ``scheduler``.
    """
    from distributed import Client, LocalCluster

    if scheduler is not None:
        if workers is not None:
            raise BayesGPDMError("--workers sizes the local cluster; not with --scheduler")
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError) as e:
            raise BayesGPDMError(
                f"--scheduler {scheduler}: cannot reach a Dask scheduler there within "
                f"{CONNECT_TIMEOUT_S} s ({type(e).__name__}: {e})"
            ) from None
        with client:
            yield client
        return
    n = default_workers() if workers is None else workers
    if n < 1:
        raise BayesGPDMError(f"--workers must be >= 1, got {n}")
    with (
        LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",  # a free port (served when bokeh is installed)
            env=dict(WORKER_ENV),
            silence_logs=logging.ERROR,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def _has_bokeh() -> bool:
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return False
    return True


def dashboard_link(client) -> str | None:
    """The Dask dashboard's address, when the scheduler serves one (bokeh installed there)."""
    if "dashboard" not in client.scheduler_info().get("services", {}):
        return None
    return client.dashboard_link


def run_study(
    cells: Sequence[Cell],
    client,
    *,
    progress: bool = True,
    log="stderr",
) -> list[CellResult]:
    """Run the unfinished ``cells`` on ``client``'s workers; each one's result, in ``cells``'
    order (finished ones ``"skipped"``).

    One line per cell as it ends (to ``log``, a file, default ``sys.stderr``; None: quiet,
    with its time and worker) and a progress bar over cells (``progress``).
    """
    from distributed import as_completed
    from tqdm import tqdm

    log = sys.stderr if log == "stderr" else log

    results: dict[str, CellResult] = {}
    todo = []
    for c in cells:
        if is_finished(c):
            results[c.name] = CellResult(c.name, "skipped")
        else:
            todo.append(c)
    if log is not None:
        print(
            f"study: {len(cells)} cells, {len(cells) - len(todo)} finished before, "
            f"{len(todo)} to run on {len(client.scheduler_info().get('workers', {}))} worker(s)",
            file=log,
            flush=True,
        )
    futures = {client.submit(run_cell, c, key=f"cell-{c.key}", pure=False): c for c in todo}
    bar = tqdm(total=len(todo), unit="cell", disable=not progress or not todo, file=sys.stderr)
    t0 = time.perf_counter()
    try:
        for fut in as_completed(list(futures)):
            cell = futures[fut]
            try:
                res = fut.result()
            except Exception as e:  # the scheduler gave up (e.g. workers kept dying)
                res = CellResult(cell.name, "error", error=f"{type(e).__name__}: {e}")
                _record_lost(cell, res)
            results[cell.name] = res
            bar.update(1)
            if log is not None:
                what = res.error if res.status == "error" else f"{res.seconds:.1f} s"
                bar.write(f"cell {cell.name}: {res.status} ({what}; {res.worker})", file=log)
    except KeyboardInterrupt:
        for fut in futures:
            fut.cancel()
        raise
    finally:
        bar.close()
    if log is not None and todo:
        print(f"study: {len(todo)} cells in {time.perf_counter() - t0:.1f} s", file=log)
    return [results[c.name] for c in cells]


def _record_lost(cell: Cell, res: CellResult) -> None:
    """Record a cell the scheduler could not finish (its workers died) like a cell's error."""
    import json

    from ..files import write_text
    from .cells import error_path

    path = error_path(cell)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, json.dumps({"cell": cell.key, "clip": cell.source.clip, "error": res.error}))


__all__ = ["WORKER_ENV", "dashboard_link", "default_workers", "open_client", "run_study"]
