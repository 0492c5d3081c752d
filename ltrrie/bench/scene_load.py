"""``ltrrie bench scene_load``: load a demo HM3D and MP3D home (large by default: ~1M triangles, 2048 px
textures) with the ltrrie loaders, against what a user would otherwise write: ``trimesh.load`` of the same glb
files (colour + semantic, textures decoded) plus a ``np.searchsorted`` colour -> id decode of the semantic
textures."""
from __future__ import annotations

import resource
import statistics
import tempfile
import time
from pathlib import Path

HELP = "scene loading: ltrrie hm3d/mp3d loaders vs trimesh.load + searchsorted id decode (seconds, triangles)"


def add_arguments(p) -> None:
    p.add_argument("--size", choices=["small", "large"], default="large")
    p.add_argument("--repeat", type=int, default=3, help="loads per loader (the median is reported)")
    p.add_argument("--root", help="reuse demo homes generated here (default: a temporary folder)")


def _median_time(fn, n: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(n):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return round(statistics.median(times), 3), out


def _trimesh_baseline(ref) -> int:
    import numpy as np
    import trimesh

    from ltrrie.sources.hm3d import pack_rgb, read_semantic_txt

    tris = 0
    for role in ("glb", "semantic_glb"):
        scene = trimesh.load(str(ref.files[role]), process=False)
        for g in scene.geometry.values():
            tris += len(g.faces)
            img = getattr(g.visual.material, "baseColorTexture", None)
            if img is not None:
                arr = np.asarray(img.convert("RGB"))
                if role == "semantic_glb":
                    entries = read_semantic_txt(ref.files["semantic_txt"])
                    keys = np.array(sorted(e.rgb for e in entries), np.uint32)
                    packed = pack_rgb(arr)
                    pos = np.searchsorted(keys, packed).clip(0, len(keys) - 1)
                    np.where(keys[pos] == packed, pos + 1, 0)
    return tris


def run(args) -> dict:
    from ltrrie.synth import demo
    from ltrrie.sources import hm3d, mp3d

    with tempfile.TemporaryDirectory(prefix="ltrrie-bench-load-") as tmp:
        root = Path(args.root or tmp)
        t0 = time.perf_counter()
        if not any(root.glob("*/*")):
            demo.generate(root, hm3d=1, mp3d=1, seed=0, size=args.size)
        gen_s = round(time.perf_counter() - t0, 3)
        h_ref = next(iter(hm3d.discover(root)))
        m_ref = next(iter(mp3d.discover(root)))
        h_s, h = _median_time(h_ref.load, args.repeat)
        m_s, m = _median_time(m_ref.load, args.repeat)
        t_s, t_tris = _median_time(lambda: _trimesh_baseline(h_ref), args.repeat)
        return {
            "size": args.size,
            "generate_s": gen_s,
            "hm3d_load_s": h_s,
            "hm3d_triangles": h.color.triangle_count,
            "hm3d_semantic_triangles": h.semantic.mesh.triangle_count,
            "hm3d_textures": len(h.color.textures) + len(h.semantic.id_textures),
            "hm3d_objects": len(h.record.objects),
            "mp3d_load_s": m_s,
            "mp3d_triangles": m.color.triangle_count,
            "mp3d_objects": len(m.record.objects),
            "trimesh_baseline_s": t_s,
            "trimesh_baseline_triangles": t_tris,
            "speedup_vs_trimesh": round(t_s / max(h_s, 1e-9), 2),
            "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
        }
