"""``bayes-gpdm study``: configs checked whole, cells on a Dask LocalCluster equal to the same
experiments run one by one, resumed, surviving a killed worker; the pooled model against
quadrature."""

import json
import os
import re
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from presets import TINY  # the same experiment as report settings, written out by hand

from bayes_gpdm.cli import main
from bayes_gpdm.contacts import label_contacts
from bayes_gpdm.experiment.sample import PosteriorSettings
from bayes_gpdm.motion.deepmimic import PARTNER_WALK, load_clip
from bayes_gpdm.report.build import build_report
from bayes_gpdm.study.config import load_config, settings_for
from bayes_gpdm.study.pooled import random_effects

#: The study's [settings] of the tests: the smallest run through every stage.
TINY_TOML = """
[settings]
draws = 4
steps = 20
ensembles = 2
max_steps = 100
check_every = 50
sample_classifier = false
max_refits = 0
"""
#: Three bundled walks of one length (38 frames) and one held-out clip (walk, their partner), so
#: that the cells share compiled shapes where their models do.
CLIPS = ("walker/0walk_forward", "walker/turn_left0")


def _write(folder: Path, text: str, name: str = "study.toml") -> Path:
    path = folder / name
    path.write_text(text)
    return path


# --------------------------------------------------------------------------- bad configs


GOOD = 'out = "out"\n[[source]]\nclips = ["walk"]\n[grid]\nseed = [0]\n'


@pytest.mark.parametrize(
    "text, message",
    [
        ("colour = 1\n" + GOOD, r"study\.toml: colour: unknown key"),
        (GOOD.replace("clips", "clip"), r"source 1: clip: unknown key; expected one of clips"),
        (GOOD + "seeds = [1]\n", r"grid\.seeds: unknown key"),
        (GOOD.replace("seed = [0]", "seed = []"), r"grid\.seed: is empty: the grid has no cell"),
        (GOOD + "latent_dim = [0]\n", r"grid\.latent_dim\[0\]: expected an integer >= 1"),
        (GOOD + "preset = ['fast']\n", r"grid\.preset\[0\]: expected one of default, quick"),
        (GOOD + "models = ['switched']\n", r"grid\.models: expected \['unswitched'"),
        ('out = "out"\n[grid]\nseed = [0]\n', r"source: no source"),
        (GOOD.replace('["walk"]', '["wlak"]'), r"source 1\.clips\[0\]: 'wlak' is not a bundled"),
        (
            GOOD.replace('clips = ["walk"]', 'paths = ["takes/missing.bvh"]'),
            r"source 1\.paths\[0\]: 'takes/missing\.bvh': no such file or folder",
        ),
        (
            GOOD.replace('clips = ["walk"]', 'paths = ["takes/*.bvh"]'),
            r"source 1\.paths\[0\]: the glob 'takes/\*\.bvh' matches no file",
        ),
        (
            GOOD.replace('clips = ["walk"]', 'clips = ["walk"]\nlabels = "nope.csv"'),
            r"source 1\.labels: 'nope\.csv': no such file",
        ),
        (
            GOOD.replace('["walk"]', '["walk", "walker/turn_left0"]\nlabels = "l.csv"'),
            r"source 1\.labels: one labels CSV for 2 clips",
        ),
        (
            GOOD.replace('clips = ["walk"]', 'clips = ["walk"]\nheldout = "walk"'),
            r"source 1\.heldout: 'walk' is also a training clip",
        ),
        (GOOD + "[settings]\nsimulation = 'euler'\n", r"settings: simulation must be one of"),
        (GOOD + "[settings]\ndraws = 0\n", r"settings\.draws: expected an integer >= 1"),
        (GOOD + "[settings]\ndraws = 'many'\n", r"settings\.draws: expected int"),
        (GOOD + "[settings]\nstates = 'infer:0'\n", r"settings\.states: expected infer or"),
        (GOOD + "[settings]\nsweeps = 50\n", r"settings\.sweeps: sets the learned states"),
        (
            GOOD + "[settings]\nstates = 'infer'\nchains = 0\n",
            r"settings\.chains: expected a number >= 1",
        ),
        ("out = [\n", r"not a valid TOML file"),
    ],
)
def test_a_bad_config_is_an_error_naming_the_key_or_file_with_nothing_written(
    tmp_path, capsys, text, message
):
    (tmp_path / "l.csv").write_text("frame,state\n")
    cfg = _write(tmp_path, text)
    assert main(["study", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert re.search(message, err), err
    assert str(cfg) in err or "study.toml" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l.csv", "study.toml"]


def test_a_study_can_run_the_learned_states_model_in_every_cell(tmp_path):
    """[settings] states = "infer:K" (with sweeps, chains, kappa, arhmm_restarts) is report
    --states in every cell: the cells' settings carry the learned-states stage."""
    from bayes_gpdm.experiment.states import StatesSettings
    from bayes_gpdm.study.cells import grid_points

    cfg = _write(
        tmp_path,
        GOOD + "[settings]\nstates = 'infer:3'\nsweeps = 50\nchains = 2\narhmm_restarts = 0\n",
    )
    config = load_config(cfg)
    (point,) = grid_points(config.grid)  # one seed, every other key its default
    states = settings_for(config.settings, point).states
    assert states == StatesSettings(3, 50, 2, StatesSettings().kappa, arhmm_restarts=0)
    assert settings_for({}, point).states is None  # without it, no third model


def test_a_missing_config_and_an_unreachable_scheduler_are_clean_errors(tmp_path, capsys):
    assert main(["study", str(tmp_path / "none.toml")]) == 2
    assert "none.toml" in capsys.readouterr().err
    cfg = _write(tmp_path, GOOD)
    assert main(["study", str(cfg), "--scheduler", "tcp://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert "--scheduler tcp://127.0.0.1:9: cannot reach a Dask scheduler" in err, err
    assert not (tmp_path / "out").exists()


def test_a_users_folder_is_never_a_study_output(tmp_path, capsys):
    cfg = _write(tmp_path, GOOD)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    assert main(["study", str(cfg), "--out", str(mine)]) == 2
    assert "not a bayes_gpdm study (e.g. 'notes.txt')" in capsys.readouterr().err
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]


def test_config_paths_resolve_from_the_config_folder_and_folders_give_their_motions(tmp_path):
    from bayes_gpdm.motion.bvh import write_bvh

    takes = tmp_path / "takes"
    takes.mkdir()
    walk = load_clip("walk")
    for name in ("b.bvh", "a.bvh"):
        write_bvh(walk, takes / name)
    (takes / "notes.txt").write_text("not a motion")
    cfg = _write(
        tmp_path,
        'out = "res"\n[[source]]\npaths = ["takes"]\nunits = "m"\nheldout = "none"\n'
        "[[source]]\nclips = ['walk']\n[grid]\nseed = [0, 1]\nlatent_dim = [2, 'auto']\n",
    )
    c = load_config(cfg)
    assert c.out == (tmp_path / "res").resolve()
    assert [s.clip for s in c.sources] == [
        str((takes / "a.bvh").resolve()),
        str((takes / "b.bvh").resolve()),
        "walk",
    ]
    assert c.sources[0].heldout == () and c.sources[2].heldout == ("walker/0walk_forward",)
    assert c.sources[0].options == {"units": "m"}
    # the grid point reaches the settings as report's options do
    s = settings_for(c.settings, {**{k: v[0] for k, v in c.grid.items()}, "latent_dim": 3})
    assert s.fit.latent_dim == 3 and s.num_draws == PosteriorSettings().num_draws
    assert load_config(cfg, out=tmp_path / "x").out == tmp_path / "x"


def test_a_cell_is_keyed_by_its_inputs_bytes_options_and_settings(tmp_path):
    from bayes_gpdm.motion.bvh import write_bvh
    from bayes_gpdm.study.cells import study_cells

    walk = load_clip("walk")
    write_bvh(walk, tmp_path / "take.bvh")
    text = 'out = "o"\n[[source]]\npaths = ["take.bvh"]\nunits = "m"\n[grid]\nseed = [0, 1]\n'
    cfg = _write(tmp_path, text)
    first = study_cells(load_config(cfg))
    assert len(first) == 2 and len({c.key for c in first}) == 2  # one per seed
    assert [c.key for c in study_cells(load_config(cfg))] == [c.key for c in first]
    assert all(c.key in c.name and c.name.startswith("take-seed") for c in first)
    # other bytes, another option or another setting: new cells
    write_bvh(walk.with_contacts(label_contacts(walk)), tmp_path / "take.bvh", scale=100.0)
    moved = study_cells(load_config(cfg))
    _write(tmp_path, text.replace('units = "m"', 'units = "cm"'))
    other_units = study_cells(load_config(cfg))
    _write(tmp_path, text + "[settings]\ndraws = 7\n")
    other_draws = study_cells(load_config(cfg))
    keys = [{c.key for c in cells} for cells in (first, moved, other_units, other_draws)]
    assert all(a.isdisjoint(b) for i, a in enumerate(keys) for b in keys[i + 1 :])


# --------------------------------------------------------------------------- pooled model


def test_random_effects_posterior_matches_quadrature():
    """μ and τ of the random-effects model against a 2-D grid integral of the same posterior
    (an independent computation), within 4 Monte-Carlo standard errors."""
    y = np.array([-0.12, -0.05, -0.2, 0.03, -0.09])
    s = np.array([0.03, 0.05, 0.04, 0.06, 0.02])
    scale = 0.5
    r = random_effects(y, s, scale=scale, seed=2)
    mu = np.linspace(-1.5, 1.5, 1501)
    tau = np.linspace(1e-6, 1.5, 1500)
    M, T = np.meshgrid(mu, tau, indexing="ij")
    v = s**2 + T[..., None] ** 2
    logp = -0.5 * np.sum(np.log(v) + (y - M[..., None]) ** 2 / v, axis=-1)
    logp += -0.5 * (M / scale) ** 2 - 0.5 * (T / scale) ** 2
    p = np.exp(logp - logp.max())
    p /= p.sum()
    for name, grid in (("mu", M), ("tau", T)):
        mean = float((p * grid).sum())
        sd = float(np.sqrt((p * grid**2).sum() - mean**2))
        ess = r["ess_bulk"]["mu" if name == "mu" else "log_tau"]
        assert abs(r[name]["mean"] - mean) < 4 * sd / np.sqrt(ess), (name, r[name], mean)
        assert abs(r[name]["sd"] - sd) < 0.15 * sd, (name, r[name]["sd"], sd)
    assert r["converged"] and r["num_clips"] == 5
    assert 0.0 <= r["p_positive"] < 0.2  # most of μ's mass is below zero


# --------------------------------------------------------------------------- the cluster


def _numbers(summary: dict) -> dict:
    """A summary without what may differ between two runs of the same cell (times, inputs)."""
    out = {k: v for k, v in summary.items() if k != "report"}
    return json.loads(json.dumps(out))


def _kill_first_cell_in_flight(cells: Path, stop: threading.Event, killed: list) -> None:
    """SIGKILL the worker process running the first cell whose chains file appears."""
    while not stop.is_set():
        for work in cells.glob(".*.work-*"):
            lock = cells / (work.name.split(".work-")[0] + ".lock")
            if (work / "chains.h5").exists() and lock.exists():
                try:
                    pid = int(lock.read_text().split()[0])
                except (OSError, ValueError, IndexError):
                    continue
                if pid != os.getpid():
                    os.kill(pid, signal.SIGKILL)
                    killed.append((work.name, pid))
                    return
        time.sleep(0.1)


@pytest.mark.slow
def test_a_study_on_a_local_cluster_equals_its_cells_run_one_by_one(tmp_path, capsys):
    """Two bundled walks and one broken file on a LocalCluster of two worker processes: a
    worker killed mid-cell is retried and the study completes with every cell, nothing
    half-written; each cell's numbers equal the same experiment run alone with the report's
    function (same seed); the broken cell is recorded and the others go on; a rerun skips the
    finished cells; the page passes the browser check."""
    from page_check import check_page

    # each cell's experiment alone first, with the report's own function and settings written
    # out by hand (this also fills the run's compilation cache, which the workers share)
    alone = {}
    for clip in CLIPS:
        motion = load_clip(clip)
        labels = label_contacts(motion)
        one = build_report(
            motion.with_contacts(labels),
            labels,
            tmp_path / "alone" / _slug(clip),
            seed=3,
            settings=TINY,
            heldout=[load_clip(PARTNER_WALK[clip])],
            preset="default",
        )
        alone[clip] = json.loads((one.parent / "summary.json").read_text())

    (tmp_path / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    cfg = _write(
        tmp_path,
        'out = "study"\n'
        f"[[source]]\nclips = {json.dumps(list(CLIPS))}\n"
        '[[source]]\npaths = ["broken.bvh"]\nunits = "cm"\n'
        "[grid]\nseed = [3]\nlatent_dim = [2]\npreset = ['default']\n" + TINY_TOML,
    )
    out = tmp_path / "study"
    cells_dir = out / "cells"
    stop, killed = threading.Event(), []
    killer = threading.Thread(target=_kill_first_cell_in_flight, args=(cells_dir, stop, killed))
    killer.start()
    try:
        status = main(["study", str(cfg), "--workers", "2", "--no-progress"])
    finally:
        stop.set()
        killer.join()
    err = capsys.readouterr()
    assert status == 1, err  # one cell failed
    assert killed, "no worker was killed mid-cell"
    doc = json.loads((out / "study.json").read_text())
    by_clip = {c["clip"]: c for c in doc["cells"]}
    assert [by_clip[c]["status"] for c in CLIPS] == ["done"] * len(CLIPS), doc["cells"]
    broken = by_clip[str((tmp_path / "broken.bvh").resolve())]
    assert broken["status"] == "error" and "broken.bvh" in broken["error"]
    assert (cells_dir / f"{broken['name']}.error.json").exists()
    # nothing half-written: no staging, work or lock files of any cell remain
    leftovers = [p.name for p in cells_dir.iterdir() if p.name.startswith(".")]
    assert leftovers == [], leftovers
    killed_name = killed[0][0][1:].split(".work-")[0]
    (retried,) = [c for c in doc["cells"] if c["name"] == killed_name]
    assert retried["status"] == "done"
    assert retried["worker"] != f"{os.uname().nodename}:{killed[0][1]}"
    # every cell's numbers equal its experiment's alone (the killed one resumed included)
    for clip in CLIPS:
        assert by_clip[clip]["heldout"] == [PARTNER_WALK[clip]]
        cell = json.loads((out / by_clip[clip]["folder"] / "summary.json").read_text())
        assert _numbers(cell) == _numbers(alone[clip]), clip

    # the per-draw metrics a study pools are the ones the report summarises
    from bayes_gpdm.study.pooled import cell_metric_draws

    folder = out / by_clip[CLIPS[0]]["folder"]
    draws = cell_metric_draws(folder, ["foot_skating_ratio"])["foot_skating_ratio"]
    cell = json.loads((folder / "summary.json").read_text())
    for m, d in draws.items():
        summ = cell[m]["metrics"][cell["settings"]["verdict_level"]]["foot_skating_ratio"]
        assert np.nanmedian(d) == pytest.approx(summ["median"], rel=1e-6, abs=1e-7), m

    # the answer: per clip and pooled, for every effect with a value
    (variant,) = doc["variants"]
    assert sorted(variant["clips"]) == sorted(CLIPS)
    pooled = variant["pooled"]["foot_skating_ratio"]
    assert pooled["num_clips"] == len(CLIPS) and pooled["mu"]["q05"] <= pooled["mu"]["q95"]

    # a rerun skips the finished cells (their files untouched) and retries the failed one
    stamps = {c: (out / by_clip[c]["folder"] / "summary.json").stat().st_mtime_ns for c in CLIPS}
    assert main(["study", str(cfg), "--workers", "1", "--no-progress"]) == 1
    assert f"{len(CLIPS) + 1} cells, {len(CLIPS)} finished before, 1 to run" in (
        capsys.readouterr().err
    )
    for c in CLIPS:
        assert (out / by_clip[c]["folder"] / "summary.json").stat().st_mtime_ns == stamps[c]

    check = check_page(out / "index.html", screenshot_path=tmp_path / "study.png")
    assert not check.problems(), check.problems()
    html = (out / "index.html").read_text()
    for c in CLIPS:
        assert f'href="{by_clip[c]["folder"]}/index.html"' in html


def _slug(clip: str) -> str:
    from bayes_gpdm.report.build import clip_slug

    return clip_slug(clip)
