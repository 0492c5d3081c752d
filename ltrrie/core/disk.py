"""A full disk, said in one line: which folder could not be written and how much space its disk has left.

:class:`DiskFull` is an ``OSError`` (errno ENOSPC) naming the folder, so whatever handles an OSError still does, and
the CLI prints it as ``<folder>: disk full (144 KB free)``. :func:`full_error` finds a full disk (ENOSPC, or EDQUOT:
a quota) anywhere in an exception's chain, whoever raised it (an atomic write, an image encoder, numpy, Ray).
"""
from __future__ import annotations

import errno
import os
from pathlib import Path
from typing import Optional

FULL = (errno.ENOSPC, errno.EDQUOT)


def free_bytes(path) -> int:
    """The space an unprivileged writer has left on the disk of ``path`` (its nearest existing folder)."""
    p = Path(path)
    while not p.exists() and p != p.parent:
        p = p.parent
    st = os.statvfs(p)
    return st.f_bavail * st.f_frsize


def human(n: float) -> str:
    """Bytes in the unit a person reads: ``0 B``, ``144 KB``, ``12.0 MB``, ``1.2 GB`` (powers of 1024)."""
    n = float(n)
    for unit in ("B", "KB"):
        if abs(n) < 1024:
            return f"{n:.0f} {unit}"
        n /= 1024
    for unit in ("MB", "GB", "TB"):
        if abs(n) < 1024 or unit == "TB":
            return f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError  # pragma: no cover


class DiskFull(OSError):
    """No space left on the disk of ``folder`` (measured when raised unless ``free`` is given); ``advice``: what
    to do, after the free space."""

    def __init__(self, folder, free: Optional[int] = None, advice: str = ""):
        self.folder = str(folder)
        self.free = free_bytes(folder) if free is None else int(free)
        self.advice = advice
        super().__init__(errno.ENOSPC, f"disk full ({human(self.free)} free)" + (f": {advice}" if advice else ""),
                         self.folder)

    def __str__(self) -> str:
        return f"{self.folder}: {self.strerror}"

    def fields(self) -> dict:
        """A failed result's ``error`` and ``disk_full`` (``folder``, ``free_bytes``: what the build reads)."""
        return {"error": str(self), "disk_full": {"folder": self.folder, "free_bytes": self.free}}

    def __reduce__(self):  # picklable as itself (a worker's error crosses processes)
        return DiskFull, (self.folder, self.free, self.advice)


def full_error(exc: Optional[BaseException]) -> Optional[OSError]:
    """The OSError of a full disk in ``exc`` or what caused it (``__cause__``, ``__context__``), else None."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno in FULL:
            return exc
        exc = exc.__cause__ or exc.__context__
    return None


def as_disk_full(exc: BaseException, folder) -> Optional[DiskFull]:
    """``exc`` as a :class:`DiskFull` when a full disk caused it, else None; the folder is the one the error names
    (a file's folder), else ``folder`` (what the failing code was writing into)."""
    e = full_error(exc)
    if e is None:
        return None
    if isinstance(e, DiskFull):
        return e
    where = Path(e.filename) if e.filename else Path(folder)
    if e.filename and not where.is_dir():
        where = where.parent
    return DiskFull(where)
