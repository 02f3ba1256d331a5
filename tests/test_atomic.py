import os

import pytest

from maps.atomic import atomic_write_bytes, atomic_write_text


def test_writes_and_creates_parents(tmp_path):
    target = tmp_path / "a" / "b" / "map.txt"
    atomic_write_text(target, "hello")
    assert target.read_text() == "hello"
    assert os.listdir(target.parent) == ["map.txt"]


def test_replaces_existing_file(tmp_path):
    target = tmp_path / "map.bin"
    atomic_write_bytes(target, b"old")
    atomic_write_bytes(target, b"new contents")
    assert target.read_bytes() == b"new contents"


def test_failure_leaves_old_file_and_no_temporaries(tmp_path, monkeypatch):
    target = tmp_path / "map.bin"
    atomic_write_bytes(target, b"precious")

    def broken_replace(src, dst):
        raise OSError("disk on fire")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk on fire"):
        atomic_write_bytes(target, b"half")
    assert target.read_bytes() == b"precious"
    assert sorted(os.listdir(tmp_path)) == ["map.bin"]


def test_new_files_get_the_umask_mode_and_rewrites_keep_theirs(tmp_path):
    import os
    import stat

    from maps.atomic import atomic_write_bytes

    old = os.umask(0o022)
    try:
        path = atomic_write_bytes(tmp_path / "map.lmap", b"x")
        assert stat.S_IMODE(path.stat().st_mode) == 0o644
        path.chmod(0o600)
        atomic_write_bytes(path, b"y")
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
    finally:
        os.umask(old)
