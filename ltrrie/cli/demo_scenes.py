"""``ltrrie demo-scenes OUT``: procedurally generated homes in the real HM3D / MP3D on-disk formats."""
from __future__ import annotations

import json
import time


def register(sub) -> None:
    from ltrrie.cli._command import add_json_flag, command
    from ltrrie.core.options import add_flags
    from ltrrie.run.config import BuildConfig
    from ltrrie.synth.options import DemoHomes, DemoLayout, DemoPanoramas

    p = command(
        sub, "demo-scenes", run, "write procedural demo homes in the HM3D v0.2 and MP3D on-disk formats",
        ("out", "output folder"),
        description="Write OUT/hm3d/<split>/NNNNN-<hash>/ (.glb, .semantic.glb, .semantic.txt) and "
        "OUT/mp3d/<scan>/ (.glb, .house, _semantic.ply), with --mp3d-layout v1 in the original release's "
        "OUT/mp3d/v1/scans/<scan>/ (matterport_mesh/, house_segmentations/); with --mp3d-panoramas the MP3D homes "
        "in the Matterport3DSimulator's layout instead: OUT/mp3d/v1/scans/<scan>/matterport_skybox_images/"
        "<pano>_skybox<i>_sami.jpg (faces rendered from the home), house_segmentations/<scan>.house and .ply, and "
        "OUT/mp3d/connectivity/<scan>_connectivity.json. Same seed, same bytes.")
    add_flags(p, DemoHomes)
    add_flags(p, DemoLayout)
    add_flags(p, BuildConfig, ["seed"])
    add_flags(p, DemoPanoramas)
    add_json_flag(p, "one JSON line per home instead of a table")
    p.add_argument("--truth", metavar="FILE", default=None,
                   help="also write the ground truth (floors, rooms, every object's id, name, box and support) as "
                   "JSON to FILE; the scene folders themselves hold only the real files")


def run(args) -> int:
    from ltrrie.core.options import from_args
    from ltrrie.run.config import BuildConfig
    from ltrrie.synth.demo import generate
    from ltrrie.synth.options import DemoHomes, DemoLayout, DemoPanoramas

    homes_opts, pano = from_args(args, DemoHomes), from_args(args, DemoPanoramas)
    layout = from_args(args, DemoLayout)
    seed = from_args(args, BuildConfig).seed
    t0 = time.perf_counter()
    homes = generate(args.out, seed=seed, **homes_opts.model_dump(), **pano.model_dump(),
                     **layout.model_dump())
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

        write_json(args.truth, {"seed": seed, "size": homes_opts.size, "homes": [h.to_dict() for h in homes]})
    if not args.json:
        print(f"{len(homes)} home(s) in {time.perf_counter() - t0:.1f} s")
    return 0
