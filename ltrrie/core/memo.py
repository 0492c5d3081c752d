"""A process-local memory of what was just written or read from files, valid while those files are unchanged.

When the stages of an environment run in one worker, a later stage asks for what an earlier one has just made
(the view codec's depth and id arrays, the scene's meshes): :class:`FileMemo` hands it back from memory instead of
decoding it again, but only while every file it came from still has the (path, size, mtime_ns, inode) it had when
the value was stored; otherwise the caller reads the files as before. The files stay the contract: a stage run on
its own, in another process or after the files changed, reads them. Bounded in bytes and in entries (least
recently used out first); thread-safe (the renderer's writer threads store into it).
"""
from __future__ import annotations

import os
import threading
from collections import OrderedDict
from typing import Any, Hashable, Iterable, Optional

Stamp = tuple  # ((path, size, mtime_ns, inode), ...)


def file_stamp(paths: Iterable) -> Optional[Stamp]:
    """What identifies the files' current contents; None when one of them is missing."""
    out = []
    for p in paths:
        try:
            st = os.stat(p)
        except OSError:
            return None
        out.append(stamp_of(p, st)[0])
    return tuple(out)


def stamp_of(path, st: os.stat_result) -> Stamp:
    """The stamp of one file from its stat (a writer's ``fstat`` of the file it has just written and renamed into
    place: the same size, mtime and inode as ``os.stat`` of the path then)."""
    return ((os.fspath(path), st.st_size, st.st_mtime_ns, st.st_ino),)


class FileMemo:
    def __init__(self, max_bytes: Optional[int] = None, max_entries: Optional[int] = None):
        self.max_bytes = max_bytes
        self.max_entries = max_entries
        self._items: OrderedDict = OrderedDict()  # key -> (stamp, value, nbytes)
        self._bytes = 0
        self._lock = threading.Lock()
        self.hits = self.misses = 0

    def put(self, key: Hashable, paths: Iterable, value: Any, nbytes: int = 0, stamp: Optional[Stamp] = None) -> None:
        """Remember ``value`` for ``key`` as made from ``paths`` (as they are now, or as ``stamp`` says they are);
        too large a value is not kept."""
        stamp = file_stamp(paths) if stamp is None else stamp
        if stamp is None or (self.max_bytes is not None and nbytes > self.max_bytes):
            self.forget(key)
            return
        with self._lock:
            self._drop(key)
            self._items[key] = (stamp, value, nbytes)
            self._bytes += nbytes
            while self._items and ((self.max_bytes is not None and self._bytes > self.max_bytes)
                                   or (self.max_entries is not None and len(self._items) > self.max_entries)):
                self._drop(next(iter(self._items)))

    def get(self, key: Hashable, paths: Iterable) -> Any:
        """The value remembered for ``key`` when ``paths`` are still the files it was made from, else None."""
        with self._lock:
            item = self._items.get(key)
        if item is not None and file_stamp(paths) == item[0]:
            with self._lock:
                if key in self._items:
                    self._items.move_to_end(key)
                self.hits += 1
            return item[1]
        with self._lock:
            self.misses += 1
            if item is not None and self._items.get(key) is item:  # stale: the files changed since
                self._drop(key)
        return None

    def forget(self, key: Hashable) -> None:
        with self._lock:
            self._drop(key)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self._bytes = 0

    @property
    def nbytes(self) -> int:
        return self._bytes

    def __len__(self) -> int:
        return len(self._items)

    def _drop(self, key: Hashable) -> None:
        item = self._items.pop(key, None)
        if item is not None:
            self._bytes -= item[2]
