"""ltrrie: build LTRRIE-FC-style datasets (open-vocabulary carry instructions over household images)."""
from ltrrie import _numba_cache

_numba_cache.ensure()  # a read-only install with no writable home still imports its kernels

__version__ = "0.1.0"
