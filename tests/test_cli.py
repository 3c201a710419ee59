import json
import subprocess
import sys

import pytest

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


def test_version_is_the_package_version(capsys):
    import tomllib
    from pathlib import Path

    import pytest

    from bayes_gpdm import __version__

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out == f"bayes-gpdm {__version__}\n"
    pyproject = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    assert pyproject["project"]["version"] == __version__


def test_clips_lists_every_bundled_clip_with_frames_rate_and_loop(capsys):
    from bayes_gpdm.motion.deepmimic import clip_path, list_clips

    assert main(["clips", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == list_clips()
    assert {"walk", "run", "walker/0walk_forward"} <= {r["name"] for r in rows}
    for r in rows:  # against the DeepMimic files themselves
        doc = json.loads(clip_path(r["name"]).read_text())
        assert r["frames"] == len(doc["Frames"]), r
        assert abs(r["frame_rate"] - 1.0 / doc["Frames"][0][0]) < 1e-3, r
        assert r["cyclic"] == (doc.get("Loop") == "wrap"), r
    assert main(["clips"]) == 0
    text = capsys.readouterr().out.splitlines()
    assert text[0].split() == ["clip", "frames", "rate", "(1/s)", "duration", "(s)", "cyclic"]
    walk = next(line.split() for line in text if line.split()[0] == "walk")
    cyclic = next(r["cyclic"] for r in rows if r["name"] == "walk")
    assert walk[1] == "39" and walk[-1] == ("yes" if cyclic else "no")


def test_report_inputs_echo_every_option_resolved():
    from bayes_gpdm.cli import NOT_ECHOED, build_parser, report_inputs

    argv = ["report", "walk", "--quick", "--fps", "20", "--rename", "none=flight", "--seed", "4"]
    args = build_parser().parse_args(argv)
    inputs = report_inputs(args)
    json.dumps(inputs)  # JSON-ready
    # every option of the subcommand, but the display ones, is echoed
    assert set(vars(args)) - {"command", "func", *NOT_ECHOED} == set(inputs)
    assert inputs["source"] == ["walk"] and inputs["fps"] == 20.0 and inputs["seed"] == 4
    assert inputs["quick"] is True and inputs["rename"] == {"none": "flight"}
    # defaults resolved as the command resolves them
    assert inputs["amc_rate"] == 120.0 and inputs["amc_missing"] == "error"
    assert inputs["heldout"] == ["walker/0walk_forward"] and inputs["out"] == "reports/walk"
    assert inputs["labels"] == "contacts (automatic)" and inputs["cyclic"] == "each clip's own"
    off = report_inputs(build_parser().parse_args(["report", "walk", "--heldout", "none"]))
    assert off["heldout"] == []


def test_a_renamed_state_has_its_new_name_in_every_metric(capsys):
    # the run has flight frames ("none"); after --rename the metrics of the clip and of both
    # models' rollouts call them "flight" too, as the labels and the switched model do
    assert (
        main(
            [
                "compare",
                "run",
                "--rename",
                "none=flight",
                "--steps",
                "40",
                "--latent-dim",
                "2",
                "--json",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert out["settings"]["rename"] == [["none", "flight"]]
    text = json.dumps({k: v for k, v in out.items() if k != "settings"})
    assert '"flight"' in text and '"none"' not in text
    fractions = [
        v["contact_state_fraction"]
        for v in _metric_blocks(out)
        if isinstance(v, dict) and "contact_state_fraction" in v
    ]
    assert fractions and all(set(f) == {"left", "right", "both", "flight"} for f in fractions)


def _metric_blocks(tree):
    """Every dict inside a JSON tree."""
    if isinstance(tree, dict):
        yield tree
        for v in tree.values():
            yield from _metric_blocks(v)
    elif isinstance(tree, list):
        for v in tree:
            yield from _metric_blocks(v)


CONFIG = """
source = ["walk", "walker/turn_left0"]
heldout = ["walker/0walk_forward"]
preset = "quick"
seed = 4
draws = 12
steps = 50
latent_dim = 3
difference = true
drop_first_frame = false
cyclic = false
simulation = "exact"
[rename]
none = "flight"
"""
SAME_ARGV = [
    "report", "walk", "walker/turn_left0", "--heldout", "walker/0walk_forward", "--quick",
    "--seed", "4", "--draws", "12", "--steps", "50", "--latent-dim", "3", "--difference",
    "--keep-first-frame", "--no-cyclic", "--simulation", "exact", "--rename", "none=flight",
]  # fmt: skip


def _resolved(argv):
    from bayes_gpdm.cli import build_parser, report_inputs, with_config

    parser = build_parser()
    args = parser.parse_args(argv)
    if args.config_file:
        args = with_config(parser, argv, args)
    out = report_inputs(args)
    out.pop("config_file")
    return out


def test_a_config_file_sets_what_the_same_options_set(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG)
    assert _resolved(["report", "--config", str(cfg)]) == _resolved(SAME_ARGV)
    # the command line wins over the file, lists included (replaced, not added to)
    over = _resolved(
        ["report", "--config", str(cfg), "--seed", "7", "--heldout", "walker/turn_right0"]
    )
    assert over["seed"] == 7 and over["heldout"] == ["walker/turn_right0"]
    assert over["draws"] == 12 and over["rename"] == {"none": "flight"}
    sources = _resolved(["report", "run", "--config", str(cfg), "--heldout", "none"])["source"]
    assert sources == ["run"]


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("draws = 'many'", "--draws"),
        ("no_such_option = 1", "--no-such-option"),
        ("difference = 3", "not true or false"),
        ("preset = 'fast'", "preset"),
        ("source = [1, 2]", "source"),
        ("draws = [", "not valid TOML"),
    ],
)
def test_a_bad_config_is_an_error_naming_the_file(tmp_path, capsys, text, expected):
    cfg = tmp_path / "bad.toml"
    cfg.write_text('source = "walk"\n' + text if not text.startswith("source") else text)
    assert main(["report", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and expected in err, err
    assert not (tmp_path / "reports").exists()
