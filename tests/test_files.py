"""The one atomic writer: a file appears complete or not at all, and no temporary file stays."""

import os

import pytest

from bayes_gpdm.files import atomic_path, new_folder, write_bytes, write_text


def test_write_text_and_bytes_create_and_replace(tmp_path):
    path = tmp_path / "a.txt"
    write_text(path, "one\n")
    write_text(path, "two\nlines é\n")  # replacing an existing file
    assert path.read_bytes() == "two\nlines é\n".encode()
    write_bytes(tmp_path / "b.bin", b"\x00\x01\r\n")
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01\r\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.bin"]


def test_write_text_writes_newline_line_ends(tmp_path):
    write_text(tmp_path / "a.txt", "x\ny\n")
    assert (tmp_path / "a.txt").read_bytes() == b"x\ny\n"


def test_atomic_path_is_a_hidden_sibling_with_the_suffix(tmp_path):
    path = tmp_path / "figure.png"
    with atomic_path(path) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".figure.")
        assert tmp.suffix == ".png" and tmp.exists() and tmp.stat().st_size == 0
        assert not path.exists()  # nothing at the destination before the block ends
        tmp.write_bytes(b"png")
    assert path.read_bytes() == b"png"
    assert not tmp.exists()
    with atomic_path(tmp_path / "noext") as tmp:
        assert tmp.suffix == ".tmp"


def test_an_exception_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "summary.json"
    write_text(path, "old")
    with pytest.raises(RuntimeError, match="writer failed"):
        with atomic_path(path) as tmp:
            tmp.write_text("half")
            raise RuntimeError("writer failed")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def test_a_failed_rename_leaves_no_temporary(tmp_path):
    target = tmp_path / "taken"
    target.mkdir()  # os.replace of a file onto a folder fails
    with pytest.raises(OSError):
        write_text(target, "x")
    assert [p.name for p in tmp_path.iterdir()] == ["taken"]
    assert list(target.iterdir()) == []


def test_permissions_are_those_of_a_plain_open(tmp_path):
    old = os.umask(0o027)
    try:
        write_text(tmp_path / "a.txt", "x")
        with open(tmp_path / "b.txt", "w") as f:
            f.write("x")
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").stat().st_mode == (tmp_path / "b.txt").stat().st_mode
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o640


def test_new_folders_follow_the_umask(tmp_path):
    """Report folders are made by new_folder: readable by others when the umask says so."""
    old = os.umask(0o022)
    try:
        a, b = new_folder(tmp_path, ".out.tmp-"), new_folder(tmp_path, ".out.tmp-")
    finally:
        os.umask(old)
    assert a != b and a.name.startswith(".out.tmp-") and a.is_dir() and not any(a.iterdir())
    assert a.stat().st_mode & 0o777 == 0o755
