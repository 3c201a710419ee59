"""`bayes-gpdm states`: learned states on a bundled clip, named, scored and written as labels;
`compare --states`: the switched model on them."""

import json

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from bayes_gpdm.cli import main
from bayes_gpdm.contacts import label_contacts, read_labels_csv


def test_learned_states_on_the_walk_are_scored_and_written_as_labels(tmp_path, capsys, walk):
    csv = tmp_path / "learned.csv"
    argv = [
        "states",
        "walk",
        "-K",
        "2",
        "--sweeps",
        "40",
        "--chains",
        "2",
        "--seed",
        "1",
        "--latent-dim",
        "3",
        "--arhmm-restarts",
        "2",
    ]
    assert main([*argv, "--json", "--write-labels", str(csv)]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["num_states"] == 2 and s["transitions"] == 39 and s["labels_written"] == [str(csv)]
    assert s["chains"] == 2 and s["draws_per_chain"] == 40
    assert abs(sum(st["fraction"]["mean"] for st in s["states"]) - 1) < 1e-9
    contact = label_contacts(walk)
    assert {st["matches"] for st in s["states"]} <= set(contact.alphabet)
    # the written labels: one per frame, readable by --labels, named by the state they match
    learned = read_labels_csv(csv, walk.num_frames)
    assert all(n.startswith("state") for n in learned.alphabet)
    # their agreement with the contact labels, by an independent best matching (scipy), lies
    # in the reported posterior band of the matched accuracy (one transition of slack)
    C = np.zeros((len(learned.alphabet), len(contact.alphabet)))
    np.add.at(C, (learned.states, contact.states), 1)
    rows, cols = linear_sum_assignment(-C)
    accuracy = C[rows, cols].sum() / walk.num_frames
    band = s["agreement"]["accuracy"]
    assert band["q05"] - 1 / 39 <= accuracy <= band["q95"] + 1 / 39, (accuracy, band)
    # the AR-HMM baseline on the same 39 transitions: its agreement by the same independent
    # matching, and held-out one-step densities of the same held-out transitions as the GP models'
    b = s["arhmm"]
    assert b["num_states"] == 2 and b["restarts"] == 2 and b["stickiness"] == 10.0
    viterbi = np.array(b["viterbi_states"])
    assert viterbi.shape == (39,)
    truth = contact.states[:39]  # the walk is cyclic: transition t starts at frame t
    C = np.zeros((2, len(contact.alphabet)))
    np.add.at(C, (viterbi, truth), 1)
    rows, cols = linear_sum_assignment(-C)
    assert b["agreement"]["accuracy"] == C[rows, cols].sum() / 39
    assert -1 <= b["agreement"]["ari"] <= 1
    assert s["heldout_clips"] == ["walker/0walk_forward"]
    models = ("unswitched", "switched", "learned")
    held = {m: s["heldout"][m] for m in models} | {"arhmm": b["heldout"]}
    assert {h["num_transitions"] for h in held.values()} == {37}
    # the learned states' density: a posterior mixture over every kept draw (2 x 40 < 200)
    assert s["heldout"]["learned"]["num_draws"] == 80
    for h in held.values():
        assert (
            abs(h["one_step_log_density_total"] / 37 - h["one_step_log_density_per_transition"])
            < 1e-9
        )
    # the readable form says the same
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "K = 2, 2 chains x 40 sweeps" in out and "matched accuracy" in out
    assert "AR-HMM (K = 2, EM, full Σ)" in out and "nats/transition" in out
    assert f"{b['heldout']['one_step_log_density_per_transition']:.3f}" in out
    learned = s["heldout"]["learned"]["one_step_log_density_per_transition"]
    assert np.isfinite(learned) and f"{learned:.3f}" in out

    # compare --states infer:2 adds the switched model fitted on the learned states' posterior
    # mode: with the same sampler settings, the numbers of compare --labels on the labels that
    # states wrote (the CSV round trip and the --labels path)
    sampler = ["--sweeps", "40", "--chains", "2", "--seed", "1"]
    common = ["walk", "--latent-dim", "3", "--steps", "200", "--heldout", "walker/0walk_forward"]
    assert main(["compare", *common, "--states", "infer:2", *sampler, "--json"]) == 0
    r = json.loads(capsys.readouterr().out)["learned"]
    assert r["learned_states"]["num_states"] == 2
    assert all(name.startswith("state") for name in r["states"])
    assert r["learned_states"]["heldout"] == s["heldout"]["learned"]  # the same posterior
    assert main(["compare", *common, "--labels", str(csv), "--json"]) == 0
    by_labels = json.loads(capsys.readouterr().out)["switched"]
    for key in ("log_likelihood", "foot_skating_ratio", "cycle_persistence"):
        assert r[key] == pytest.approx(by_labels[key], rel=1e-8), key
    h, g = r["heldout"], by_labels["heldout"]
    assert h["one_step_log_density_total"] == pytest.approx(g["one_step_log_density_total"])
    # the readable form has the section (K by default: the walk's 3 contact states); a bad
    # --states is a clean error
    quick = ["walk", "--latent-dim", "3", "--steps", "10", "--heldout", "none"]
    assert main(["compare", *quick, "--states", "infer", "--sweeps", "2", "--chains", "1"]) == 0
    assert "[learned] (the switched model on learned states: K = 3" in capsys.readouterr().out
    # without held-out clips: no held-out row for any model, and no error
    few = ["--sweeps", "2", "--chains", "1", "--arhmm-restarts", "0", "--heldout", "none"]
    assert main(["states", "walk", "-K", "2", "--latent-dim", "3", *few, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["heldout"] == {}
    with pytest.raises(SystemExit):
        main(["compare", "walk", "--states", "infer:0"])
    assert "expected infer or infer:K" in capsys.readouterr().err

