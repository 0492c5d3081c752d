import os
import stat

from ltrrie.core.io import atomic_write_text, iter_jsonl
from ltrrie.core.errors import InputError
import pytest


def test_atomic_write_gives_normal_file_mode(tmp_path):
    p = tmp_path / "a.txt"
    atomic_write_text(p, "x")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask
    assert not [q for q in tmp_path.iterdir() if q.name.endswith(".tmp")]


def test_jsonl_error_names_file_and_line(tmp_path):
    p = tmp_path / "x.jsonl"
    p.write_text('{"a": 1}\n\n{bad\n')
    with pytest.raises(InputError) as e:
        list(iter_jsonl(p))
    assert str(e.value).startswith(f"{p}:3:")


def test_unsynced_writes_are_synced_together(tmp_path, monkeypatch):
    """sync=False writes skip the per-file fsync; sync_files makes them durable with one syncfs on Linux, and
    with an fsync of every file and folder where there is no syncfs. (Durability across a power cut cannot be
    observed here: the test checks which system calls are made.)"""
    from ltrrie.core import io

    calls = {"fsync": 0, "syncfs": 0}
    real_fsync = os.fsync

    def counting_fsync(fd):
        calls["fsync"] += 1
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", counting_fsync)
    paths = [tmp_path / "a" / f"{k}.bin" for k in range(5)]
    for p in paths:
        io.atomic_write_bytes(p, b"x" * 10, sync=False)
    assert calls["fsync"] == 0 and all(p.read_bytes() == b"x" * 10 for p in paths)
    io.atomic_write_bytes(tmp_path / "b.bin", b"y")  # the default still fsyncs
    assert calls["fsync"] == 1
    real_syncfs = io._syncfs

    def counting_syncfs(fd):
        calls["syncfs"] += 1
        return real_syncfs(fd)

    monkeypatch.setattr(io, "_syncfs", counting_syncfs)
    io.sync_files(tmp_path, paths)
    assert calls == {"fsync": 1, "syncfs": 1}  # Linux: one syncfs, no fsync
    monkeypatch.setattr(io, "_syncfs", lambda fd: False)  # a system without syncfs
    io.sync_files(tmp_path, paths)
    assert calls["fsync"] == 1 + len(paths) + 1  # each file and the one folder holding them
    io.sync_files(tmp_path, [])  # nothing written: nothing to do
    monkeypatch.setattr(io, "_syncfs", counting_syncfs)
    other = tmp_path / "b" / "c.bin"
    io.atomic_write_bytes(other, b"z", sync=False)
    before = calls["syncfs"]
    io.sync_files(tmp_path, paths + [other])  # two folders on one filesystem: still one syncfs
    assert calls["syncfs"] == before + 1


def test_sync_files_names_a_missing_folder(tmp_path):
    from ltrrie.core.disk import DiskFull
    from ltrrie.core.io import sync_files

    with pytest.raises(OSError) as e:
        sync_files(tmp_path / "gone", [tmp_path / "gone" / "a.bin"])
    assert not isinstance(e.value, DiskFull) and "gone" in str(e.value)
