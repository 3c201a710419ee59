"""The table of inputs tried (``docs/inputs.md``): every row is run here, and the page must say
what each input gets today (exit status and the first line the user reads).

``BAYES_GPDM_WRITE_INPUTS=1 python -m pytest tests/test_inputs_table.py`` rewrites the table from
the runs; without it the test fails when a message, an exit status or a row changed, naming it.
Every case fails (or succeeds) before any fitting, so the whole table takes seconds.
"""

import os
import warnings
from pathlib import Path

import pytest

from bayes_gpdm.cli import main
from bayes_gpdm.motion.bvh import write_bvh
from bayes_gpdm.motion.resample import resample
from conftest import DATA

DOC = Path(__file__).resolve().parents[1] / "docs" / "inputs.md"
BEGIN, END = "<!-- table: begin -->", "<!-- table: end -->"
ASF, AMC = DATA / "acclaim_walk.asf", DATA / "acclaim_walk.amc"


def _files(tmp: Path, walk) -> dict[str, Path]:
    """The input files of the table, made from the bundled walk and the test data."""
    good = tmp / "take.bvh"
    write_bvh(walk, good)
    text = good.read_text()
    head, frames = text.split("MOTION\n")
    lines = frames.splitlines()
    made = {
        "take.bvh": text,
        "empty.bvh": "",
        "motion_first.bvh": "MOTION\nFrames: 1\nFrame Time: 0.0333\n0 0 0\n",
        "cut.bvh": head + "MOTION\n" + "\n".join(lines[:2] + [lines[2][: len(lines[2]) // 2]]),
        "nan.bvh": head
        + "MOTION\n"
        + "\n".join(lines[:3] + [" ".join(["nan", *lines[3].split()[1:]])] + lines[4:])
        + "\n",
        "short_frames.bvh": text.replace(lines[0], "Frames: 999"),
        "notes.doc": "a text file",
        "empty.asf": "",
        "labels_wrong_count.csv": "frame,state\n0,left\n1,right\n",
        "labels_bad_state.csv": "frame,state\n" + "".join(f"{i},\n" for i in range(39)),
        "walk_cut.json": '{"Loop": "wrap", "Frames": [[0.033, 0, 0.8',
    }
    out = {}
    for name, body in made.items():
        out[name] = tmp / name
        out[name].write_text(body)
    for name in ("latin1.bvh", "latin1.csv"):
        out[name] = tmp / name
        out[name].write_bytes(b"HIERARCHY caf\xe9\n")
    partial = tmp / "partial.amc"
    partial.write_text(AMC.read_text().replace("lwrist 0.0\n", ""))
    out["partial.amc"] = partial
    (tmp / "folder.bvh").mkdir()
    out["folder.bvh"] = tmp / "folder.bvh"
    mine = tmp / "my_folder"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    out["my_folder"] = mine
    # a converter's T-pose in front of the walk at 120 Hz, in CMU units (guessed)
    from test_tpose import with_rest_frame

    tpose = tmp / "cmu_take.bvh"
    write_bvh(with_rest_frame(resample(walk, 120.0)), tpose, scale=0.45 / 0.0254)
    out["cmu_take.bvh"] = tpose
    cfg = tmp / "run.toml"
    cfg.write_text('source = "walk"\ndraw = 40\n')
    out["run.toml"] = cfg
    return out


#: (the input, the command with ``{name}`` for the files of :func:`_files`).
CASES = [
    ("a bundled clip", "inspect walk"),
    ("a misspelt bundled clip", "inspect wlak"),
    ("a BVH file", "inspect {take.bvh}"),
    ("a CMU-style BVH with a T-pose first frame, units not given", "inspect {cmu_take.bvh}"),
    ("a missing file", "inspect missing.bvh"),
    ("a folder named .bvh", "inspect {folder.bvh}"),
    ("an empty BVH", "inspect {empty.bvh}"),
    ("a BVH that starts with MOTION", "inspect {motion_first.bvh}"),
    ("a BVH cut short, in its second frame", "inspect {cut.bvh}"),
    ("a BVH with nan in a frame", "inspect {nan.bvh}"),
    ("a BVH whose Frames count is wrong", "inspect {short_frames.bvh}"),
    ("a Latin-1 (not UTF-8) file that is not a BVH", "inspect {latin1.bvh}"),
    ("a file of another format", "inspect {notes.doc}"),
    ("an AMC without its ASF", f"inspect {AMC}"),
    ("an AMC with a missing ASF", f"inspect {AMC} --asf missing.asf"),
    ("an empty ASF", f"inspect {AMC} --asf " + "{empty.asf}"),
    ("an AMC frame without a bone line", "inspect {partial.amc} --asf " + str(ASF)),
    (
        "the same, zero-filled on request",
        "inspect {partial.amc} --asf " + str(ASF) + " --amc-missing zero",
    ),
    ("a DeepMimic JSON cut short", "inspect {walk_cut.json}"),
    ("labels for the wrong number of frames", "inspect walk --labels {labels_wrong_count.csv}"),
    ("labels with an empty state", "inspect walk --labels {labels_bad_state.csv}"),
    ("labels that are not UTF-8", "inspect walk --labels {latin1.csv}"),
    ("a frame rate of 0", "inspect walk --fps 0"),
    ("an unknown length unit", "inspect {take.bvh} --units furlong"),
    (
        "an end effector on a joint that does not exist",
        "inspect walk --end-effector left_foot=Nope",
    ),
    ("zero rollout steps", "compare walk --steps 0"),
    ("a held-out clip that is also trained on", "compare walk --heldout walk"),
    ("a report into a folder of the user's files", "report walk --quick --out {my_folder}"),
    ("a config file with a misspelt key", "report --config {run.toml}"),
]


def _run(argv: list[str], capsys) -> tuple[int, str]:
    """Exit status and the first line a user reads (an error, a warning, else the output)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            status = main(argv)
        except SystemExit as e:  # argparse's own errors
            status = int(e.code)
    out, err = capsys.readouterr()
    errors = [ln for ln in err.splitlines() if "error: " in ln]
    if errors:
        return status, errors[-1]
    if caught:
        return status, f"warning: {caught[0].message}"
    return status, (out.splitlines() or [""])[0]


def _row(what, command, status, message, tmp) -> str:
    def clean(s):
        s = s.replace(str(tmp) + os.sep, "").replace(str(DATA) + os.sep, "")
        return s.replace("|", "\\|")

    return f"| {what} | `bayes-gpdm {clean(command)}` | {status} | {clean(message)} |"


def test_the_inputs_table_says_what_each_input_gets(tmp_path, capsys, walk, monkeypatch):
    monkeypatch.chdir(tmp_path)
    files = _files(tmp_path, walk)
    rows = ["| input | command | exit | what the user reads first |", "|---|---|---|---|"]
    for what, command in CASES:
        for name, path in files.items():
            command = command.replace("{" + name + "}", str(path))
        argv = command.split()
        status, message = _run(argv, capsys)
        assert status in (0, 2), (what, status, message)  # never a traceback (exit 1)
        assert status == 0 or message.startswith("error: ") or "error: " in message, what
        rows.append(_row(what, " ".join(argv), status, message, tmp_path))
    table = "\n".join(rows)
    text = DOC.read_text(encoding="utf-8")
    before, rest = text.split(BEGIN)
    _, after = rest.split(END)
    fresh = f"{before}{BEGIN}\n{table}\n{END}{after}"
    if os.environ.get("BAYES_GPDM_WRITE_INPUTS") == "1":
        DOC.write_text(fresh, encoding="utf-8")
    old = text.split(BEGIN)[1].split(END)[0].strip().splitlines()
    changed = [r for r in rows if r not in old] + [r for r in old if r not in rows]
    assert not changed, (
        "docs/inputs.md is out of date (BAYES_GPDM_WRITE_INPUTS=1 rewrites it):\n"
        + "\n".join(changed)
    )


@pytest.mark.parametrize("what", [c[0] for c in CASES])
def test_every_case_is_named_once(what):
    assert [c[0] for c in CASES].count(what) == 1
