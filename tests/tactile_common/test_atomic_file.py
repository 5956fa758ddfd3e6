"""write_atomically: whole new file or the old one, with the usual file mode."""

import os

import pytest
from tactile_common.atomic_file import write_atomically


def test_text_and_bytes_are_written_whole(tmp_path):
    path = tmp_path / 'out.json'
    write_atomically(path, '{"a": 1}')
    assert path.read_text() == '{"a": 1}'
    write_atomically(path, b'\x00\x01')
    assert path.read_bytes() == b'\x00\x01'
    assert os.listdir(tmp_path) == ['out.json']  # no temporary left behind


def test_mode_follows_the_umask_not_mkstemp(tmp_path):
    old = os.umask(0o022)
    try:
        write_atomically(tmp_path / 'f', 'x')
    finally:
        os.umask(old)
    assert (tmp_path / 'f').stat().st_mode & 0o777 == 0o644


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / 'keep.txt'
    path.write_text('old')
    with pytest.raises(TypeError):
        write_atomically(path, 12345)  # not bytes or str: fails mid-write
    assert path.read_text() == 'old'
    assert os.listdir(tmp_path) == ['keep.txt']
