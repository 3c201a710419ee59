"""Bad input through the command line: exit status 2 and one ``error: ...`` line naming the file
and what was expected, never a traceback. Every case here fails before any fitting."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from bayes_gpdm.cli import main
from bayes_gpdm.motion.io import load_motion
from conftest import DATA

ASF = str(DATA / "acclaim_walk.asf")
AMC = str(DATA / "acclaim_walk.amc")
BVH = str(DATA / "bvh_studio.bvh")


def cli_error(capsys, *argv) -> str:
    """Run the CLI in-process; require exit 2 and a one-line error on stderr; return the line."""
    assert main(list(argv)) == 2
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


def test_the_bundled_inputs_load(capsys):
    """The negative controls: the files the cases below break are themselves fine."""
    assert main(["inspect", AMC, "--asf", ASF, "--json"]) == 0
    assert main(["inspect", BVH, "--json"]) == 0
    capsys.readouterr()


# --- a folder where a file is expected ---------------------------------------------------------


def test_folder_as_bvh(tmp_path, capsys):
    d = tmp_path / "clip.bvh"
    d.mkdir()
    msg = cli_error(capsys, "inspect", str(d))
    assert str(d) in msg and "is a folder" in msg and "BVH" in msg


def test_folder_without_suffix(tmp_path, capsys):
    msg = cli_error(capsys, "inspect", str(tmp_path))
    assert str(tmp_path) in msg and "is a folder" in msg and "motion file" in msg


def test_folder_as_asf(tmp_path, capsys):
    msg = cli_error(capsys, "inspect", AMC, "--asf", str(tmp_path))
    assert str(tmp_path) in msg and "is a folder" in msg and "Acclaim skeleton" in msg


def test_folder_as_amc(tmp_path, capsys):
    d = tmp_path / "walk.amc"
    d.mkdir()
    msg = cli_error(capsys, "inspect", str(d), "--asf", ASF)
    assert str(d) in msg and "is a folder" in msg and "Acclaim motion" in msg


def test_folder_as_label_csv(tmp_path, capsys):
    msg = cli_error(capsys, "inspect", "walk", "--labels", str(tmp_path))
    assert str(tmp_path) in msg and "is a folder" in msg and "label CSV" in msg


def test_folder_as_deepmimic_json(tmp_path, capsys):
    d = tmp_path / "clip.json"
    d.mkdir()
    msg = cli_error(capsys, "inspect", str(d))
    assert str(d) in msg and "is a folder" in msg and "DeepMimic" in msg


def test_folder_as_heldout_clip(tmp_path, capsys):
    d = tmp_path / "held.bvh"
    d.mkdir()
    msg = cli_error(capsys, "compare", "walk", "--heldout", str(d))
    assert str(d) in msg and "is a folder" in msg


# --- a file that does not exist ----------------------------------------------------------------


def test_missing_asf(tmp_path, capsys):
    missing = tmp_path / "none.asf"
    msg = cli_error(capsys, "inspect", AMC, "--asf", str(missing))
    assert str(missing) in msg and "no such file" in msg and "Acclaim skeleton" in msg


def test_missing_amc(tmp_path, capsys):
    missing = tmp_path / "none.amc"
    msg = cli_error(capsys, "inspect", str(missing), "--asf", ASF)
    assert str(missing) in msg and "no such file" in msg and "Acclaim motion" in msg


def test_missing_label_csv(tmp_path, capsys):
    missing = tmp_path / "labels.csv"
    msg = cli_error(capsys, "inspect", "walk", "--labels", str(missing))
    assert str(missing) in msg and "no such file" in msg


# --- bytes that are not UTF-8 ------------------------------------------------------------------


def test_label_csv_not_utf8(tmp_path, capsys):
    p = tmp_path / "labels.csv"
    p.write_bytes(b"frame,state\n0,left\n1,gauche\xe9\n")
    msg = cli_error(capsys, "inspect", "walk", "--labels", str(p))
    assert f"{p}, line 3" in msg and "not UTF-8" in msg and "0xe9" in msg


def test_deepmimic_json_not_utf8(tmp_path, capsys):
    p = tmp_path / "clip.json"
    p.write_bytes(b'{"Loop": "wrap",\n "Frames": [\xff]}')
    msg = cli_error(capsys, "inspect", str(p))
    assert f"{p}, line 2" in msg and "not UTF-8" in msg and "DeepMimic" in msg


# --- a file that cannot be read ----------------------------------------------------------------


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads a file whatever its permissions")
def test_unreadable_bvh(tmp_path, capsys):
    p = tmp_path / "clip.bvh"
    p.write_bytes(open(BVH, "rb").read())
    p.chmod(0)
    msg = cli_error(capsys, "inspect", str(p))
    assert str(p) in msg and "permission denied" in msg


def test_no_traceback_from_the_installed_command(tmp_path):
    """The same through ``python -m bayes_gpdm`` (what a user runs)."""
    r = subprocess.run(
        [sys.executable, "-m", "bayes_gpdm", "inspect", AMC, "--asf", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.startswith("error: ") and len(r.stderr.splitlines()) == 1


# --- every option checked before any work -------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "option", "expected"),
    [
        (["compare", "walk", "--steps", "0"], "--steps", "expected a number >= 2"),
        (["compare", "walk", "--steps", "-5"], "--steps", "expected a number >= 2"),
        (["report", "walk", "--steps", "0"], "--steps", "expected a number >= 2"),
        (["report", "walk", "--draws", "0"], "--draws", "expected a number >= 1"),
        (["report", "walk", "--draws", "-3"], "--draws", "expected a number >= 1"),
        (["report", "walk", "--seed", "-1"], "--seed", "from 0 to"),
        (["report", "walk", "--seed", str(2**64)], "--seed", "from 0 to"),
        (["inspect", "walk", "--fps", "0"], "--fps", "expected a finite number > 0"),
        (["inspect", "walk", "--fps", "-30"], "--fps", "expected a finite number > 0"),
        (["inspect", "walk", "--fps", "nan"], "--fps", "expected a finite number > 0"),
        (["inspect", AMC, "--asf", ASF, "--amc-rate", "0"], "--amc-rate", "> 0"),
        (["inspect", BVH, "--scale", "inf"], "--scale", "> 0"),
        (["compare", "walk", "--latent-dim", "0"], "--latent-dim", "expected a number >= 1"),
    ],
)
def test_bad_numbers_stop_at_parsing(argv, option, expected, capsys):
    """argparse rejects them (exit 2, usage and the option) before the command starts."""
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {option}" in err and expected in err and "Traceback" not in err


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["inspect", "walk", "--end-effector", "left_foot=NoSuchJoint"], ["'NoSuchJoint'"]),
        (["inspect", BVH, "--end-effector", "left_foot=NoSuchJoint"], ["'NoSuchJoint'"]),
        (["inspect", "walk", "--end-effector", "left_fot=left_ankle"], ["'left_fot'"]),
        (["inspect", "walk", "--end-effector", "left_foot"], ["--end-effector", "NAME=JOINT"]),
        (["inspect", "walk", "--end-effector", "=left_ankle"], ["--end-effector", "NAME=JOINT"]),
        (["compare", "walk", "--rename", "none"], ["--rename", "OLD=NEW"]),
        (["compare", "walk", "--rename", "none=a", "--rename", "none=b"], ["--rename", "twice"]),
        (["inspect", "walk", "--units", "cm"], ["--units", "'walk'"]),
        (["inspect", BVH, "--units", "cm", "--scale", "0.01"], ["--units or --scale"]),
        (["inspect", BVH, "--asf", ASF], ["--asf", ".amc"]),
        (["inspect", "walk", "--amc-rate", "60"], ["--amc-rate", "--asf"]),
        (["compare", "walk", "--plot", "/no/such/dir/x.png"], ["/no/such/dir", "does not exist"]),
        (["compare", "walk", "--plot", "latent.txt"], ["--plot", ".png"]),
    ],
)
def test_bad_options_are_one_line_errors(argv, words, capsys):
    msg = cli_error(capsys, *argv)
    assert all(w in msg for w in words), msg


def test_plot_into_a_missing_folder_creates_nothing(tmp_path, capsys):
    target = tmp_path / "new" / "deeper" / "x.png"
    cli_error(capsys, "compare", "walk", "--plot", str(target))
    assert list(tmp_path.iterdir()) == []


def test_end_effector_on_a_bundled_clip_is_applied(capsys):
    assert main(["inspect", "walk", "--end-effector", "left_foot=left_knee", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["end_effectors"]["left_foot"] == "left_knee"
    assert s["end_effectors"]["right_foot"] == "right_ankle"  # the others keep their joints


def test_drop_first_frame_on_a_bundled_clip(capsys):
    assert main(["inspect", "walk", "--drop-first-frame", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["frames"] == 38
    assert load_motion("walk").loop and not load_motion("walk", drop_first_frame=True).loop


# --- small things: a BVH without hierarchy, empty Acclaim files, Ctrl-C -------------------------


def test_bvh_starting_with_motion(tmp_path, capsys):
    p = tmp_path / "motion_only.bvh"
    p.write_text("MOTION\nFrames: 1\nFrame Time: 0.0333\n0 0 0\n")
    msg = cli_error(capsys, "inspect", str(p))
    assert f"{p}, line 1" in msg and "found MOTION" in msg and "hierarchy" in msg


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n"])
def test_empty_asf(tmp_path, capsys, text):
    p = tmp_path / "empty.asf"
    p.write_text(text)
    msg = cli_error(capsys, "inspect", AMC, "--asf", str(p))
    assert str(p) in msg and "line 0" not in msg and "no content" in msg


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n"])
def test_empty_amc(tmp_path, capsys, text):
    p = tmp_path / "empty.amc"
    p.write_text(text)
    msg = cli_error(capsys, "inspect", str(p), "--asf", ASF)
    assert str(p) in msg and "line 0" not in msg and "no content" in msg


def test_ctrl_c_is_a_short_message_and_exit_130(tmp_path):
    """SIGINT while the command reads its input (a FIFO that never ends): no traceback."""
    fifo = tmp_path / "stream.bvh"
    os.mkfifo(fifo)
    # the command gets SIGINT's default action, as from a terminal: a pytest started in the
    # background of a non-interactive shell ignores SIGINT, a child inherits that and Python
    # then never sees the signal (no preexec_fn: forking a JAX process warns)
    ours = signal.signal(signal.SIGINT, signal.SIG_DFL)
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "bayes_gpdm", "inspect", str(fifo)],
            stderr=subprocess.PIPE,
            text=True,
        )
    finally:
        signal.signal(signal.SIGINT, ours)
    try:
        deadline = time.monotonic() + 120
        while True:  # a writer opens without blocking only once the command has the FIFO open
            try:
                writer = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
                break
            except OSError:
                assert proc.poll() is None and time.monotonic() < deadline
                time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=180)
        os.close(writer)
    finally:
        proc.kill()
    assert proc.returncode == 130
    assert err.strip() == "interrupted; rerun the same command to resume"


def test_amc_frame_without_a_bone_line(tmp_path, capsys):
    p = tmp_path / "partial.amc"
    text = open(AMC).read().replace("lwrist 0.0\n", "")
    p.write_text(text)
    msg = cli_error(capsys, "inspect", str(p), "--asf", ASF)
    line = text.splitlines().index("2") + 1
    assert f"{p}, line {line}" in msg and "'lwrist'" in msg and "--amc-missing zero" in msg
    with pytest.warns(UserWarning, match="1 of 3 frames lack bone lines"):
        assert main(["inspect", str(p), "--asf", ASF, "--amc-missing", "zero", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["frames"] == 3
