"""Fuzzing the file readers (issue 15): real files, mutated, must give a valid result or our error.

Every reader (BVH, ASF + AMC, DeepMimic clips, label CSVs, and ``load_motion`` in front of them)
is fed mutations of a real file: truncated, a line or token deleted, repeated or swapped, a token
replaced by another of the file or by a number or word (huge, tiny, nan, inf, negative counts,
braces, keywords), bytes flipped or inserted (invalid UTF-8 among them). Each read must either
return a valid result (a :class:`Motion` with at least one frame, finite values and a finite
frame rate, or contact labels of the right length) or raise
:class:`~bayes_gpdm.errors.BayesGPDMError` (``MotionFileError``...), within a few seconds.
Any other exception, a non-finite or empty motion, or a hang fails the test, and hypothesis
shrinks it to a small mutation.

Sizes: ``make test`` runs the example counts below, derandomized (the same examples on every
run, no example database), in a few seconds. ``make fuzz`` runs the same tests with
``BAYES_GPDM_FUZZ_SCALE=20`` (20 times the examples) and ``BAYES_GPDM_FUZZ_RANDOM=1`` (fresh
random examples each run, failures kept in ``.hypothesis/`` and replayed first next time).
"""

from __future__ import annotations

import collections
import contextlib
import math
import os
import re
import signal
import threading
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bayes_gpdm.contacts import FOOT_STATES, label_contacts, read_labels_csv, write_labels_csv
from bayes_gpdm.errors import BayesGPDMError
from bayes_gpdm.motion.asf_amc import read_amc, read_asf
from bayes_gpdm.motion.bvh import read_bvh
from bayes_gpdm.motion.deepmimic import clip_path, read_deepmimic
from bayes_gpdm.motion.io import load_motion
from bayes_gpdm.motion.motion import ContactLabels, Motion

DATA = Path(__file__).parent / "data"

#: Multiplies every test's example count (``make fuzz``: 20).
SCALE = max(1, int(os.environ.get("BAYES_GPDM_FUZZ_SCALE", "1")))
#: Fresh random examples (``make fuzz``) instead of the same derandomized ones (``make test``).
RANDOM = os.environ.get("BAYES_GPDM_FUZZ_RANDOM", "") not in ("", "0")
#: Seconds one read may take before it counts as a hang (the seeds read in milliseconds).
TIMEOUT_S = float(os.environ.get("BAYES_GPDM_FUZZ_TIMEOUT", "5"))

#: Examples per test under ``make test``, per format: BVH 300, ASF/AMC 300, DeepMimic 200,
#: label CSV 200, load_motion 100 (a few seconds in all on one core).
EXAMPLES = {
    "bvh": 100,  # per seed file, 3 seeds
    "asf": 75,  # per seed pair, 2 pairs
    "amc": 50,  # per seed pair, 3 pairs
    "deepmimic": 100,  # per seed clip, 2 clips
    "labels": 200,
    "load_motion": 100,
}


def fuzz_settings(examples: int):
    extra = {} if RANDOM else {"database": None}
    return settings(
        max_examples=examples * SCALE,
        derandomize=not RANDOM,
        deadline=None,
        print_blob=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
        **extra,
    )


# --- Mutations -----------------------------------------------------------------------------------

#: A token: a run of bytes without white space or the separators of JSON, CSV, BVH and ASF.
TOKEN = re.compile(rb"[^\s,\[\]{}():]+")

#: Replacement numbers worth trying on every format (and the empty token).
SPECIAL_NUMBERS = [
    b"nan",
    b"NaN",
    b"-nan",
    b"inf",
    b"-inf",
    b"Infinity",
    b"-Infinity",
    b"1e308",
    b"1e309",
    b"-1e400",
    b"1e-320",
    b"0",
    b"-0",
    b"-1",
    b"-3",
    b"99999999999999999999",
    b"1" + b"0" * 400,
    b"0x10",
    b"1_0",
    b"",
]
#: Replacement words worth trying: separators, quotes, odd bytes, keywords of the formats.
SPECIAL = [
    *SPECIAL_NUMBERS,
    b"{",
    b"}",
    b"[",
    b"]",
    b",",
    b":",
    b'"',
    b"#",
    b"null",
    b"true",
    b"{}",
    b"[]",
    b"\x00",
    b"\xff\xfe",
    b"\xc3",
    b"\r",
    b"ROOT",
    b"JOINT",
    b"End",
    b"Site",
    b"OFFSET",
    b"CHANNELS",
    b"MOTION",
    b"Frames:",
    b"begin",
    b"end",
    b"root",
    b"dof",
    b"limits",
    b":DEGREES",
    b":RADIANS",
    b"Frames",
    b"Loop",
]

_numbers = st.one_of(
    st.integers(-(10**30), 10**30).map(lambda i: str(i).encode()),
    st.floats(allow_nan=True, allow_infinity=True).map(lambda f: repr(f).encode()),
    st.floats(-1e6, 1e6).map(lambda f: f"{f:.3e}".encode()),
)
_words = st.text(st.characters(codec="utf-8"), max_size=8).map(lambda s: s.encode())


def _lines(data: bytes) -> list[bytes]:
    return data.splitlines(keepends=True)


def _truncate(draw, data: bytes) -> bytes:
    return data[: draw(st.integers(0, max(len(data) - 1, 0)))]


def _delete_line(draw, data: bytes) -> bytes:
    lines = _lines(data)
    if not lines:
        return data
    i = draw(st.integers(0, len(lines) - 1))
    return b"".join(lines[:i] + lines[i + 1 :])


def _duplicate_line(draw, data: bytes) -> bytes:
    lines = _lines(data)
    if not lines:
        return data
    i = draw(st.integers(0, len(lines) - 1))
    return b"".join(lines[: i + 1] + lines[i:])


def _swap_lines(draw, data: bytes) -> bytes:
    lines = _lines(data)
    if len(lines) < 2:
        return data
    i = draw(st.integers(0, len(lines) - 2))
    lines[i], lines[i + 1] = lines[i + 1], lines[i]
    return b"".join(lines)


def _pick_token(draw, data: bytes) -> re.Match | None:
    tokens = list(TOKEN.finditer(data))
    return tokens[draw(st.integers(0, len(tokens) - 1))] if tokens else None


def _delete_token(draw, data: bytes) -> bytes:
    m = _pick_token(draw, data)
    return data if m is None else data[: m.start()] + data[m.end() :]


def _duplicate_token(draw, data: bytes) -> bytes:
    m = _pick_token(draw, data)
    return data if m is None else data[: m.end()] + b" " + m.group() + data[m.end() :]


def _replace_token(draw, data: bytes) -> bytes:
    m = _pick_token(draw, data)
    if m is None:
        return data
    others = [t.group() for t in TOKEN.finditer(data)]
    new = draw(st.one_of(st.sampled_from(SPECIAL), st.sampled_from(others), _numbers, _words))
    return data[: m.start()] + new + data[m.end() :]


#: A number token (most of every file's tokens: replacing one by another keeps a file readable).
NUMBER = re.compile(rb"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _replace_number(draw, data: bytes) -> bytes:
    numbers = [m for m in TOKEN.finditer(data) if NUMBER.fullmatch(m.group())]
    if not numbers:
        return data
    m = numbers[draw(st.integers(0, len(numbers) - 1))]
    new = draw(st.one_of(st.sampled_from(SPECIAL_NUMBERS), _numbers))
    return data[: m.start()] + new + data[m.end() :]


def _flip_bytes(draw, data: bytes) -> bytes:
    if not data:
        return data
    out = bytearray(data)
    for _ in range(draw(st.integers(1, 4))):
        out[draw(st.integers(0, len(out) - 1))] = draw(st.integers(0, 255))
    return bytes(out)


def _insert_bytes(draw, data: bytes) -> bytes:
    at = draw(st.integers(0, len(data)))
    return data[:at] + draw(st.binary(min_size=1, max_size=6)) + data[at:]


MUTATIONS = {
    "truncate": _truncate,
    "delete line": _delete_line,
    "duplicate line": _duplicate_line,
    "swap lines": _swap_lines,
    "delete token": _delete_token,
    "duplicate token": _duplicate_token,
    "replace token": _replace_token,
    "replace number": _replace_number,
    "flip bytes": _flip_bytes,
    "insert bytes": _insert_bytes,
}


@st.composite
def mutated(draw, data: bytes) -> bytes:
    """``data`` after one to three mutations (:data:`MUTATIONS`)."""
    for _ in range(draw(st.integers(1, 3))):
        data = MUTATIONS[draw(st.sampled_from(sorted(MUTATIONS)))](draw, data)
    return data


# --- Running a reader ----------------------------------------------------------------------------


#: Outcomes of the reads of the running test by reader ("read_bvh: MotionFileError"...), and
#: a few messages of errors that name no file, printed at its end (``pytest -s`` shows them).
OUTCOMES: collections.Counter = collections.Counter()
UNNAMED: dict[str, str] = {}


@pytest.fixture(autouse=True)
def outcomes(request):
    OUTCOMES.clear()
    UNNAMED.clear()
    yield
    if OUTCOMES:
        print(f"\n{request.node.name}: {dict(sorted(OUTCOMES.items()))}")
    for message in list(UNNAMED.values())[:5]:
        print(f"    names no file: {message[:160]}")


class ReaderHang(Exception):
    """A read ran past :data:`TIMEOUT_S`."""


@contextlib.contextmanager
def time_limit(seconds: float):
    """Raise :class:`ReaderHang` in the block after ``seconds`` (SIGALRM: main thread only, where
    pytest and pytest-xdist workers run tests; elsewhere pytest-timeout is the only guard).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_alarm(signum, frame):
        raise ReaderHang(f"the reader ran past {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def run_reader(read, *args, **kwargs):
    """``read(*args, **kwargs)``, or None when it raised the library's error (any other
    exception, and a hang, propagate and fail the example).
    """
    try:
        with time_limit(TIMEOUT_S), warnings.catch_warnings():
            # the readers warn about odd but readable input (a guessed unit, renamed joints)
            warnings.simplefilter("ignore", UserWarning)
            result = read(*args, **kwargs)
    except BayesGPDMError as e:
        assert str(e), f"{type(e).__name__} without a message"
        OUTCOMES[f"{read.__name__}: {type(e).__name__}"] += 1
        if getattr(e, "path", None) is None:
            UNNAMED.setdefault(f"{type(e).__name__}: {str(e)[:40]}", f"{type(e).__name__}: {e}")
        return None
    OUTCOMES[f"{read.__name__}: read"] += 1
    return result


def assert_valid_motion(m) -> None:
    assert isinstance(m, Motion), type(m)
    assert m.num_frames >= 1
    assert math.isfinite(m.frame_time) and m.frame_time > 0
    assert math.isfinite(m.frame_rate), f"frame time {m.frame_time!r} s: an infinite frame rate"
    sk = m.skeleton
    assert m.rotations.shape == (m.num_frames, sk.num_joints, 4)
    arrays = {
        "root translation": m.root_translation,
        "rotations": m.rotations,
        "skeleton offsets": sk.offsets,
    }
    if m.joint_translations is not None:
        arrays["joint translations"] = m.joint_translations
    for e in sk.end_effectors:
        arrays[f"end effector {e.name}"] = e.offset
    for what, a in arrays.items():
        assert np.isfinite(a).all(), f"non-finite {what}"
    np.testing.assert_allclose(np.linalg.norm(m.rotations, axis=-1), 1.0, atol=1e-9)


def assert_valid_labels(labels, num_frames: int, alphabet) -> None:
    assert isinstance(labels, ContactLabels), type(labels)
    assert labels.num_frames == num_frames
    assert labels.in_contact.shape == (num_frames, 0)
    assert labels.alphabet and all(isinstance(s, str) and s for s in labels.alphabet)
    assert labels.states.min() >= 0 and labels.states.max() < len(labels.alphabet)
    if alphabet is not None:
        assert labels.alphabet == tuple(alphabet)


# --- Seeds ---------------------------------------------------------------------------------------

BVH_SEEDS = {
    "bvh_cmu.bvh": {},
    "bvh_studio.bvh": {},
    "bvh_revolute.bvh": {},
}
#: ASF + AMC pairs, with the keywords that read the unmutated pair.
AMC_SEEDS = {
    ("acclaim_walk.asf", "acclaim_walk.amc"): {},
    ("acclaim_walk.asf", "acclaim_rest.amc"): {},
    ("acclaim_rad.asf", "acclaim_rad.amc"): {"require_feet": False},
}
DEEPMIMIC_SEEDS = ("walk", "walker/turn_left0")


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def write(folder: Path, name: str, data: bytes) -> Path:
    path = folder / name
    path.write_bytes(data)
    return path


def test_the_seeds_read():
    """The unmutated files are valid: the fuzzing starts from readable input."""
    for name, kw in BVH_SEEDS.items():
        assert_valid_motion(read_bvh(DATA / name, **kw))
    for (asf, amc), kw in AMC_SEEDS.items():
        assert_valid_motion(read_amc(DATA / amc, DATA / asf, **kw))
    for clip in DEEPMIMIC_SEEDS:
        assert_valid_motion(read_deepmimic(clip_path(clip)))


# --- The tests -----------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", sorted(BVH_SEEDS))
def test_bvh_mutants(seed, workdir):
    original = (DATA / seed).read_bytes()

    @fuzz_settings(EXAMPLES["bvh"])
    @given(data=mutated(original))
    def check(data):
        path = write(workdir, "mutant.bvh", data)
        m = run_reader(read_bvh, path, **BVH_SEEDS[seed])
        if m is not None:
            assert_valid_motion(m)

    check()


@pytest.mark.parametrize("seed", sorted({asf for asf, _ in AMC_SEEDS}))
def test_asf_mutants(seed, workdir):
    """A mutated ASF, with an AMC that plays on the original."""
    amc, kw = next((DATA / a, k) for (s, a), k in AMC_SEEDS.items() if s == seed)
    original = (DATA / seed).read_bytes()

    @fuzz_settings(EXAMPLES["asf"])
    @given(data=mutated(original))
    def check(data):
        path = write(workdir, "mutant.asf", data)
        asf = run_reader(read_asf, path)
        if asf is not None:
            m = run_reader(read_amc, amc, asf, **kw)
            if m is not None:
                assert_valid_motion(m)

    check()


@pytest.mark.parametrize("seed", sorted(AMC_SEEDS), ids=lambda s: s[1])
def test_amc_mutants(seed, workdir):
    """A mutated AMC on its original ASF."""
    asf = read_asf(DATA / seed[0])
    original = (DATA / seed[1]).read_bytes()

    @fuzz_settings(EXAMPLES["amc"])
    @given(data=mutated(original), zero=st.booleans())
    def check(data, zero):
        path = write(workdir, "mutant.amc", data)
        missing = "zero" if zero else "error"
        m = run_reader(read_amc, path, asf, missing_bones=missing, **AMC_SEEDS[seed])
        if m is not None:
            assert_valid_motion(m)

    check()


@pytest.mark.parametrize("clip", DEEPMIMIC_SEEDS)
def test_deepmimic_mutants(clip, workdir):
    """A mutated bundled clip (read from the installed pybullet_data, written only to tmp)."""
    original = clip_path(clip).read_bytes()

    @fuzz_settings(EXAMPLES["deepmimic"])
    @given(data=mutated(original))
    def check(data):
        path = write(workdir, "mutant.txt", data)
        m = run_reader(read_deepmimic, path)
        if m is not None:
            assert_valid_motion(m)

    check()


@pytest.fixture(scope="module")
def label_seed(workdir, walk):
    """A label CSV written from the walk's automatic labels, and its frame count."""
    labels = label_contacts(walk)
    path = write_labels_csv(labels, workdir / "seed.csv")
    return path.read_bytes(), walk.num_frames


def test_label_csv_mutants(label_seed, workdir):
    original, num_frames = label_seed

    @fuzz_settings(EXAMPLES["labels"])
    @given(data=mutated(original), alphabet=st.sampled_from([None, FOOT_STATES]))
    def check(data, alphabet):
        path = write(workdir, "mutant.csv", data)
        labels = run_reader(read_labels_csv, path, num_frames, alphabet=alphabet)
        if labels is not None:
            assert_valid_labels(labels, num_frames, alphabet)

    check()


#: load_motion's seeds: a file name with the right suffix, its bytes, and its keywords.
def _load_motion_seeds() -> list[tuple[str, bytes, dict]]:
    walk = clip_path("walk").read_bytes()
    return [
        ("mutant.bvh", (DATA / "bvh_cmu.bvh").read_bytes(), {}),
        ("mutant.txt", walk, {}),
        ("mutant.json", walk, {"drop_first_frame": True}),
        (
            "mutant.amc",
            (DATA / "acclaim_walk.amc").read_bytes(),
            {"asf": DATA / "acclaim_walk.asf"},
        ),
    ]


def test_load_motion_mutants(workdir):
    seeds = _load_motion_seeds()

    @fuzz_settings(EXAMPLES["load_motion"])
    @given(seed=st.sampled_from(range(len(seeds))), data=st.data())
    def check(seed, data):
        name, original, kw = seeds[seed]
        path = write(workdir, name, data.draw(mutated(original), label="file"))
        m = run_reader(load_motion, path, **kw)
        if m is not None:
            assert_valid_motion(m)

    check()
