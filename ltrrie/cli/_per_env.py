"""What every per-environment stage command shares: its parser (BUILD and the flags ``--env``, ``--workers``,
``--quiet`` and, for the stages of the chain, ``--rerun-after``), one execution path
(:func:`ltrrie.run.per_env.run_in_place`: the runner's executors, its threads-per-worker rule and progress display,
the outputs written beside the old ones and swapped in, inputs made stale by a rerun refused), the
per-environment result lines (or JSON lines) and the exit codes of the CLI: 0 ok, 1 an environment failed, 2 one
had bad input."""
from __future__ import annotations

import json
from typing import Callable, Optional

from ltrrie.run.per_env import exit_code  # noqa: F401  (the stage commands' exit code)


def stage_command(sub, name: str, run: Callable, help: str, build_help: str = "the BUILD folder", *,
                  section: Optional[str] = None, build_optional: bool = False, **parser_kw):
    """The parser of a stage command over the environments of BUILD: ``ltrrie <name> BUILD`` (``build_optional``:
    BUILD may be left out) with the :func:`add_env_flags`; ``section``: the config section whose keys its generated
    flags are (said in the description). The stage's own flags are added to the parser returned."""
    from ltrrie.cli._command import command

    if section is not None:
        parser_kw.setdefault("description", f"Each flag is the key of the config's `{section}:` section of that name.")
    p = command(sub, name, run, help, ("build", build_help, "?") if build_optional else ("build", build_help),
                **parser_kw)
    add_env_flags(p)
    from ltrrie.run.markers import ORDER

    if name in ORDER[:-1]:  # a stage with stages after it
        add_rerun_flag(p)
    return p


RERUN_HELP = ("then run again, in the same environments, every later stage that has outputs (with the options each "
              "last ran with, recorded in scenes/<env>/.ltrrie-done.json); without it, their outputs stay and the "
              "next stage command refuses them as made from older inputs")


def add_rerun_flag(p) -> None:
    """``--rerun-after``: the stages after this one run again on what it made."""
    p.add_argument("--rerun-after", action="store_true", help=RERUN_HELP)


def add_env_flags(p, what: str = "environments") -> None:
    """``--env E ...``, ``--workers N`` (from the executor options, as ``ltrrie build``) and ``--quiet``, in a group
    of their own."""
    from ltrrie.core.options import add_flags
    from ltrrie.run.config import ExecutorConfig

    group = p.add_argument_group("environments", "which environments, how many at a time, and the progress display")
    group.add_argument("--env", nargs="+", default=None, metavar="E", help=f"only these {what}")
    add_flags(group, ExecutorConfig, ["workers"])
    group.add_argument("--quiet", action="store_true", help="no progress display")


def report(results: list[dict], as_json: bool, line: Callable[[dict], str]) -> list[dict]:
    """The counts of the environments that went through, each printed as a JSON line (``--json``) or as
    ``line(counts)``; returned for the command's totals."""
    done = [r["counts"] for r in results if r["status"] == "ok"]
    for counts in done:
        print(json.dumps(counts) if as_json else line(counts))
    return done


def workers(args) -> Optional[int]:
    from ltrrie.core.options import from_args
    from ltrrie.run.config import ExecutorConfig

    return from_args(args, ExecutorConfig).workers


def run_stage(args, stage: str, func: str, args_of: Callable[[str], tuple],
              on_result: Optional[Callable[[dict], None]] = None, env_ids: Optional[list[str]] = None,
              **in_place) -> list[dict]:
    """``func(*args_of(env))`` for each selected environment of ``args.build`` (``--env``), through the executors,
    in place (:func:`ltrrie.run.per_env.run_in_place`; ``in_place``: its other keywords)."""
    from ltrrie.core import layout
    from ltrrie.run.per_env import run_in_place

    n = workers(args)
    envs = env_ids if env_ids is not None else layout.select_envs(args.build, args.env)
    return run_in_place(stage, func, args_of, envs, args.build, workers=n, quiet=args.quiet, on_result=on_result,
                        rerun_after=getattr(args, "rerun_after", False), **in_place)

