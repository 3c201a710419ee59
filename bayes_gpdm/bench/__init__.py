"""Benchmarks of the library, run from the command line as ``bayes-gpdm bench <name>``.

* :mod:`.speed`: effective samples per second of the hyperparameter and latent samplers against
  a plain numpy/scipy + emcee baseline (:mod:`.baseline`), at three data sizes, and how the cost
  per evaluation grows with the number of transitions;
* :mod:`.uncertainty`: calibration gates for CI: simulation-based calibration of the samplers,
  predictive coverage on simulated data, and scores on held-out real clips against a committed
  baseline (JSON record, history in JSON Lines).

:func:`add_bench_parser` registers the ``bench`` command and its subcommands on the CLI's
subparsers.
"""

from __future__ import annotations

import argparse

from .speed import add_parser as add_speed_parser
from .speed import format_table, run_speed_benchmark


def add_bench_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``bench`` (``speed``, ``uncertainty``) on the subparsers of ``bayes-gpdm``."""
    from .uncertainty import add_parser as add_uncertainty_parser

    p = subparsers.add_parser("bench", help="benchmarks: sampler speed, uncertainty calibration")
    bench = p.add_subparsers(dest="benchmark", required=True)
    add_speed_parser(bench)
    add_uncertainty_parser(bench)
    return p


__all__ = ["add_bench_parser", "add_speed_parser", "format_table", "run_speed_benchmark"]
