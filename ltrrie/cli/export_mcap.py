"""``ltrrie export-mcap BUILD ENV --out FILE.mcap``."""
from __future__ import annotations


def register(sub) -> None:
    from ltrrie.cli._command import ENV_INPUTS, command

    p = command(sub, "export-mcap", run, "an environment's views as an MCAP file (Foxglove image, calibration, tf)",
                *ENV_INPUTS)
    p.add_argument("--out", required=True, help="the .mcap file to write")


def run(args) -> int:
    from ltrrie.interop.mcap import export_mcap

    counts = export_mcap(args.build, args.env, args.out)
    print(f"wrote {args.out}: " + ", ".join(f"{n} on {t}" for t, n in counts.items()))
    return 0
