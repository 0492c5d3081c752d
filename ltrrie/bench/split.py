"""``ltrrie bench split``: the exact split (DP) against shuffle + greedy on synthetic environments (default 800
environments, 7,000 samples, 90 of them MP3D, paper targets): seconds and how far each lands from the targets."""
from __future__ import annotations

import random
import statistics
import time

HELP = "environment split: exact DP vs shuffle+greedy (time and distance to the targets)"


def synthetic_environments(n_envs: int = 800, n_samples: int = 7000, n_mp3d: int = 90, seed: int = 0):
    """Environments with uneven sample counts (at least 1 each, lognormal weights) summing to ``n_samples``."""
    from ltrrie.dataset.split import Env

    if n_samples < n_envs:
        raise ValueError("need at least one sample per environment")
    rng = random.Random(seed)
    weights = [rng.lognormvariate(0.0, 0.6) for _ in range(n_envs)]
    counts = [1] * n_envs
    for i in rng.choices(range(n_envs), weights=weights, k=n_samples - n_envs):
        counts[i] += 1
    envs = []
    for i, c in enumerate(counts):
        src = "mp3d" if i < n_mp3d else "hm3d"
        envs.append(Env(f"{src}-{i:05d}", src, c))
    return envs


def add_arguments(p) -> None:
    p.add_argument("--envs", type=int, default=800)
    p.add_argument("--samples", type=int, default=7000)
    p.add_argument("--mp3d", type=int, default=90, help="how many of the environments are MP3D")
    p.add_argument("--seeds", type=int, default=5, help="repeat over this many seeds (times are medians)")
    p.add_argument("--targets", default="paper", help="paper or a targets file (see `ltrrie split --help`)")


def _distance(report) -> dict:
    """Sum and max of |reached - target| over every split total and per-source target."""
    diffs = []
    for split in ("train", "val", "test"):
        d = report[split]
        for entry in [d, *d["sources"].values()]:
            diffs += [abs(entry[k]) for k in ("samples_diff", "environments_diff") if k in entry]
    return {"sum_abs_diff": sum(diffs), "max_abs_diff": max(diffs, default=0)}


def run(args) -> dict:
    from ltrrie.dataset.split import assign, load_targets, naive_assign

    targets = load_targets(args.targets)
    results = {}
    for name, fn in (("dp_exact", assign), ("shuffle_greedy", naive_assign)):
        times, exact, dist = [], 0, []
        for seed in range(args.seeds):
            envs = synthetic_environments(args.envs, args.samples, args.mp3d, seed)
            t0 = time.perf_counter()
            a = fn(envs, targets, seed=seed)
            times.append(time.perf_counter() - t0)
            exact += bool(a.exact)
            dist.append(_distance(a.report))
        results[name] = {
            "seconds_median": round(statistics.median(times), 4),
            "seconds_max": round(max(times), 4),
            "exact_runs": exact,
            "runs": args.seeds,
            "sum_abs_diff_mean": statistics.mean(d["sum_abs_diff"] for d in dist),
            "max_abs_diff": max(d["max_abs_diff"] for d in dist),
        }
    return {"benchmark": "split", "environments": args.envs, "samples": args.samples, "mp3d_environments": args.mp3d,
            "targets": args.targets, **results}
