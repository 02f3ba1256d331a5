import os

import pytest

from exanav.maps.atomic import atomic_write_bytes, atomic_write_text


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

    from exanav.maps.atomic import atomic_write_bytes

    old = os.umask(0o022)
    try:
        path = atomic_write_bytes(tmp_path / "map.lmap", b"x")
        assert stat.S_IMODE(path.stat().st_mode) == 0o644
        path.chmod(0o600)
        atomic_write_bytes(path, b"y")
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
    finally:
        os.umask(old)


def test_a_target_that_is_not_a_regular_file_is_never_replaced(tmp_path):
    """Renaming over a device, a directory or a pipe would replace it (/dev/null as root)."""
    folder = tmp_path / "folder"
    folder.mkdir()
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    dangling = tmp_path / "link"
    dangling.symlink_to(tmp_path / "nowhere")
    for target in (folder, fifo, dangling):
        with pytest.raises(OSError, match="not a regular file"):
            atomic_write_bytes(target, b"x")
    assert folder.is_dir() and fifo.exists() and dangling.is_symlink()
    assert not list(tmp_path.glob(".*.tmp"))
    real = tmp_path / "real"
    real.write_bytes(b"old")
    (tmp_path / "to-real").symlink_to(real)
    atomic_write_bytes(tmp_path / "to-real", b"new")  # a link to a file is still a file
    assert (tmp_path / "to-real").read_bytes() == b"new"
