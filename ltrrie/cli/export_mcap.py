"""``ltrrie export-mcap BUILD ENV --out FILE.mcap``."""
from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("export-mcap", help="an environment's views as an MCAP file (Foxglove image, calibration, tf)")
    p.add_argument("build", help="build folder")
    p.add_argument("env", help="environment id (folder under BUILD/scenes/)")
    p.add_argument("--out", required=True, help="the .mcap file to write")
    p.set_defaults(func=run)


def run(args) -> int:
    from ltrrie.interop.mcap import export_mcap

    counts = export_mcap(args.build, args.env, args.out)
    print(f"wrote {args.out}: " + ", ".join(f"{n} on {t}" for t, n in counts.items()))
    return 0
