"""``ltrrie demo-scenes OUT``: procedurally generated homes in the real HM3D / MP3D on-disk formats."""
from __future__ import annotations

import json
import time


def register(sub) -> None:
    p = sub.add_parser(
        "demo-scenes",
        help="write procedural demo homes in the HM3D v0.2 and MP3D (habitat) on-disk formats",
        description="Write OUT/hm3d/<split>/NNNNN-<hash>/ (.glb, .semantic.glb, .semantic.txt) and "
        "OUT/mp3d/<scan>/ (.glb, .house, _semantic.ply); with --mp3d-panoramas the MP3D homes in the "
        "Matterport3DSimulator's layout instead: OUT/mp3d/v1/scans/<scan>/matterport_skybox_images/"
        "<pano>_skybox<i>_sami.jpg (faces rendered from the home), house_segmentations/<scan>.house and .ply, and "
        "OUT/mp3d/connectivity/<scan>_connectivity.json. Same seed, same bytes.",
    )
    p.add_argument("out", help="output folder")
    p.add_argument("--hm3d", type=int, default=2, metavar="N", help="HM3D-layout homes (default 2)")
    p.add_argument("--mp3d", type=int, default=1, metavar="M", help="MP3D-layout homes (default 1)")
    p.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    p.add_argument("--size", choices=["small", "large"], default="small",
                   help="small: fast test homes (512 px textures); large: about 1M triangles, 2048 px textures")
    p.add_argument("--mp3d-panoramas", action="store_true",
                   help="write the MP3D homes as the simulator's skybox panoramas at connectivity viewpoints (for "
                   "`scan --source mp3d-panoramas` and `render --backend skybox`) instead of the habitat layout")
    p.add_argument("--skybox-size", type=int, default=1024, metavar="N",
                   help="--mp3d-panoramas: skybox face size in pixels (default 1024, the release's)")
    p.add_argument("--panoramas-per-floor", type=int, default=6, metavar="K",
                   help="--mp3d-panoramas: panoramas per storey, at least 2 m apart (default 6; one more per home is "
                   "an excluded duplicate)")
    p.add_argument("--json", action="store_true", help="print one JSON line per home instead of a table")
    p.add_argument("--truth", metavar="FILE", default=None,
                   help="also write the ground truth (floors, rooms, every object's id, name, box and support) as "
                   "JSON to FILE; the scene folders themselves hold only the real files")
    p.set_defaults(func=run)


def run(args) -> int:
    from ltrrie.core.errors import InputError
    from ltrrie.synth.demo import generate

    if args.hm3d < 0 or args.mp3d < 0:
        raise InputError(args.out, "--hm3d and --mp3d must be 0 or more")
    if args.skybox_size < 8 or args.panoramas_per_floor < 1:
        raise InputError(args.out, "--skybox-size must be 8 or more and --panoramas-per-floor 1 or more")
    t0 = time.perf_counter()
    homes = generate(args.out, hm3d=args.hm3d, mp3d=args.mp3d, seed=args.seed, size=args.size,
                     mp3d_panoramas=args.mp3d_panoramas, skybox_size=args.skybox_size,
                     panoramas_per_floor=args.panoramas_per_floor)
    for h in homes:
        row = {"env_id": h.env_id, "source": h.source, "folder": str(h.folder), "floors": h.num_floors,
               "floor_heights": h.floor_heights, "rooms": len(h.rooms), "objects": len(h.objects),
               "triangles": h.triangle_count}
        if h.panoramas is not None:
            row["panoramas"] = len(h.panoramas)
        if args.json:
            print(json.dumps(row))
        else:
            print(f"{h.env_id:<24} {h.num_floors} floor(s)  {len(h.rooms):>2} rooms  {len(h.objects):>4} objects  "
                  f"{h.triangle_count:>8} triangles  {h.folder}")
    if args.truth:
        from ltrrie.core.io import write_json

        write_json(args.truth, {"seed": args.seed, "size": args.size, "homes": [h.to_dict() for h in homes]})
    if not args.json:
        print(f"{len(homes)} home(s) in {time.perf_counter() - t0:.1f} s")
    return 0
