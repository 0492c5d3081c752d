"""``ltrrie bench annotate``: simulated annotators claiming and submitting over HTTP against a real
``ltrrie annotate serve`` process, on SQLite and PostgreSQL, 50 and 200 annotators. Prints one object per run:
rps (claim + submit round trips per second), p50_ms / p99_ms of a round trip (the claim's time plus the
submit's), and the integrity counts lost, over_k, duplicates checked against the database afterwards. Each
annotator holds a task for ``--think-ms`` (uniform between half and one and a half of it: looking and writing)
between its claim and its submit, then claims the next; 0 measures saturation. Annotators arrive spread over one
think time (as a crowd does, not all in the same second); p50_ms / p99_ms are over the round trips that began after that
ramp (steady state), p99_ms_with_ramp over all. Server and load generator share the machine.
The default think time, 10 s, is about a third of what a crowd worker takes to look at two images and write an
instruction, so 200 simulated annotators load the server like about 600 real ones."""
from __future__ import annotations

import os
import tempfile
import time

HELP = "annotation site: claim + submit round trips over HTTP (SQLite, PostgreSQL; 50 and 200 annotators)"
PG_ENV = "LTRRIE_BENCH_PG_URL"


def add_arguments(p) -> None:
    p.add_argument("--seconds", type=float, default=40.0, help="load per run (default 40)")
    p.add_argument("--annotators", default="50,200", help="comma-separated counts (default 50,200)")
    p.add_argument("--db", default="sqlite,postgresql", help="which databases (default sqlite,postgresql)")
    p.add_argument("--think-ms", type=float, default=10000.0,
                   help="mean time a task is held between claim and submit (default 10000, a third of a real "
                   "worker's; 0: none)")
    p.add_argument("--workers", type=int, default=1, help="server processes (default 1)")
    p.add_argument("--pg-url", default=os.environ.get(PG_ENV, "postgresql://postgres@127.0.0.1:5432/postgres"),
                   help=f"PostgreSQL server to create a scratch database on (default ${PG_ENV} or local)")


def run(args) -> list[dict]:
    from ltrrie.core.errors import require

    require("aiohttp", "web", "ltrrie bench annotate")
    from annotation_site import loadgen

    out = []
    for kind in [x.strip() for x in args.db.split(",") if x.strip()]:
        for n in [int(x) for x in args.annotators.split(",") if x.strip()]:
            if kind == "postgresql":
                why = loadgen.pg_available(args.pg_url)
                if why:
                    out.append({"db": kind, "annotators": n, "skipped": f"no PostgreSQL server at {args.pg_url}: {why}"})
                    continue
            out.append(_one(kind, n, args))
    return out


def _one(kind: str, n: int, args) -> dict:
    from annotation_site import loadgen, studies
    from annotation_site.db import Database, migrate
    from ltrrie.synth.site_builds import make_build

    with tempfile.TemporaryDirectory(prefix="ltrrie-bench-annotate-") as tmp:
        url = os.path.join(tmp, "site.db") if kind == "sqlite" else loadgen.create_pg_database(args.pg_url, "ltrrie_bench")
        try:
            pairs = make_build(os.path.join(tmp, "build"), n_pairs=3000, n_views=12)
            db = Database(url)
            migrate(db)
            studies.init_study(db, "bench", pairs, 3, settings={"tasks_per_session": 100000, "qc.min_seconds": 0})
            db.dispose()
            think = args.think_ms / 1000.0
            with loadgen.Server(url, workers=args.workers, log_path=os.path.join(tmp, "server.log")) as srv:
                t0 = time.monotonic()
                ramp = min(max(think, 2.0), args.seconds / 2)
                result = loadgen.run_simulation(srv.url, "bench", n, args.seconds, think=(think * 0.5, think * 1.5),
                                                double_rate=0.05, ramp_s=ramp)
                wall = time.monotonic() - t0
            db = Database(url)
            check = loadgen.integrity(db, "bench", result.stored)
            db.dispose()
        finally:
            if kind == "postgresql":
                loadgen.drop_pg_database(args.pg_url, url)
    trips = len(result.round_trips_ms)
    return {
        "db": kind, "annotators": n, "seconds": round(wall, 2), "think_ms": args.think_ms, "workers": args.workers,
        "round_trips": trips, "rps": round(trips / result.seconds, 1) if result.seconds else 0.0,
        "ramp_s": round(ramp, 2),
        "p50_ms": _r(result.percentile(50, after=t0 + ramp)),
        "p99_ms": _r(result.percentile(99, after=t0 + ramp)),
        "p99_ms_with_ramp": _r(result.percentile(99)),
        "http_requests": result.requests, "errors": result.errors,
        "lost": check["lost"], "over_k": check["over_k"], "duplicates": check["duplicates"],
        "double_submits": result.double_submits, "double_submit_mismatch": result.double_submit_mismatch,
        "cpus": os.cpu_count(), "load_avg_1m": round(os.getloadavg()[0], 2),
    }


def _r(x):
    return None if x is None else round(x, 1)
