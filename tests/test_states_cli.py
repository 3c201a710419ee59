"""`bayes-gpdm states`: learned states on a bundled clip, named, scored and written as labels."""

import json

import numpy as np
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
    # the readable form says the same
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "K = 2, 2 chains x 40 sweeps" in out and "matched accuracy" in out
