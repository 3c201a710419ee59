import json
import subprocess
import sys

from bayes_gpdm.cli import main


def test_inspect_walk_json(capsys):
    assert main(["inspect", "walk", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["frames"] == 39
    assert abs(s["frame_rate"] - 30.0) < 0.01
    assert set(s["stance_fraction"]) >= {"left_foot", "right_foot", "left_toe", "right_toe"}
    assert all(0.0 <= v <= 1.0 for v in s["stance_fraction"].values())
    assert set(s["states"]) == {"left", "right", "both", "none"}
    assert len(s["joints"]) == 15
    assert s["foot_height_m"]["left_foot"]["min"] < 0.02


def test_inspect_text_and_resample(capsys):
    assert main(["inspect", "walk", "--fps", "60"]) == 0
    out = capsys.readouterr().out
    assert "76 frames at 60.00 Hz (1.250 s)" in out  # 38 x 0.033332 s = 1.2666 s
    assert "stance fraction" in out


def test_inspect_labels_csv(tmp_path, capsys):
    p = tmp_path / "l.csv"
    p.write_text(
        "frame,state\n" + "".join(f"{i},{'push' if i < 20 else 'pull'}\n" for i in range(39))
    )
    assert main(["inspect", "walk", "--labels", str(p), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["states"]["push"]["frames"] == 20 and s["states"]["pull"]["frames"] == 19


def test_errors_exit_nonzero_with_message():
    r = subprocess.run(
        [sys.executable, "-m", "bayes_gpdm", "inspect", "no_such_clip"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert r.stderr.startswith("error:") and "walk" in r.stderr
    assert "Traceback" not in r.stderr
