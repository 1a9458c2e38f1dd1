"""loganalytics.inputs: what an entry point refuses before it reads (no file, not a regular file, binary text)."""

from __future__ import annotations

import os

import pytest

from loganalytics.errors import InputError
from loganalytics.inputs import MAX_LINE_BYTES, check_input_file, check_text_lines


def test_regular_files_and_owned_directories_pass(tmp_path):
    f = tmp_path / "log.csv"
    f.write_text("a,b\n1,2\n")
    link = tmp_path / "link.csv"
    link.symlink_to(f)
    assert check_input_file(f) == f and check_input_file(link) == link
    assert check_input_file(tmp_path, directory=True) == tmp_path


@pytest.mark.parametrize("kind", ["missing", "directory", "fifo", "device", "socket", "dangling link"])
def test_anything_else_is_refused_without_opening_it(tmp_path, kind):
    import socket

    path = tmp_path / "x"
    if kind == "directory":
        path.mkdir()
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "device":
        path = "/dev/zero"
    elif kind == "socket":
        sock = socket.socket(socket.AF_UNIX)
        sock.bind(str(path))
    elif kind == "dangling link":
        path.symlink_to(tmp_path / "gone")
    expected = {"missing": "no such file", "directory": "is a directory", "fifo": "FIFO", "device": "character device",
                "socket": "socket", "dangling link": "no such file"}[kind]
    with pytest.raises(InputError, match=expected):
        check_input_file(path)


@pytest.mark.parametrize("body,line", [(b"h\n1\n2\x003\n", 3), (b"\x00", 1), (b"h\n" + b"x" * (2 * MAX_LINE_BYTES), 2)])
def test_binary_or_endless_text_is_refused_at_its_line(tmp_path, body, line):
    path = tmp_path / "t.csv"
    path.write_bytes(body)
    with pytest.raises(InputError) as info:
        check_text_lines(path)
    assert info.value.line == line


def test_line_length_bound_is_exact_at_the_block_size(tmp_path):
    """A line just under the bound passes wherever it falls; a line of twice the bound never does."""
    small = 4096
    path = tmp_path / "t.txt"
    for offset in (0, 1, small - 1):
        path.write_bytes(b"a" * offset + b"\n" + b"b" * (small - 1) + b"\n" + b"c\n")
        check_text_lines(path, small)
        path.write_bytes(b"a" * offset + b"\n" + b"b" * (2 * small) + b"\n")
        with pytest.raises(InputError, match="longer than"):
            check_text_lines(path, small)
    path.write_bytes(b"")
    check_text_lines(path, small)  # empty: nothing to refuse here (readers say "empty file")
