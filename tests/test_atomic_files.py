"""quadanalysis.atomic_files: a file is replaced whole or left as it was, with no temporary
file left behind either way."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadanalysis.atomic_files import write_atomically, write_bytes_atomically


@settings(max_examples=25, deadline=None)
@given(data=st.binary(max_size=4096), sync=st.booleans())
def test_the_file_holds_exactly_what_was_written_and_nothing_else_is_left(tmp_path_factory, data,
                                                                          sync):  # fmt: skip
    directory = tmp_path_factory.mktemp("atomic")
    path = directory / "out.bin"
    path.write_bytes(b"previous")
    write_atomically(path, lambda stream: stream.write(data), sync=sync)
    assert path.read_bytes() == data
    assert sorted(p.name for p in directory.iterdir()) == ["out.bin"]


def test_a_failing_write_leaves_the_previous_file_and_no_temporary(tmp_path):
    path = tmp_path / "out.txt"
    path.write_bytes(b"previous")

    def half_then_fail(stream):
        stream.write(b"half of it")
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError, match="interrupted"):
        write_atomically(path, half_then_fail)
    assert path.read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


def test_the_parent_is_made_only_when_asked(tmp_path):
    path = tmp_path / "a" / "b" / "out.bin"
    with pytest.raises(FileNotFoundError):
        write_bytes_atomically(path, b"x")
    write_bytes_atomically(path, b"x", make_parent=True)
    assert path.read_bytes() == b"x"
