import numpy as np
import pytest

from bayes_gpdm.contacts import (
    FOOT_STATES,
    ContactThresholds,
    label_contacts,
    read_labels_csv,
    rename_states,
    stance_fraction,
    state_summary,
    write_labels_csv,
)
from bayes_gpdm.contacts.labels import hysteresis, min_durations
from bayes_gpdm.errors import BayesGPDMError, MotionFileError
from bayes_gpdm.motion.deepmimic import WALK_CLIPS

WALKS = list(WALK_CLIPS)


def _cyclic_runs(states, value):
    """Lengths of runs of ``value`` in a looping sequence."""
    s = np.asarray(states) == value
    if s.all():
        return [s.size]
    k = int(np.argmin(s))  # start at a frame outside the state
    s = np.roll(s, -k)
    runs, n = [], 0
    for v in s:
        if v:
            n += 1
        elif n:
            runs.append(n)
            n = 0
    if n:
        runs.append(n)
    return runs


@pytest.mark.parametrize("name", WALKS)
def test_walking_alternates_stance_with_short_double_support(name, all_clips):
    m = all_clips[name]
    lab = label_contacts(m)
    sf = stance_fraction(lab)
    # each foot in stance about 60 % of the cycle (DATA.md); allow the clip-to-clip spread
    assert 0.45 < sf["left"] < 0.75 and 0.45 < sf["right"] < 0.75
    both = FOOT_STATES.index("both")
    none = FOOT_STATES.index("none")
    frac_both = np.mean(lab.states == both)
    assert 0.08 < frac_both < 0.35
    # double support is short: each run well under a third of the cycle
    assert max(_cyclic_runs(lab.states, both)) * m.frame_time < 0.3
    # no flight phase beyond the clip seam's couple of frames
    assert np.mean(lab.states == none) <= 0.06
    # single support alternates: left and right single-support runs interleave
    seq = [s for s in lab.states if s in (0, 1)]
    changes = np.count_nonzero(np.diff(seq))
    assert changes >= 1


def test_running_has_flight_and_no_double_support(run_clip):
    lab = label_contacts(run_clip)
    sf = stance_fraction(lab)
    assert sf["left"] < 0.4 and sf["right"] < 0.4
    assert np.mean(lab.states == FOOT_STATES.index("none")) > 0.2
    assert np.mean(lab.states == FOOT_STATES.index("both")) == 0.0


def test_hysteresis_and_minimum_duration():
    enter = np.array([0, 1, 0, 0, 0, 0, 1, 0, 0], dtype=bool)
    stay = np.array([0, 1, 1, 1, 0, 1, 1, 1, 0], dtype=bool)
    np.testing.assert_array_equal(hysteresis(enter, stay), [0, 1, 1, 1, 0, 0, 1, 1, 0])
    mask = np.array([1, 1, 1, 0, 1, 1, 1, 0, 0, 0, 1, 0, 0], dtype=bool)
    # contacts shorter than 2 frames dropped, then gaps shorter than 2 frames filled
    np.testing.assert_array_equal(
        min_durations(mask, 2, 2), [1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0]
    )


def test_thresholds_change_labels(walk):
    strict = label_contacts(walk, thresholds=ContactThresholds(height_on=0.005, height_off=0.01))
    loose = label_contacts(walk)
    assert strict.in_contact.sum() < loose.in_contact.sum()
    with pytest.raises(BayesGPDMError):
        ContactThresholds(height_on=0.1, height_off=0.05)


def test_known_floor(walk):
    lab = label_contacts(walk, floor=0.0)
    assert 0.45 < stance_fraction(lab)["left"] < 0.75
    high = label_contacts(walk, floor=-1.0)  # floor a metre below: nothing touches
    assert not high.in_contact.any()


def test_rename_and_merge(run_clip):
    lab = label_contacts(run_clip)
    flight = rename_states(lab, {"none": "flight"})
    assert flight.alphabet == ("left", "right", "both", "flight")
    np.testing.assert_array_equal(flight.states, lab.states)
    merged = rename_states(lab, {"left": "stance", "right": "stance", "both": "stance"})
    assert merged.alphabet == ("stance", "none")
    assert set(merged.state_names) == {"stance", "none"}
    with pytest.raises(BayesGPDMError, match="unknown states"):
        rename_states(lab, {"pause": "x"})


def test_state_summary_counts(walk):
    lab = label_contacts(walk)
    s = state_summary(lab, walk.frame_time, cyclic=True)
    assert sum(v["frames"] for v in s.values()) == walk.num_frames
    assert s["both"]["runs"] == 2  # two double-support phases per gait cycle


def test_csv_round_trip(tmp_path, walk):
    lab = rename_states(label_contacts(walk), {"both": "double"})
    p = write_labels_csv(lab, tmp_path / "labels.csv")
    assert p.read_text().splitlines()[0] == "frame,state"
    back = read_labels_csv(p, walk.num_frames, alphabet=lab.alphabet)
    np.testing.assert_array_equal(back.states, lab.states)
    assert back.alphabet == lab.alphabet
    assert [f.name for f in tmp_path.iterdir()] == ["labels.csv"]  # no temp files left


def _csv(tmp_path, text):
    p = tmp_path / "lab.csv"
    p.write_text(text)
    return p


def test_csv_errors(tmp_path):
    with pytest.raises(MotionFileError, match=r"lab.csv, line 1: expected the header"):
        read_labels_csv(_csv(tmp_path, "t,s\n0,push\n"), 1)
    with pytest.raises(MotionFileError, match=r"line 3: expected frame 1.*got 2"):
        read_labels_csv(_csv(tmp_path, "frame,state\n0,push\n2,pull\n"), 3)
    with pytest.raises(MotionFileError, match=r"line 2: frame 'x' is not an integer"):
        read_labels_csv(_csv(tmp_path, "frame,state\nx,push\n"), 1)
    with pytest.raises(MotionFileError, match=r"has 2 frames, the motion has 5"):
        read_labels_csv(_csv(tmp_path, "frame,state\n0,push\n1,pull\n"), 5)
    with pytest.raises(MotionFileError, match=r"line 3: unknown state 'paws'"):
        read_labels_csv(
            _csv(tmp_path, "frame,state\n0,push\n1,paws\n"), 2, alphabet=("push", "pull", "pause")
        )
    with pytest.raises(MotionFileError, match=r"line 2: expected 2 fields"):
        read_labels_csv(_csv(tmp_path, "frame,state\n0,push,extra\n"), 1)


def test_csv_lone_carriage_returns_end_lines_and_csv_errors_name_the_line(tmp_path):
    # found by tests/test_fuzz_readers.py: a lone CR (old Mac line ends, or a stray byte) made
    # csv raise its own _csv.Error instead of a MotionFileError
    p = tmp_path / "lab.csv"
    p.write_bytes(b"frame,state\r0,push\r1,pull\r")
    assert read_labels_csv(p, 2).state_names == ["push", "pull"]
    p.write_bytes(b"\r,state\n0,push\n")
    with pytest.raises(MotionFileError, match=r"lab.csv, line 1: expected the header"):
        read_labels_csv(p, 1)
    p.write_bytes(b"frame,state\n0," + b"x" * 200_000 + b"\n")
    with pytest.raises(MotionFileError, match=r"lab.csv, line 2: not a CSV file: field larger"):
        read_labels_csv(p, 1)


def test_labels_that_do_not_fit_the_motion(walk):
    lab = label_contacts(walk)
    with pytest.raises(BayesGPDMError, match="contact labels have 5 frames"):
        walk.with_contacts(lab.take(np.arange(5)))


def test_a_clip_far_above_the_floor_warns(walk):
    import dataclasses
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the negative control: the clip on the floor is quiet
        reference = label_contacts(walk)
    lifted = dataclasses.replace(walk, root_translation=walk.root_translation + [0.0, 28.0, 0.0])
    with pytest.warns(UserWarning, match=r"rests \+28\.\d\d m from the floor y = 0"):
        labels = label_contacts(lifted)
    np.testing.assert_array_equal(labels.states, reference.states)  # found all the same
