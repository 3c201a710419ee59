"""The report's output folder without a fit: one run per folder (a PID lock file), the leftovers of
killed runs removed, nothing created outside the folder kept after a failure, the umask obeyed.

The CLI cases fail inside the fit at once (a clip too short to fit), so they show what happens
before the fit and after a failure without running one.
"""

import os
import socket
import subprocess
import time

import pytest

from bayes_gpdm.cli import main
from bayes_gpdm.errors import BayesGPDMError
from bayes_gpdm.files import LOCK_GRACE_S, hold_lock
from bayes_gpdm.motion.bvh import write_bvh
from bayes_gpdm.report.build import staged_output

HOST = socket.gethostname()


@pytest.fixture
def sleeper():
    """A live process that is not this one."""
    proc = subprocess.Popen(["sleep", "120"])
    yield proc
    proc.kill()
    proc.wait()


def gone_pid() -> int:
    """The PID of a process that has exited and been reaped."""
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


@pytest.fixture(scope="module")
def short_clip(tmp_path_factory, walk):
    """A 5-frame BVH: ``report`` fails on it in the fit, at once ("too short to fit")."""
    path = tmp_path_factory.mktemp("clips") / "short.bvh"
    write_bvh(walk.slice(0, 5), path)
    return str(path)


def report_error(capsys, clip, out) -> str:
    assert main(["report", clip, "--out", str(out), "--quick", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and len(err.splitlines()) == 1, err
    return err


# --- the lock ----------------------------------------------------------------------------------


def test_a_live_owner_refuses_at_once(tmp_path, sleeper):
    lock = tmp_path / ".out.lock"
    lock.write_text(f"{sleeper.pid} {HOST}\n")
    with pytest.raises(BayesGPDMError, match=rf"in use by another run \(PID {sleeper.pid} on"):
        with staged_output(tmp_path / "out", "k"):
            raise AssertionError("the block must not run")
    assert lock.read_text() == f"{sleeper.pid} {HOST}\n"  # the other run's lock is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.lock"]


def test_a_second_report_on_a_locked_folder_fails_before_the_fit(
    tmp_path, sleeper, short_clip, capsys
):
    (tmp_path / ".out.lock").write_text(f"{sleeper.pid} {HOST}\n")
    err = report_error(capsys, short_clip, tmp_path / "out")
    assert f"PID {sleeper.pid}" in err and "too short" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.lock"]


def test_a_stale_lock_is_taken_over(tmp_path, short_clip, capsys):
    lock = tmp_path / ".out.lock"
    lock.write_text(f"{gone_pid()} {HOST}\n")
    err = report_error(capsys, short_clip, tmp_path / "out")
    assert "too short" in err  # it got past the lock, to the fit
    assert list(tmp_path.iterdir()) == []  # and released it


def test_the_lock_is_held_during_the_block_and_released_after(tmp_path):
    lock = tmp_path / ".out.lock"
    with hold_lock(lock, "--out out"):
        assert lock.read_text() == f"{os.getpid()} {HOST}\n"
        with pytest.raises(BayesGPDMError, match=f"PID {os.getpid()}"):
            with hold_lock(lock, "--out out"):
                pass
        assert lock.exists()
    assert not lock.exists()


def test_an_unreadable_lock_is_fresh_then_stale(tmp_path):
    lock = tmp_path / ".out.lock"
    lock.write_text("")  # being written by a run that is starting
    with pytest.raises(BayesGPDMError, match="starting"):
        with hold_lock(lock, "--out out"):
            pass
    old = time.time() - 2 * LOCK_GRACE_S
    os.utime(lock, (old, old))
    with hold_lock(lock, "--out out"):
        assert lock.read_text() == f"{os.getpid()} {HOST}\n"


def test_a_lock_from_another_host_is_not_taken(tmp_path):
    lock = tmp_path / ".out.lock"
    lock.write_text(f"{gone_pid()} another-host.invalid\n")
    with pytest.raises(BayesGPDMError, match="another-host.invalid"):
        with hold_lock(lock, "--out out"):
            pass


# --- leftovers ---------------------------------------------------------------------------------


def test_a_success_removes_what_killed_runs_left_and_follows_the_umask(tmp_path):
    (tmp_path / ".out.tmp-0123").mkdir()  # SIGKILL before anything was written
    (tmp_path / ".out.tmp-4567").mkdir()
    (tmp_path / ".out.tmp-4567" / "labels.csv").write_text("frame,state\n")
    (tmp_path / ".out.old-89ab").mkdir()
    (tmp_path / ".other.tmp-cdef").mkdir()  # another output's: not ours to remove
    old = os.umask(0o022)
    try:
        with staged_output(tmp_path / "out", "k") as (tmp, work):
            assert work.is_dir() and tmp.is_dir() and not any(tmp.iterdir())
            (tmp / "index.html").write_text("<html></html>")
    finally:
        os.umask(old)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".other.tmp-cdef", "out"]
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["index.html"]
    assert (tmp_path / "out").stat().st_mode & 0o777 == 0o755


def test_a_failure_removes_the_parent_folders_it_created(tmp_path):
    with pytest.raises(RuntimeError, match="fit failed"):
        with staged_output(tmp_path / "a" / "b" / "out", "k"):
            raise RuntimeError("fit failed")
    assert list(tmp_path.iterdir()) == []


def test_a_failure_keeps_chains_to_resume_from_and_their_folders(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with staged_output(tmp_path / "a" / "out", "k") as (_, work):
            (work / "chains.h5").write_bytes(b"chains")
            raise KeyboardInterrupt
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == [".out.work-k"]


def test_a_failed_report_leaves_no_folder_it_created(tmp_path, short_clip, capsys):
    err = report_error(capsys, short_clip, tmp_path / "new" / "deeper" / "out")
    assert "too short" in err
    assert list(tmp_path.iterdir()) == []


def test_out_below_a_file_is_an_error(tmp_path, short_clip, capsys):
    (tmp_path / "file").write_text("x")
    err = report_error(capsys, short_clip, tmp_path / "file" / "out")
    assert "not a folder" in err or "cannot create" in err
    assert [p.name for p in tmp_path.iterdir()] == ["file"]
