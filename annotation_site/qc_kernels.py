"""The compiled part of the near-duplicate join (:func:`annotation_site.qc.similar_sets`)."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def all_pairs(cols, starts, prefix, order, t):  # pragma: no cover - compiled
    """The AllPairs join on sets given as ascending token ranks (``cols[starts[k]:starts[k + 1]]``, rarest first):
    sets are taken in ``order`` (smallest first); each one's candidates are the sets taken before it that indexed one
    of its first ``prefix[k]`` tokens, have at least ``t`` times its size and enough tokens after the first shared
    one; each candidate's overlap is counted by merging the two sorted rows (stopped once it can no longer reach what
    the Jaccard needs), and the pair kept when the Jaccard is >= ``t``. Returns the pairs (i < j), as two arrays, in
    no particular order."""
    n_sets = len(starts) - 1
    n_tokens = 0
    for k in range(len(cols)):
        n_tokens = max(n_tokens, cols[k] + 1)
    head = np.zeros(n_tokens + 1, np.int64)  # token r's postings are post[head[r]:fill[r]]
    for k in range(n_sets):
        for p in range(starts[k], starts[k] + prefix[k]):
            head[cols[p] + 1] += 1
    for r in range(n_tokens):
        head[r + 1] += head[r]
    fill = head[:-1].copy()
    post = np.empty(max(1, head[-1]), np.int64)
    post_at = np.empty(max(1, head[-1]), np.int64)  # where the token is in that set's row
    seen = np.full(n_sets, -1, np.int64)
    out_a = np.empty(64, np.int64)
    out_b = np.empty(64, np.int64)
    m = 0
    for i in order:
        a0, a1 = starts[i], starts[i + 1]
        n = a1 - a0
        if n == 0:
            continue
        smallest = t * n - 1e-9
        for p in range(a0, a0 + prefix[i]):
            r = cols[p]
            for q in range(head[r], fill[r]):
                j = post[q]
                if seen[j] == i:
                    continue
                seen[j] = i
                b0, b1 = starts[j], starts[j + 1]
                nj = b1 - b0
                if nj < smallest:
                    continue
                # the overlap the Jaccard needs (inter >= t (n + nj) / (1 + t)), less a margin for rounding. This is
                # the first token the two share (any rarer one of j's is in its prefix, and would be one of i's
                # earlier prefix tokens), so they share at most it and what follows it in the shorter of the rest
                # (the positional filter); a merge that can no longer reach it stops
                need = t * (n + nj) / (1.0 + t) - 1e-6
                if 1 + min(a1 - p - 1, b1 - (b0 + post_at[q]) - 1) < need:
                    continue
                inter = 0
                x, y = a0, b0
                while x < a1 and y < b1:
                    if inter + min(a1 - x, b1 - y) < need:
                        break
                    if cols[x] == cols[y]:
                        inter += 1
                        x += 1
                        y += 1
                    elif cols[x] < cols[y]:
                        x += 1
                    else:
                        y += 1
                if inter / (n + nj - inter) >= t:
                    if m == len(out_a):
                        out_a = np.concatenate((out_a, np.empty(m, np.int64)))
                        out_b = np.concatenate((out_b, np.empty(m, np.int64)))
                    out_a[m] = min(i, j)
                    out_b[m] = max(i, j)
                    m += 1
        for p in range(a0, a0 + prefix[i]):
            r = cols[p]
            post[fill[r]] = i
            post_at[fill[r]] = p - a0
            fill[r] += 1
    return out_a[:m], out_b[:m]
