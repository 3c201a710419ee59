"""File I/O at the library's edge: atomic writing, and opening inputs with the library's errors.

Every input file the library reads goes through :func:`read_input` or :func:`read_input_text`:
an operating-system or decoding error (a folder, a missing or unreadable file, bytes that are not
UTF-8) becomes a :class:`~bayes_gpdm.errors.MotionFileError` naming the file and what was
expected there, instead of a traceback.

Every file the library writes goes through :func:`atomic_path`: the content is written to a
temporary file in the destination folder, which is renamed over the destination only when the
writer finished without an exception (a rename within one folder is atomic on POSIX). A failed or
interrupted write leaves the destination as it was and removes the temporary file.

>>> import pathlib, tempfile
>>> folder = pathlib.Path(tempfile.mkdtemp())
>>> write_text(folder / "a.txt", "hello")
>>> (folder / "a.txt").read_text()
'hello'
"""

from __future__ import annotations

import contextlib
import os
import secrets
import socket
import time
from collections.abc import Iterator
from pathlib import Path

from .errors import BayesGPDMError, MotionFileError


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it over ``path`` if the block succeeds.

    The temporary file keeps ``path``'s suffix (writers such as matplotlib or NetCDF choose their
    format from it) and starts with a dot. It is created empty, exclusively, with the permissions
    a plain ``open(path, "w")`` gives (``0o666`` less the umask), so the renamed file has them
    too. On an exception it is removed and ``path`` is untouched.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{secrets.token_hex(8)}{path.suffix or '.tmp'}")
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def new_folder(parent: str | os.PathLike, prefix: str) -> Path:
    """Create a new empty folder ``parent/<prefix><random hex>`` and return its path.

    Its permissions are those of a plain ``mkdir`` (``0o777`` less the umask), so that a folder
    renamed into place later is readable as the user's umask says (:func:`tempfile.mkdtemp`
    would give ``0o700``).
    """
    while True:
        path = Path(parent) / f"{prefix}{secrets.token_hex(8)}"
        try:
            os.mkdir(path, 0o777)
        except FileExistsError:
            continue
        return path


#: A lock file younger than this whose owner line cannot be read yet is being written, not stale.
LOCK_GRACE_S = 10.0


@contextlib.contextmanager
def hold_lock(path: str | os.PathLike, what: str) -> Iterator[None]:
    """Hold the lock file ``path`` for the block; ``what`` names the locked thing in errors.

    The lock file is created exclusively and holds ``"<pid> <host>"`` of its owner; it is
    removed when the block ends, whatever happens. A lock left by a process that is gone (the
    PID no longer exists on this host; killed with SIGKILL, say) is stale: it is removed and
    taken. A lock whose owner still runs, or runs on another host (which cannot be checked),
    raises at once.

    Raises:
        BayesGPDMError: ``what`` is locked by another run; the message names its PID and host
            and the lock file.
    """
    path = Path(path)
    mine = _take_lock(path, what)
    try:
        yield
    finally:
        if _lock_owner(path) == mine:
            path.unlink(missing_ok=True)


def _take_lock(path: Path, what: str) -> tuple[int, str]:
    mine = (os.getpid(), socket.gethostname())
    for _ in range(10):
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            pass
        except OSError as e:
            raise BayesGPDMError(
                f"{what}: cannot create the lock file {path}: {e.strerror}"
            ) from None
        else:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(f"{mine[0]} {mine[1]}\n")
            return mine
        owner = _lock_owner(path)
        if owner is None:  # unreadable: gone meanwhile, being written, or garbage
            try:
                age = time.time() - path.stat().st_mtime
            except FileNotFoundError:
                continue
            if age < LOCK_GRACE_S:
                raise BayesGPDMError(f"{what}: locked by another run that is starting ({path})")
        elif _alive(*owner):
            raise BayesGPDMError(
                f"{what}: in use by another run (PID {owner[0]} on {owner[1]}); wait for it to "
                f"end or stop it (if it is gone, remove the lock file {path})"
            )
        _remove_stale_lock(path, owner)
    raise BayesGPDMError(f"{what}: could not take the lock file {path}")


def _lock_owner(path: Path) -> tuple[int, str] | None:
    """``(pid, host)`` written in a lock file, or None if it is missing or not such a line."""
    try:
        pid, host = path.read_text(encoding="utf-8").split()
        return int(pid), host
    except (OSError, ValueError, UnicodeDecodeError):
        return None


def _alive(pid: int, host: str) -> bool:
    """Whether process ``pid`` may still run (True for another host: it cannot be checked)."""
    if host != socket.gethostname():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by another user
        return True
    except (OverflowError, ValueError):  # not a PID at all
        return False
    return not _zombie(pid)


def _zombie(pid: int) -> bool:
    """Whether ``pid`` has exited and waits for its parent to reap it (Linux ``/proc``; a
    killed Dask worker is one until its nanny notices): it holds nothing any more.
    """
    try:
        stat = Path(f"/proc/{pid}/stat").read_text(encoding="ascii", errors="replace")
    except OSError:
        return False
    return stat.rpartition(")")[2].split()[:1] == ["Z"]


def _remove_stale_lock(path: Path, owner: tuple[int, str] | None) -> None:
    """Remove a stale lock, unless another run replaced it since ``owner`` was read."""
    aside = path.with_name(f"{path.name}.stale-{secrets.token_hex(8)}")
    try:
        os.rename(path, aside)
    except FileNotFoundError:
        return
    if _lock_owner(aside) != owner:  # a fresh lock taken meanwhile: put it back
        with contextlib.suppress(FileExistsError):
            os.link(aside, path)
    aside.unlink(missing_ok=True)


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8, newline line ends on every platform) to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8", newline="\n")


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def read_input(path: str | os.PathLike, what: str) -> bytes:
    """The bytes of the input file ``path``, which should hold ``what`` (e.g. ``"a BVH motion"``).

    Raises:
        MotionFileError: ``path`` is missing, a folder, not readable or otherwise cannot be
            read; the message names the file, the reason and ``what``.

    """
    try:
        with open(path, "rb") as f:
            return f.read()
    except FileNotFoundError:
        raise MotionFileError(path, f"no such file (expected {what})") from None
    except IsADirectoryError:
        raise MotionFileError(path, f"is a folder, expected a file: {what}") from None
    except PermissionError:
        raise MotionFileError(path, f"permission denied (expected {what}, readable)") from None
    except OSError as e:
        raise MotionFileError(path, f"cannot read it ({e.strerror}); expected {what}") from None


def read_input_text(path: str | os.PathLike, what: str) -> str:
    """The text of the UTF-8 input file ``path`` (a leading byte-order mark dropped).

    Raises:
        MotionFileError: as :func:`read_input`, and for bytes that are not UTF-8 (the message
            names the line and the byte).

    """
    data = read_input(path, what)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        bad = data[e.start]
        raise MotionFileError(
            path,
            f"not UTF-8 text (byte 0x{bad:02x}); expected {what} in UTF-8",
            line=data.count(b"\n", 0, e.start) + 1,
        ) from None


__all__ = [
    "LOCK_GRACE_S",
    "atomic_path",
    "hold_lock",
    "new_folder",
    "read_input",
    "read_input_text",
    "write_bytes",
    "write_text",
]
