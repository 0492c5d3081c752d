"""Small file helpers shared by every stage: atomic writes and JSONL reading with file:line errors."""
from __future__ import annotations

import json
import os
import shutil
import threading
import uuid
from pathlib import Path
from typing import Iterable, Iterator, Optional, TypeVar

from pydantic import BaseModel, ValidationError

from ltrrie.core.disk import as_disk_full
from ltrrie.core.errors import InputError
from ltrrie.core.options import format_errors

T = TypeVar("T", bound=BaseModel)


def _read_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


def default_file_mode() -> int:
    """The mode open() gives a new file under the process's umask."""
    return 0o666 & ~_UMASK


def atomic_write_bytes(path, data: bytes, sync: bool = True) -> os.stat_result:
    """Write to a temporary file in the same folder, fsync, then rename over ``path``; a full disk is a
    :class:`~ltrrie.core.disk.DiskFull` naming the folder and its free space. ``sync=False``: no fsync here, for a
    writer of many files that makes them durable together with :func:`sync_files` before it records them as
    written (the render stage: its views.jsonl). Returns the file's stat as written (``fstat`` before the rename,
    which keeps its size, mtime and inode). The temporary file is made with ``O_EXCL`` under a name of this
    process and thread (another random name where one exists), with the mode ``open()`` would give; its folder is
    made only when it is missing: a view's three files cost no more system calls than they need."""
    path = Path(path)
    folder = path.parent
    try:
        fd, tmp = _temp_file(folder, path.name)
    except (FileNotFoundError, NotADirectoryError):  # no folder yet, or a file in its place: mkdir says which
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = _temp_file(folder, path.name)
    try:
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            if sync:
                os.fsync(fd)
            st = os.fstat(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
        return st
    except BaseException as e:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        full = as_disk_full(e, folder)  # a write into an open file names no file: name the folder
        if full is not None and full is not e:
            raise full from e
        raise


_TEMP_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)


def _temp_file(folder: Path, name: str) -> tuple[int, str]:
    """(fd, path) of a new empty file beside ``folder / name``: ``.<name>.<pid>-<thread>.tmp``, or a random name
    after it where that exists (a run before this one was stopped between the two steps)."""
    tmp = f"{folder}{os.sep}.{name}.{os.getpid()}-{threading.get_ident()}.tmp"
    for _ in range(100):
        try:
            return os.open(tmp, _TEMP_FLAGS, 0o666), tmp
        except FileExistsError:
            tmp = f"{folder}{os.sep}.{name}.{uuid.uuid4().hex[:12]}.tmp"
    raise FileExistsError(tmp)  # pragma: no cover - 100 random names taken


def sync_files(folder, paths: Iterable) -> None:
    """Make files written with ``atomic_write_bytes(..., sync=False)`` durable, with their names: on Linux one
    ``syncfs`` per filesystem holding them (one journal commit for all of them instead of one fsync each, about
    1 ms of CPU a view less at the render stage), elsewhere an fsync of each file and of each folder holding one.
    A write error the kernel kept for a file (a full disk found at writeback) is raised here, as fsync raises it;
    ``folder`` is the one named then."""
    folder = Path(folder)
    paths = [Path(p) for p in paths]
    if not paths:
        return
    parents = sorted({p.parent for p in paths})
    try:
        filesystems = {os.stat(d).st_dev: d for d in parents}  # a folder may be a link to another disk
        for d in filesystems.values():
            fd = os.open(d, os.O_RDONLY)
            try:
                if not _syncfs(fd):
                    break
            finally:
                os.close(fd)
        else:
            return
        for p in paths + parents:
            fd = os.open(p, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
    except OSError as e:
        raise as_disk_full(e, folder) or e


def _syncfs(fd: int) -> bool:
    """syncfs(2) of the filesystem holding ``fd``; False where there is none (not Linux, no libc symbol). Its
    errors (EIO, ENOSPC: data the kernel could not write back) are raised as OSError."""
    import ctypes

    try:
        syncfs = ctypes.CDLL(None, use_errno=True).syncfs
    except (OSError, AttributeError, TypeError):  # pragma: no cover - not Linux (Windows: no CDLL(None))
        return False
    if syncfs(fd) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))
    return True


RENAME_EXCHANGE = 2  # linux/fs.h


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step (Linux renameat2 RENAME_EXCHANGE); False where the system or the filesystem
    cannot (then the caller renames twice)."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd = -100
    return fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), RENAME_EXCHANGE) == 0


def replace_dir(tmp, final, park=None) -> Path:
    """Put the finished folder ``tmp`` at ``final``. An existing ``final`` is swapped with ``tmp`` in one step where
    the system can (Linux), so a reader (or a process killed at any instant) sees the old complete folder or the new
    complete one, never none and never a half-written one; the old one is then removed. Elsewhere the old folder is
    renamed aside first (into ``park``, default beside it) and :func:`restore_parked` puts it back if a kill came
    between the two renames."""
    tmp, final = Path(tmp), Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    if final.exists() and _exchange(tmp, final):
        shutil.rmtree(tmp, ignore_errors=True)
        return final
    old = None
    if final.exists():
        old = Path(park or final.parent) / f".{final.name}.old-{uuid.uuid4().hex[:8]}"
        os.replace(final, old)
    os.replace(tmp, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return final


def restore_parked(final, park=None) -> bool:
    """Where ``final`` is missing but a folder :func:`replace_dir` parked for it is there (a kill between its two
    renames), rename it back; True if one was restored. Other parked copies of ``final`` are removed."""
    final = Path(final)
    parked = sorted(Path(park or final.parent).glob(f".{final.name}.old-*"), key=lambda p: p.stat().st_mtime)
    restored = False
    if parked and not final.exists():
        os.replace(parked.pop(), final)
        restored = True
    for p in parked:
        shutil.rmtree(p, ignore_errors=True)
    return restored


def link_tree(src, dst, skip=frozenset()) -> None:
    """``dst`` = the files of ``src`` as hard links (copies where a link is not possible), less the paths in
    ``skip`` (relative to ``src``, as posix text). Whoever then changes a file there must replace it (write a new
    file, rename it over) and never write into it, so ``src``'s files stay as they were."""
    src, dst = Path(src), Path(dst)
    for root, dirs, files in os.walk(src):
        rel = Path(root).relative_to(src)
        (dst / rel).mkdir(parents=True, exist_ok=True)
        for f in files:
            if (rel / f).as_posix() in skip:
                continue
            try:
                os.link(Path(root) / f, dst / rel / f)
            except OSError:
                shutil.copy2(Path(root) / f, dst / rel / f)


def atomic_write_text(path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def write_json(path, obj, indent: int = 2) -> None:
    atomic_write_text(path, json.dumps(obj, indent=indent, ensure_ascii=False) + "\n")


def _to_dict(r) -> dict:
    if isinstance(r, BaseModel):
        return r.model_dump(mode="json", by_alias=True)
    return r


def write_jsonl(path, records: Iterable) -> int:
    """Atomically write records (pydantic models or dicts) one JSON object per line; returns the count."""
    lines = [json.dumps(_to_dict(r), ensure_ascii=False, separators=(",", ":")) for r in records]
    atomic_write_text(path, "".join(line + "\n" for line in lines))
    return len(lines)


def json_error(e: json.JSONDecodeError, what: str = "file") -> str:
    """``not valid JSON (Expecting value at column 7)``: the parser's message with where on the line it stopped
    (``what``: "line" for a line of a JSONL file)."""
    if e.pos >= len(e.doc.rstrip()):
        return f"not valid JSON ({e.msg} at the end of the {what}: cut off?)"
    return f"not valid JSON ({e.msg} at column {e.colno})"


def read_yaml(path, what: str = "file"):
    """The YAML (or JSON) document of ``path``; a missing file or a syntax error is an InputError naming the file
    (and the line)."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise InputError(path, f"{what} not found" if not path.exists() else f"{what} is a folder, not a file")
    try:
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise InputError(path, f"not valid YAML ({problem})", None if mark is None else mark.line + 1) from None
    except UnicodeDecodeError:
        raise InputError(path, "not UTF-8 text") from None


def iter_jsonl_numbered(path, model: Optional[type[T]] = None) -> Iterator[tuple[int, object]]:
    """Yield (line number, record) of a JSONL file (blank lines skipped, numbers still counted); a bad line raises
    InputError naming file and line."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "file not found")
    # a pydantic model parses each line in one call (1.2-3x faster than json.loads and then validating the dict,
    # the same records); a line it refuses goes the two-step way, which gives the error as it always has
    direct = model.model_validate_json if isinstance(model, type) and issubclass(model, BaseModel) else None
    with open(path, encoding="utf-8") as f:
        for lineno, line in enumerate(f, 1):
            if not line.strip():
                continue
            if direct is not None:
                try:
                    yield lineno, direct(line)
                    continue
                except ValidationError:
                    pass
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as e:
                raise InputError(path, json_error(e, "line"), lineno) from None
            if model is not None:
                try:
                    obj = model.model_validate(obj)
                except ValidationError as e:
                    raise InputError(path, f"not a valid {model.__name__}: {format_errors(e, limit=1)}",
                                     lineno) from None
            yield lineno, obj


def iter_jsonl(path, model: Optional[type[T]] = None) -> Iterator:
    """Yield the records of a JSONL file; a bad line raises InputError naming file and line."""
    for _, obj in iter_jsonl_numbered(path, model):
        yield obj


def read_jsonl(path, model: Optional[type[T]] = None) -> list:
    return list(iter_jsonl(path, model))


def read_json(path, model: Optional[type[T]] = None):
    path = Path(path)
    if not path.exists():
        raise InputError(path, "file not found")
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise InputError(path, json_error(e), e.lineno) from None
    if model is not None:
        try:
            obj = model.model_validate(obj)
        except ValidationError as e:
            raise InputError(path, f"not a valid {model.__name__}: {format_errors(e, limit=1)}") from None
    return obj
