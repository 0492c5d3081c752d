"""Imported by the local executor's forkserver (``PRELOAD``), so that every worker starts with it done, and by
:func:`ltrrie.run.worker.run_task` (Ray's workers, the inline executor of the stage commands):

- numba's CPU target (its typing and lowering registries, about 0.4 s) set up once, before the workers fork,
  instead of at each worker's first compiled kernel. This starts no compiled code and no thread pool (numba's
  threading layer starts at the first parallel call, in the worker, after its thread settings); the only threads of
  the forkserver stay OpenBLAS's, which are fork-safe.
- numpy's huge pages off for large arrays (``madvise(MADV_HUGEPAGE)``, numpy's default): where the kernel's
  transparent huge pages have ``defrag`` = ``madvise`` (Debian's and Ubuntu's default), a fresh worker's first large
  arrays then wait for the kernel to compact memory. On the large demo home that was 0.3 s of the renderer's set-up
  (its 168 MB texture buffer: 1.9 ms per MB first touched, against 0.37 ms per MB in 4 KiB pages) and about 0.5 s
  of the render stage, with the renderer's views/s unchanged. ``NUMPY_MADVISE_HUGEPAGE=1`` in the environment keeps
  numpy's default.
- Transparent huge pages off for the worker (``prctl(PR_SET_THP_DISABLE)``: inherited by the workers the forkserver
  forks; where tasks run inline, the process running them and its children): Embree asks for huge pages for its
  acceleration structure (``madvise(MADV_HUGEPAGE)``), and a fresh huge page costs far more than the 512 small pages
  it replaces where the machine backs memory lazily (a VM): on the large demo home the scan's build of it took
  0.54-0.65 s with them and 0.42 s without, in fresh processes, with the same ray casts per second after (17.7-18.3
  ms a 640x480 view either way). ``LTRRIE_THP=1`` in the environment keeps the system's setting.
- The serial compiled kernels numba has cached on disk for the ltrrie modules imported so far loaded (module-level
  ones and those compiled at first use, :func:`ltrrie.core.arrays.kernel`; their cached machine code, as each
  kernel's first call would load it; nothing is compiled; the parallel ones are left to their first call, in the
  worker: loading one starts numba's OpenMP pool, after which a fork is refused): a worker's first
  calls of them took about 0.05 s of its stages on the large demo home, in every worker.
- The objects made so far (the imported modules: about 167k of them) frozen out of the garbage collector
  (``gc.freeze``), so each full collection in a worker stops walking them: it cost 60-70 ms, and landed inside
  whichever stage was running (70 ms of one filter stage's 0.18 s). In the forkserver this is also what CPython's
  documentation advises before forking (the children's first collections then leave those pages shared).
"""
from __future__ import annotations

import os
import sys

try:
    from numba.core.registry import cpu_target

    cpu_target.target_context.refresh()
    cpu_target.typing_context.refresh()
except Exception:  # pragma: no cover - an older or newer numba without these: the worker sets them up itself
    pass

if "NUMPY_MADVISE_HUGEPAGE" not in os.environ:
    try:
        import numpy as np

        (getattr(np, "_core", None) or np.core).multiarray._set_madvise_hugepage(False)  # numpy 1.x: np.core
    except (AttributeError, ImportError):  # pragma: no cover - a numpy without the switch
        pass

if os.environ.get("LTRRIE_THP") != "1" and sys.platform.startswith("linux"):
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(41, 1, 0, 0, 0)  # PR_SET_THP_DISABLE (Linux 3.15+)
    except (OSError, AttributeError):  # pragma: no cover - no prctl: the system's setting stays
        pass


def load_cached_kernels(prefix: str = "ltrrie.") -> int:
    """Load, for every serial numba kernel of the imported modules named ``prefix``... (their module-level kernels
    and those compiled at first use, :func:`ltrrie.core.arrays.kernel`), each compiled version its on-disk cache
    holds for this machine and this source (what the kernel's first call with those argument types would load; an
    entry that is stale or for another CPU is passed over, so nothing is compiled). Returns how many were loaded;
    numba without these internals: none."""
    try:
        from numba.core.dispatcher import Dispatcher
    except ImportError:  # pragma: no cover
        return 0
    kernels = []
    for name, module in list(sys.modules.items()):
        if module is None or not name.startswith(prefix):
            continue
        kernels += [obj for obj in list(vars(module).values())
                    if isinstance(obj, Dispatcher) and getattr(obj.py_func, "__module__", None) == name]
    arrays = sys.modules.get("ltrrie.core.arrays")
    if arrays is not None:
        kernels += [k for k in arrays.marked_kernels() if k.py_func.__module__.startswith(prefix)]
    loaded = 0
    for obj in kernels:
        if obj.targetoptions.get("parallel"):  # loading one starts numba's OpenMP pool, which forbids forking
            continue
        cache = getattr(obj, "_cache", None)
        index_file = getattr(cache, "_cache_file", None)
        if index_file is None or not getattr(cache, "_enabled", False):
            continue
        try:
            codegen = obj.targetctx.codegen()
            for key in index_file._load_index():
                if cache._index_key(key[0], codegen) == key:  # this machine, this source: a load
                    obj.compile(key[0])
                    loaded += 1
        except Exception:  # pragma: no cover - a kernel that does not load here loads at its first call
            continue
    return loaded


if os.environ.get("LTRRIE_PRELOAD_KERNELS") != "0":
    load_cached_kernels()

import gc  # noqa: E402 - last: the objects of every import above (and of the forkserver's earlier preloads)

gc.freeze()
