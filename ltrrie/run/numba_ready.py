"""Imported by the local executor's forkserver (``PRELOAD``): numba's CPU target (its typing and lowering
registries, about 0.4 s) set up once, before the workers fork, instead of at each worker's first compiled kernel.
This starts no compiled code and no thread pool (numba's threading layer starts at the first parallel call, in the
worker, after its thread settings); the only threads of the forkserver stay OpenBLAS's, which are fork-safe."""
from __future__ import annotations

try:
    from numba.core.registry import cpu_target

    cpu_target.target_context.refresh()
    cpu_target.typing_context.refresh()
except Exception:  # pragma: no cover - an older or newer numba without these: the worker sets them up itself
    pass
