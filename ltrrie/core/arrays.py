"""Small array helpers shared by the loaders and the geometry: column bounds and numba kernels compiled lazily."""
from __future__ import annotations

import numpy as np


def column_bounds(v, ignore_nan: bool = False) -> np.ndarray:
    """``np.stack([v.min(axis=0), v.max(axis=0)])`` of (N, D) ``v`` (``ignore_nan``: ``np.nanmin`` and ``np.nanmax``),
    several times faster: the minima and maxima of 16 rows at a time (contiguous reductions), then of those. The same
    values; those functions' own where the sign of a zero bound could differ (a column holding both -0.0 and +0.0:
    which one min keeps depends on the order) or, ignoring nans, a column is all nan (they warn)."""
    v = np.asarray(v)

    def reference() -> np.ndarray:
        if ignore_nan:
            return np.stack([np.nanmin(v, axis=0), np.nanmax(v, axis=0)])
        return np.stack([v.min(axis=0), v.max(axis=0)])

    n = len(v) - len(v) % 16 if v.ndim == 2 else 0
    if n == 0 or v.dtype.kind != "f" or not v.flags.c_contiguous:
        return reference()
    low, high = (np.fmin, np.fmax) if ignore_nan else (np.minimum, np.maximum)  # fmin/fmax skip nans
    d = v.shape[1]
    head = v[:n].reshape(-1, 16 * d)
    lo = low.reduce(low.reduce(head, axis=0).reshape(16, d), axis=0)
    hi = high.reduce(high.reduce(head, axis=0).reshape(16, d), axis=0)
    if n < len(v):
        lo = low(lo, low.reduce(v[n:], axis=0))
        hi = high(hi, high.reduce(v[n:], axis=0))
    out = np.stack([lo, hi])
    if ignore_nan and np.isnan(out).any():
        return reference()
    for k in np.flatnonzero((out == 0).any(axis=0)):
        signs = np.signbit(v[:, k][v[:, k] == 0])
        if signs.any() and not signs.all():
            return reference()
    return out


_JIT: dict = {}
_KERNELS: list = []  # the functions marked with kernel(), for a process that loads them ahead (the build's forkserver)


def kernel(fn):
    """Mark ``fn`` as a kernel that :func:`compiled` compiles at its first use (``fn`` itself is returned
    unchanged): :func:`marked_kernels` makes them all, for a process that loads their cached code ahead."""
    _KERNELS.append(fn)
    return fn


def marked_kernels() -> list:
    """The compiled kernels (numba dispatchers, nothing compiled or loaded yet) of the :func:`kernel` functions of
    the modules imported so far."""
    return [compiled(fn) for fn in _KERNELS]


def compiled(fn):
    """``fn`` compiled by numba (``nogil``, cached on disk) at its first use, so importing the module that defines
    it does not import numba."""
    k = _JIT.get((fn.__module__, fn.__qualname__))
    if k is None:
        from numba import njit

        k = _JIT[(fn.__module__, fn.__qualname__)] = njit(cache=True, nogil=True)(fn)
    return k
