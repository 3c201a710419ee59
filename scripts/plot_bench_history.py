"""Plot the uncertainty benchmark's history: every gated score over the committed runs.

``python scripts/plot_bench_history.py [--history benchmarks/uncertainty_history.jsonl]
[--out reports/bench_history.png]``

One panel per kind of gate: held-out CRPS and NLPD of both models and horizons (with the
committed baseline's regression threshold of each run as a dashed line), simulated-data coverage
minus nominal (with the gate's ± tolerance band), and the smallest SBC p-value against the
Bonferroni level (log scale). The x axis is the run, labelled by date and short commit; failed
gates are marked with a red cross.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read_history(path: str | Path) -> list[dict]:
    """Records of a JSON Lines history, oldest first (blank lines skipped)."""
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def _label(rec: dict) -> str:
    commit = (rec.get("commit") or "-")[:7]
    return f"{(rec.get('date') or '')[:10]}\n{commit}"


def _series(records: list[dict], prefix: str) -> dict[str, list[tuple[int, dict]]]:
    out: dict[str, list[tuple[int, dict]]] = {}
    for i, rec in enumerate(records):
        for name, g in rec.get("gates", {}).items():
            if name.startswith(prefix):
                out.setdefault(name.removeprefix(prefix), []).append((i, g))
    return out


def _mark_failures(ax, points):
    bad = [(i, y) for i, y, ok in points if not ok]
    if bad:
        ax.plot(*zip(*bad, strict=True), "x", color="red", ms=9, mew=2, zorder=5)


def plot_history(records: list[dict], out: str | Path) -> Path:
    """Write the figure of :mod:`this script <plot_bench_history>` to ``out`` (PNG)."""
    if not records:
        raise SystemExit("the history holds no records")
    fig, axes = plt.subplots(4, 1, figsize=(10, 13), sharex=True)
    x = list(range(len(records)))

    for ax, score, unit in (
        (axes[0], "crps", "CRPS (latent units; feet: m)"),
        (axes[1], "nlpd", "NLPD per transition (nats)"),
    ):
        for name, pts in _series(records, "regression_").items():
            if not name.endswith(f"_{score}"):  # *_crps includes *_foot_crps
                continue
            xs = [i for i, _ in pts]
            (line,) = ax.plot(xs, [g["value"] for _, g in pts], "o-", label=name)
            thr = [(i, g["threshold"]) for i, g in pts if g.get("threshold") is not None]
            if thr:
                ax.plot(*zip(*thr, strict=True), "--", color=line.get_color(), alpha=0.6)
            _mark_failures(ax, [(i, g["value"], g["passed"]) for i, g in pts])
        ax.set_ylabel(unit)
        ax.set_title(f"held-out {score.upper()} (dashed: baseline + tolerance)")
        ax.legend(fontsize=7, ncol=2)

    ax = axes[2]
    for name, pts in _series(records, "coverage_").items():
        xs = [i for i, _ in pts]
        dev = [g["coverage"] - g["nominal"] for _, g in pts]
        (line,) = ax.plot(xs, dev, "o-", label=name, lw=1)
        _mark_failures(ax, [(i, d, g["passed"]) for (i, g), d in zip(pts, dev, strict=True)])
    tol = [max(g["threshold"] for _, g in pts) for pts in _series(records, "coverage_").values()]
    if tol:
        ax.axhspan(-min(tol), min(tol), color="0.9", zorder=0, label="smallest tolerance")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_ylabel("coverage - nominal")
    ax.set_title("simulated data: coverage of the central intervals")
    ax.legend(fontsize=6, ncol=3)

    ax = axes[3]
    for name in ("sbc_uniformity", "sbc_power"):
        pts = _series(records, name).get("", [])
        if not pts:
            continue
        xs = [i for i, _ in pts]
        ax.semilogy(xs, [max(g["value"], 1e-300) for _, g in pts], "o-", label=f"{name} (p)")
        ax.semilogy(xs, [g["threshold"] for _, g in pts], "k--", lw=0.8)
        _mark_failures(ax, [(i, g["value"], g["passed"]) for i, g in pts])
    ax.set_ylabel("p-value")
    ax.set_title("SBC: smallest p (must stay above the dashed level); negative control (below)")
    ax.legend(fontsize=8)
    ax.set_xticks(x, [_label(r) for r in records], fontsize=7)
    ax.set_xlabel("benchmark run (date, commit)")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--history", default="benchmarks/uncertainty_history.jsonl")
    ap.add_argument("--out", default="reports/bench_history.png", metavar="PNG")
    args = ap.parse_args(argv)
    print(plot_history(read_history(args.history), args.out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
