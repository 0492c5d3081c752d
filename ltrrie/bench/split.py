"""``ltrrie bench split``: the exact split (DP) against shuffle + greedy on synthetic environments (default 800
environments, 7,000 samples, paper targets): seconds and how far each lands from the targets.

The synthetic environments are sized as LTRRIE-FC's are: many small HM3D scenes (760, about 4 samples each) and a
few tens of large MP3D scans (40 holding 4,000 samples, about 100 each, from about 30 to 250), so that the paper's
val and test, 40 HM3D scenes with 183 / 182 samples plus 2 MP3D scans with 171 / 231, are there to be found. With
small MP3D scans (``--envs 774 --samples 6581 --mp3d 90 --mp3d-samples 765``) the per-source sample counts are out
of reach and the report's tiers show the totals and the structure held without them (``held_runs``)."""
from __future__ import annotations

import random
import statistics
import time

from ltrrie.core.errors import InputError

HELP = "environment split: exact DP vs shuffle+greedy (time and distance to the targets)"
ENVS, SAMPLES, MP3D, MP3D_SAMPLES = 800, 7000, 40, 4000


def _spread(rng: random.Random, n_envs: int, n_samples: int, sigma: float) -> list[int]:
    """``n_samples`` over ``n_envs`` environments: at least 1 each, the rest drawn by lognormal weights."""
    weights = [rng.lognormvariate(0.0, sigma) for _ in range(n_envs)]
    counts = [1] * n_envs
    for i in rng.choices(range(n_envs), weights=weights, k=n_samples - n_envs) if n_envs else ():
        counts[i] += 1
    return counts


def synthetic_environments(n_envs: int = ENVS, n_samples: int = SAMPLES, n_mp3d: int = MP3D, seed: int = 0,
                           mp3d_samples: "int | None" = MP3D_SAMPLES):
    """Environments with uneven sample counts summing to ``n_samples``: the first ``n_mp3d`` are MP3D scans holding
    ``mp3d_samples`` of them (None: their share of the environments, so both sources have one mean size), the others
    HM3D scenes holding the rest; within each source at least 1 each, lognormal weights."""
    from ltrrie.dataset.split import Env

    if mp3d_samples is None:
        mp3d_samples = round(n_samples * n_mp3d / n_envs) if n_envs else 0
    n_hm3d, hm3d_samples = n_envs - n_mp3d, n_samples - mp3d_samples
    if not 0 <= n_mp3d <= n_envs or mp3d_samples < n_mp3d or hm3d_samples < n_hm3d \
            or (mp3d_samples and not n_mp3d) or (hm3d_samples and not n_hm3d):
        raise ValueError(f"cannot put {mp3d_samples} samples in {n_mp3d} MP3D scans and {hm3d_samples} in {n_hm3d} "
                         "HM3D scenes (at least one sample each)")
    rng = random.Random(seed)
    counts = _spread(rng, n_mp3d, mp3d_samples, 0.5) + _spread(rng, n_hm3d, hm3d_samples, 0.6)
    return [Env(f"{'mp3d' if i < n_mp3d else 'hm3d'}-{i:05d}", "mp3d" if i < n_mp3d else "hm3d", c)
            for i, c in enumerate(counts)]


def add_arguments(p) -> None:
    p.add_argument("--envs", type=int, default=ENVS, metavar="N", help="environments (default %(default)s)")
    p.add_argument("--samples", type=int, default=SAMPLES, metavar="N", help="samples in all (default %(default)s)")
    p.add_argument("--mp3d", type=int, default=MP3D, metavar="N",
                   help="how many of the environments are MP3D scans (default %(default)s)")
    p.add_argument("--mp3d-samples", type=int, default=MP3D_SAMPLES, metavar="N",
                   help="samples in the MP3D scans (default %(default)s: MP3D-FC's scans are large)")
    p.add_argument("--seeds", type=int, default=5, help="repeat over this many seeds (times are medians)")
    p.add_argument("--targets", default="paper", help="paper or a targets file (see `ltrrie split --help`)")


def _distance(report) -> dict:
    """Sum and max of |reached - target| over every split total and per-source target, and over the totals alone."""
    diffs, totals = [], []
    for split in ("train", "val", "test"):
        d = report[split]
        totals += [abs(d[k]) for k in ("samples_diff", "environments_diff") if k in d]
        for entry in [d, *d["sources"].values()]:
            diffs += [abs(entry[k]) for k in ("samples_diff", "environments_diff") if k in entry]
    return {"sum_abs_diff": sum(diffs), "max_abs_diff": max(diffs, default=0),
            "totals_max_abs_diff": max(totals, default=0)}


def run(args) -> dict:
    from ltrrie.dataset.split import assign, load_targets, naive_assign

    targets = load_targets(args.targets)
    try:
        synthetic_environments(args.envs, args.samples, args.mp3d, 0, args.mp3d_samples)
    except ValueError as e:
        raise InputError("--envs/--samples/--mp3d/--mp3d-samples", str(e)) from None
    results = {}
    for name, fn in (("dp_exact", assign), ("shuffle_greedy", naive_assign)):
        times, exact, dist, tiers = [], 0, [], {"totals": 0, "structure": 0, "source_samples": 0}
        for seed in range(args.seeds):
            envs = synthetic_environments(args.envs, args.samples, args.mp3d, seed, args.mp3d_samples)
            t0 = time.perf_counter()
            a = fn(envs, targets, seed=seed)
            times.append(time.perf_counter() - t0)
            exact += bool(a.exact)
            dist.append(_distance(a.report))
            for tier in tiers:
                tiers[tier] += bool(a.report["priorities"][tier]["held"])
        results[name] = {
            "seconds_median": round(statistics.median(times), 4),
            "seconds_max": round(max(times), 4),
            "exact_runs": exact,
            "runs": args.seeds,
            "sum_abs_diff_mean": statistics.mean(d["sum_abs_diff"] for d in dist),
            "max_abs_diff": max(d["max_abs_diff"] for d in dist),
            "totals_max_abs_diff": max(d["totals_max_abs_diff"] for d in dist),
            "held_runs": tiers,  # per tier: (a) totals, (b) structure, (c) per-source samples
        }
    return {"benchmark": "split", "environments": args.envs, "samples": args.samples, "mp3d_environments": args.mp3d,
            "mp3d_samples": args.mp3d_samples, "targets": args.targets, **results}
