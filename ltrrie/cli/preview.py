from __future__ import annotations


def register(sub) -> None:
    from ltrrie.cli._per_env import stage_command
    from ltrrie.core.options import add_flags
    from ltrrie.stages.preview import PreviewOptions

    p = stage_command(sub, "preview", run, "HTML page and PNG contact sheets: kept boxes, dropped boxes with reasons, "
                      "pairs side by side (BUILD/preview/index.html)")
    p.add_argument("--out", default=None, help="output folder; unset: BUILD/preview")
    add_flags(p, PreviewOptions)


def run(args) -> int:
    from pathlib import Path

    from ltrrie.cli._command import out_folder
    from ltrrie.cli._per_env import exit_code, run_stage
    from ltrrie.core.options import from_args
    from ltrrie.stages.preview import PreviewOptions, write_index

    opts = from_args(args, PreviewOptions)
    out = out_folder(args.out) if args.out else Path(args.build) / "preview"
    results = run_stage(args, "preview", "ltrrie.stages.preview:env_preview",
                        lambda env_id: (args.build, env_id, out / env_id, opts), folder_of=lambda env_id: out / env_id)
    done = [r["counts"] for r in results if r["status"] == "ok"]
    if done:  # nothing went through: the index stays as it was
        print(f"wrote {write_index(out, done)}")
    return exit_code(results)
