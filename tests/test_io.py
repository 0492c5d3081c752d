import os
import stat

from ltrrie.core.io import atomic_write_bytes, atomic_write_text, iter_jsonl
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


def test_atomic_write_bytes_returns_the_written_files_stat(tmp_path):
    """The stat it returns (fstat before the rename) is the file's as os.stat sees it after: the view memory's
    stamp needs no second stat. A missing folder is made."""
    target = tmp_path / "new" / "deeper" / "f.png"
    st = atomic_write_bytes(target, b"x" * 5000, sync=False)
    now = os.stat(target)
    assert (st.st_size, st.st_mtime_ns, st.st_ino) == (now.st_size, now.st_mtime_ns, now.st_ino) == (
        5000, now.st_mtime_ns, now.st_ino)
    assert target.read_bytes() == b"x" * 5000
    assert [p.name for p in target.parent.iterdir()] == ["f.png"]  # no temporary file left


def test_atomic_write_bytes_passes_over_a_stale_temporary_file(tmp_path):
    """A run stopped between writing its temporary file and renaming it leaves it behind; one of the same name (the
    same pid and thread, later) is not overwritten: the write takes another name."""
    import threading

    stale = tmp_path / f".f.bin.{os.getpid()}-{threading.get_ident()}.tmp"
    stale.write_bytes(b"stale")
    atomic_write_bytes(tmp_path / "f.bin", b"new")
    assert (tmp_path / "f.bin").read_bytes() == b"new" and stale.read_bytes() == b"stale"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["f.bin", stale.name])


def test_atomic_write_bytes_that_fails_leaves_no_temporary_file(tmp_path, monkeypatch):
    import ltrrie.core.io as io

    def broken(fd, data):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(io.os, "write", broken)
    with pytest.raises(OSError, match="Input/output"):
        atomic_write_bytes(tmp_path / "f.bin", b"data")
    monkeypatch.undo()
    assert list(tmp_path.iterdir()) == []


def test_atomic_write_bytes_under_a_file_names_the_file_in_the_way(tmp_path):
    """A file where the folder should be: the error is mkdir's, naming the folder (not the temporary's path)."""
    (tmp_path / "file").write_text("x")
    with pytest.raises(FileExistsError) as e:
        atomic_write_bytes(tmp_path / "file" / "f.bin", b"data")
    assert e.value.filename == str(tmp_path / "file")
    with pytest.raises(NotADirectoryError) as e:
        atomic_write_bytes(tmp_path / "file" / "sub" / "f.bin", b"data")
    assert e.value.filename == str(tmp_path / "file" / "sub")


def test_jsonl_records_parsed_in_one_step_equal_the_two_step_parse(tmp_path):
    """iter_jsonl parses a model's lines with pydantic's JSON parser: the records are those of json.loads then
    model_validate (aliases, nulls, exponents, non-ASCII, NaN), and a bad line keeps the error it had."""
    import json

    from ltrrie.core.io import write_jsonl
    from ltrrie.core.records import Detection, View

    dets = [Detection(view_id=f"v{i}_c", env_id="e", class_="mug" if i % 2 else "ménage", role="target",
                      bbox=[0.5, 1e-05, 3.25e16, 4.0], score=1.0 - i * 1e-7, instance_id=i, visible_fraction=None,
                      truncated=bool(i % 2), detector="sémantique", area_px=i) for i in range(6)]
    p = tmp_path / "d.jsonl"
    write_jsonl(p, dets)
    lines = p.read_text(encoding="utf-8").splitlines()
    lines.append(lines[0].replace('"score":1.0', '"score":NaN'))  # json.loads reads NaN; the records keep it
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    got = list(iter_jsonl(p, Detection))
    want = [Detection.model_validate(json.loads(line)) for line in lines]
    assert [g.model_dump() for g in got[:-1]] == [w.model_dump() for w in want[:-1]] == [d.model_dump() for d in dets]
    assert got[-1].score != got[-1].score and want[-1].score != want[-1].score  # NaN both ways
    assert all(type(g) is Detection for g in got)
    bad = tmp_path / "bad.jsonl"
    for text, line, msg in ((lines[0] + "\n" + lines[0].replace('"score":1.0', '"score":"high"') + "\n", 2,
                             "not a valid Detection"), (lines[0] + "\n{bad\n", 2, "not valid JSON"),
                            ('{"view_id": "v"}\n', 1, "not a valid View")):
        bad.write_text(text, encoding="utf-8")
        with pytest.raises(InputError) as e:
            list(iter_jsonl(bad, View if "View" in msg else Detection))
        assert str(e.value).startswith(f"{bad}:{line}:") and msg in str(e.value)
