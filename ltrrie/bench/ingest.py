"""``ltrrie bench ingest``: a long robot log as an HSR records it (ROS 1 bag, lz4 chunks, RGB-D at 30 Hz, the hand
camera beside it; :mod:`ltrrie.synth.hsr_log`, views rendered from a demo home), ingested with ``ltrrie ingest
rosbag`` at the default keyframe thresholds, against reading and deserialising every message of the same bag with
rosbags alone (``AnyReader.messages`` + ``deserialize``: the least any reader of the bag does). Each runs in a fresh
process, so its peak RSS is its own; times exclude the imports."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HELP = "robot log ingest: ltrrie ingest rosbag vs reading every message with rosbags (log frames/s, peak RSS)"

_PEAK = """
def peak_mb():  # this process's own high-water mark (ru_maxrss would count the parent's, from before exec)
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
"""

_BASELINE = _PEAK + """
import json, sys, time
from pathlib import Path
from rosbags.highlevel import AnyReader
t0 = time.perf_counter()
n = 0
with AnyReader([Path(p) for p in sys.argv[1:]]) as r:
    for c, t, raw in r.messages():
        r.deserialize(raw, c.msgtype)
        n += 1
print(json.dumps({"seconds": time.perf_counter() - t0, "messages": n,
                  "peak_rss_mb": peak_mb()}))
"""

_INGEST = _PEAK + """
import json, sys, time
from ltrrie.sources.robot.rosbag import ingest_rosbag
t0 = time.perf_counter()
env = ingest_rosbag(sys.argv[2:], sys.argv[1], "bench", quiet=True)
rep = json.loads((env / "ingest_report.json").read_text())
print(json.dumps({"seconds": time.perf_counter() - t0, "frames_read": rep["frames_read"], "kept": rep["kept"],
                  "peak_rss_mb": peak_mb()}))
"""


def add_arguments(p) -> None:
    p.add_argument("--frames", type=int, default=3000, help="colour frames in the log (at --rate Hz)")
    p.add_argument("--rate", type=float, default=30.0, help="camera rate, Hz")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--compression", choices=["lz4", "bz2", "none"], default="lz4", help="ROS 1 chunk compression")
    p.add_argument("--storage", choices=["ros1", "sqlite3", "mcap"], default="ros1",
                   help="ros1: a .bag; sqlite3, mcap: a ROS 2 bag folder")
    p.add_argument("--distinct", type=int, default=40, help="views rendered along the way (repeated in between)")
    p.add_argument("--keep", metavar="DIR", help="write the log into DIR and keep it (DIR/hsr.bag, or the ROS 2 "
                   "bag folder DIR/hsr/); default: a temporary folder")
    p.add_argument("--no-measure", action="store_true", help="only write the log")


def _child(code: str, args: list[str]) -> dict:
    """Run ``code`` in a fresh interpreter; its JSON line, with the process's own peak RSS."""
    p = subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    out, err = p.communicate()
    if p.returncode:
        raise RuntimeError(f"bench child failed ({p.returncode}): {err[-2000:]}")
    return json.loads(out.strip().splitlines()[-1])


def write_log(out: Path, work: Path, args) -> tuple[list[Path], float]:
    """The log in ``out``; the demo home it is rendered from in ``work``."""
    from ltrrie.core.frames import intrinsics_from_hfov
    from ltrrie.sources import load_scene
    from ltrrie.stages.render.raycast import RaycastBackend
    from ltrrie.stages.scan import scan
    from ltrrie.synth import demo
    from ltrrie.synth.hsr_log import Motion, rt, write_hsr_log

    (h,) = demo.generate(work / "demo", hm3d=1, mp3d=0, seed=3, size="small")
    scan(work / "demo", work / "demo-build")
    backend = RaycastBackend(load_scene(work / "demo-build" / "scenes" / h.env_id / "scene.json"))
    room = max((r for r in h.rooms if r["level"] == 0),
               key=lambda r: (r["rect"][2] - r["rect"][0]) * (r["rect"][3] - r["rect"][1]))
    x0, y0, x1, y1 = room["rect"]
    centre = ((x0 + x1) / 2, (y0 + y1) / 2, float(h.floor_heights[0]))
    # a slow circle (radius about 0.8 m) about the room's middle: the base turns 3.4 deg/s, moves 5 cm/s
    motion = Motion(rt(0.0, 0.0, centre), speed=(0.05, 0.0), turn=0.06, pan_rate=0.0)
    intr = intrinsics_from_hfov(args.width, args.height, 58.0)

    def render(T, intrinsics):
        r = backend.render(intrinsics, T, instances=False)
        return r.rgb, r.depth.astype("float64")

    t0 = time.perf_counter()
    name = out / ("hsr.bag" if args.storage == "ros1" else "hsr")
    files, _ = write_hsr_log(name, render, motion, storage=args.storage, n_frames=args.frames, rate_hz=args.rate,
                             intrinsics=intr, compression=None if args.compression == "none" else args.compression,
                             distinct=args.distinct, keep_truth=False, chunk_threshold=768 * 1024)
    return files, time.perf_counter() - t0


def _size_mb(files) -> float:
    total = 0
    for f in files:
        f = Path(f)
        total += sum(p.stat().st_size for p in f.rglob("*") if p.is_file()) if f.is_dir() else f.stat().st_size
    return round(total / 2 ** 20, 1)


def run(args) -> dict:
    with tempfile.TemporaryDirectory(prefix="ltrrie-bench-ingest-") as tmp:
        out = Path(args.keep) if args.keep else Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        files, write_s = write_log(out, Path(tmp), args)
        result = {"frames": args.frames, "rate_hz": args.rate, "width": args.width, "height": args.height,
                  "storage": args.storage, "compression": args.compression if args.storage == "ros1" else None,
                  "log_seconds": round(args.frames / args.rate, 1), "log_files": [str(f) for f in files],
                  "log_mb": _size_mb(files), "write_s": round(write_s, 2)}
        if args.no_measure:
            return result
        base = _child(_BASELINE, [str(f) for f in files])
        build = Path(tmp) / "build"
        ing = _child(_INGEST, [str(build), *map(str, files)])
        base_fps = args.frames / base["seconds"]
        ing_fps = ing["frames_read"] / ing["seconds"]
        result.update({
            "rosbags_read_s": round(base["seconds"], 2),
            "rosbags_messages": base["messages"],
            "rosbags_frames_per_s": round(base_fps, 1),
            "rosbags_peak_rss_mb": round(base["peak_rss_mb"], 1),
            "ingest_s": round(ing["seconds"], 2),
            "ingest_frames_read": ing["frames_read"],
            "ingest_kept": ing["kept"],
            "ingest_frames_per_s": round(ing_fps, 1),
            "ingest_peak_rss_mb": round(ing["peak_rss_mb"], 1),
            "ingest_vs_rosbags": round(ing_fps / base_fps, 3),
            "goal": "ingest_vs_rosbags >= 0.5, ingest_peak_rss_mb < 1024",
            "cpu": f"{os.cpu_count()} cores",
        })
        return result


