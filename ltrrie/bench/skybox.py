"""``ltrrie bench skybox``: views per second of the ``skybox`` renderer's cube-map lookup (the compiled kernel)
against the same formula in plain numpy, on the same views in one run, and how far the two agree.

The panoramas are those of a demo MP3D home written in the Matterport3DSimulator's layout (1024 px faces rendered
by the raycast renderer), read back through the ``mp3d-panoramas`` source; every view index 0..35 of each. Timed:
the lookup alone (faces decoded beforehand; ``--repeat`` passes of the kernel on every core and on one thread, best
of each reported, interleaved with one numpy pass: numpy runs on one core). Agreement: per pixel the largest
difference over the three channels, in grey levels. Also reported: decoding a panorama's six JPEG faces, and the
whole backend (lookup plus instance ids ray cast from the segmentation mesh) per view.
"""
from __future__ import annotations

import os
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

HELP = "views/s of the skybox cube-map lookup (numba) vs the plain-numpy formula, and their agreement"


def add_arguments(p) -> None:
    p.add_argument("--panoramas", type=int, default=3, help="panoramas whose 36 views are timed (default 3)")
    p.add_argument("--face-size", type=int, default=1024, help="skybox face size of the demo home (default 1024, "
                   "the release's)")
    p.add_argument("--repeat", type=int, default=5, help="timed passes of the kernel, on every core and on one (best "
                   "reported)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--root", help="keep the demo home here (default: a temporary folder)")


def run(args) -> dict:
    from ltrrie.geometry.raycast import default_threads
    from ltrrie.sources import discover
    from ltrrie.sources.formats import skybox as sb
    from ltrrie.stages.render.skybox import SkyboxBackend
    from ltrrie.stages.render.skybox_lookup import lookup, lookup_numpy
    from ltrrie.synth.demo import generate

    with tempfile.TemporaryDirectory(prefix="ltrrie-bench-skybox-") as tmp:
        root = Path(args.root) if args.root else Path(tmp)
        t0 = time.perf_counter()
        per_floor = max(1, (args.panoramas + 1) // 2)
        homes = generate(root / "raw", hm3d=0, mp3d=1, seed=args.seed, mp3d_panoramas=True,
                         skybox_size=args.face_size, panoramas_per_floor=per_floor)
        ref = next(r for r in discover(root / "raw", "mp3d-panoramas") if r.env_id == homes[0].env_id)
        loaded = ref.load()
        t_setup = time.perf_counter() - t0
        panos = loaded.extras["panoramas"][:max(1, args.panoramas)]
        K = sb.view_intrinsics()
        t0 = time.perf_counter()
        faces = [sb.read_skybox(p.skybox) for p in panos]
        t_decode = (time.perf_counter() - t0) / len(panos)
        views = [(f, p.pano.pose, sb.view_camera_to_world(*sb.view_heading_elevation(k), p.pano.position))
                 for f, p in zip(faces, panos) for k in range(sb.VIEW_COUNT)]
        out = np.empty((K["height"], K["width"], 3), np.uint8)
        lookup(*views[0], K, out=out)  # compile / load the cached kernel
        best, best_1 = np.inf, np.inf
        t_numpy = 0.0
        diffs = np.zeros(256, np.int64)
        for rep in range(max(1, args.repeat)):
            t0 = time.perf_counter()
            for f, pose, T in views:
                lookup(f, pose, T, K, out=out)
            best = min(best, time.perf_counter() - t0)
            t0 = time.perf_counter()
            for f, pose, T in views:
                lookup(f, pose, T, K, out=out, threads=1)
            best_1 = min(best_1, time.perf_counter() - t0)
            if rep == 0:  # the numpy pass, between the kernel passes, and the agreement on every view
                for f, pose, T in views:
                    t1 = time.perf_counter()
                    ref_img = lookup_numpy(f, pose, T, K)
                    t_numpy += time.perf_counter() - t1
                    d = np.abs(lookup(f, pose, T, K, out=out).astype(np.int16) - ref_img).max(axis=-1)
                    diffs += np.bincount(d.ravel(), minlength=256)
        kernel_vps = len(views) / best
        numpy_vps = len(views) / t_numpy
        n_px = int(diffs.sum())
        backend = SkyboxBackend(loaded, SkyboxBackend.Options(views="all"))
        planned, _ = backend.plan(_viewpoints(loaded, panos))
        backend.render_view(planned[0])
        t0 = time.perf_counter()
        for v in planned:
            backend.render_view(v)
        t_backend = time.perf_counter() - t0
        return {
            "scene": f"demo MP3D home {homes[0].env_id} in the simulator's layout",
            "panoramas": len(panos),
            "face_size": int(faces[0].shape[1]),
            "views": len(views),
            "width": K["width"],
            "height": K["height"],
            "kernel_views_per_s": round(kernel_vps, 1),
            "numpy_views_per_s": round(numpy_vps, 2),
            "kernel_vs_numpy": round(kernel_vps / numpy_vps, 1),
            "kernel_threads": int(default_threads() or os.cpu_count() or 1),
            "kernel_1_thread_views_per_s": round(len(views) / best_1, 1),
            "kernel_1_thread_vs_numpy": round(len(views) / best_1 / numpy_vps, 1),
            "max_abs_diff": int(np.flatnonzero(diffs)[-1]),
            "within_2_fraction": round(float(diffs[:3].sum() / n_px), 6),
            "identical_fraction": round(float(diffs[0] / n_px), 6),
            "decode_faces_s_per_panorama": round(t_decode, 3),
            "backend_views_per_s": round(len(planned) / t_backend, 1),
            "backend_instances": bool(backend.renders_instances),
            "setup_s": round(t_setup, 2),
            "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
        }


def _viewpoints(loaded, panos) -> list:
    from ltrrie.core.records import Viewpoint

    return [Viewpoint(viewpoint_id=p.pano.image_id, env_id=loaded.record.env_id, floor_index=0,
                      position=p.pano.position.tolist(), floor_height=0.0, yaw_deg=90.0) for p in panos]
