"""Seeds derive from (run seed, env id, stage), never from scheduling order (Kubric/Infinigen habit)."""
from __future__ import annotations

import hashlib


def derive_seed(run_seed: int, *keys: str) -> int:
    h = hashlib.sha256(("/".join([str(int(run_seed)), *map(str, keys)])).encode()).digest()
    return int.from_bytes(h[:8], "little") & ((1 << 63) - 1)
