"""Execute the notebooks with nbclient: the one mechanism of tests/test_notebooks.py and make docs.

A notebook runs in a fresh kernel of this interpreter (its kernelspec's ``python`` is replaced by
``sys.executable``, so the kernel is this venv's), headless with the inline backend (figures land
in the outputs as PNG), with ``BAYES_GPDM_NOTEBOOK_PRESET`` set and its working folder and
``TMPDIR`` in a folder of its own.

Command line (``make docs``)::

    python scripts/execute_notebooks.py --preset ci --out build/docs/notebooks [NAME ...]

writes ``OUT/<name>.ipynb`` with its outputs for each notebook of ``notebooks/`` (or the names
given). The executed notebook records, in its metadata (``bayes_gpdm_docs``), the sha256 of the
stored ``.ipynb`` it ran and the preset; a notebook whose record matches is not run again, so a
second ``make docs`` executes nothing. ``--force`` runs every notebook regardless. The cache is
keyed by the notebook's content and the preset only: after a change to the library that the
outputs should show, run with ``--force`` (``make docs DOCS_FORCE=1``).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import tempfile
import time
from pathlib import Path

import nbformat

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
#: Seconds any one cell may run (the ci preset on a loaded 2-core machine).
CELL_TIMEOUT_S = 600
#: Key of the executed notebook's metadata that records what it ran.
META_KEY = "bayes_gpdm_docs"


def kernel_env(preset: str, tmp_dir: str | Path) -> dict[str, str]:
    """The environment of a notebook's kernel: this one, plus the preset, the headless inline
    backend (Agg would display nothing), ``TMPDIR`` and this interpreter's folder first on
    ``PATH``."""
    return {
        **os.environ,
        "BAYES_GPDM_NOTEBOOK_PRESET": preset,
        "MPLBACKEND": "module://matplotlib_inline.backend_inline",
        "TMPDIR": str(tmp_dir),
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
    }


def execute(nb, *, preset: str, work_dir: str | Path, timeout: int = CELL_TIMEOUT_S) -> float:
    """Execute ``nb`` (a ``nbformat`` notebook, filled in place) in ``work_dir``, which is also
    its ``TMPDIR``; return the seconds it took. A failing cell raises nbclient's
    ``CellExecutionError``."""
    # float64, and XLA_FLAGS / PJRT_NPROC in os.environ, which the kernel inherits
    from nbclient import NotebookClient

    import bayes_gpdm  # noqa: F401

    client = NotebookClient(
        nb,
        timeout=timeout,
        kernel_name="python3",  # its "python" is replaced by sys.executable: this venv's kernel
        resources={"metadata": {"path": str(work_dir)}},
    )
    t0 = time.perf_counter()
    client.execute(env=kernel_env(preset, work_dir))
    return time.perf_counter() - t0


def source_digest(path: Path) -> str:
    """sha256 of a stored notebook's bytes."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def is_current(out: Path, digest: str, preset: str) -> bool:
    """Whether ``out`` is an executed notebook of the source with ``digest`` under ``preset``."""
    if not out.is_file():
        return False
    try:
        meta = nbformat.read(out, as_version=4).metadata.get(META_KEY, {})
    except Exception:  # a truncated or foreign file: run again
        return False
    return meta.get("source_sha256") == digest and meta.get("preset") == preset


def execute_cached(
    source: Path, out_dir: Path, *, preset: str, force: bool = False
) -> tuple[Path, float | None]:
    """Execute one stored notebook into ``out_dir / source.name`` unless it is current.

    Returns the executed notebook's path and the seconds it ran (``None`` when it was current).
    """
    out = out_dir / source.name
    digest = source_digest(source)
    if not force and is_current(out, digest, preset):
        return out, None
    nb = nbformat.read(source, as_version=4)
    with tempfile.TemporaryDirectory(prefix=f"{source.stem}_") as work:
        seconds = execute(nb, preset=preset, work_dir=work)
    nb.metadata[META_KEY] = {
        "source_sha256": digest,
        "preset": preset,
        "seconds": round(seconds, 1),
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    partial = out.with_suffix(".ipynb.partial")
    nbformat.write(nb, partial)
    partial.replace(out)
    return out, seconds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python scripts/execute_notebooks.py", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("names", nargs="*", help="notebook names (default: every one)")
    parser.add_argument("--preset", default="ci", help="BAYES_GPDM_NOTEBOOK_PRESET (ci, full)")
    parser.add_argument("--out", type=Path, required=True, help="folder of executed notebooks")
    parser.add_argument("--force", action="store_true", help="execute even when current")
    args = parser.parse_args(argv)
    sources = sorted(NOTEBOOKS.glob("*.ipynb"))
    if args.names:
        wanted = {n.removesuffix(".ipynb") for n in args.names}
        unknown = wanted - {s.stem for s in sources}
        if unknown:
            parser.error(f"no notebook named {', '.join(sorted(unknown))} in {NOTEBOOKS}")
        sources = [s for s in sources if s.stem in wanted]
    for source in sources:
        t0 = time.perf_counter()
        print(f"{source.stem}: ", end="", flush=True)
        out, seconds = execute_cached(source, args.out, preset=args.preset, force=args.force)
        if seconds is None:
            print(f"current (preset {args.preset!r}), not executed", flush=True)
        else:
            print(f"executed under preset {args.preset!r} in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
