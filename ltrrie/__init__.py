"""ltrrie: build LTRRIE-FC-style datasets (open-vocabulary carry instructions over household images)."""
from ltrrie.core import numba_cache

numba_cache.ensure()  # a read-only install with no writable home still imports its kernels

__version__ = "0.1.0"
