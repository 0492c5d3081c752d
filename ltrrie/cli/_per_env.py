"""What every per-environment stage command shares: the flags ``--env``, ``--workers`` and ``--quiet``, and one
execution path (:func:`ltrrie.run.per_env.run_per_env`: the runner's executors, its threads-per-worker rule and
progress display). Exit codes as the CLI's: 0 ok, 1 an environment failed, 2 one had bad input."""
from __future__ import annotations

from typing import Callable, Optional

from ltrrie.run.per_env import exit_code  # noqa: F401  (the stage commands' exit code)


def add_env_flags(p, what: str = "environments") -> None:
    """``--env E ...``, ``--workers N`` (from the executor options, as ``ltrrie build``) and ``--quiet``."""
    from ltrrie.core.options import add_flags
    from ltrrie.run.config import ExecutorConfig

    p.add_argument("--env", nargs="+", default=None, metavar="E", help=f"only these {what}")
    add_flags(p, ExecutorConfig, ["workers"])
    p.add_argument("--quiet", action="store_true", help="no progress display")


def workers(args) -> Optional[int]:
    from ltrrie.core.options import from_args
    from ltrrie.run.config import ExecutorConfig

    return from_args(args, ExecutorConfig).workers


def run_stage(args, stage: str, func: str, args_of: Callable[[str], tuple],
              on_result: Optional[Callable[[dict], None]] = None, env_ids: Optional[list[str]] = None) -> list[dict]:
    """``func(*args_of(env))`` for each selected environment of ``args.build`` (``--env``), through the executors."""
    from ltrrie.core import layout
    from ltrrie.run.per_env import run_per_env

    n = workers(args)
    envs = env_ids if env_ids is not None else layout.select_envs(args.build, args.env)
    return run_per_env(stage, func, args_of, envs, workers=n, quiet=args.quiet, on_result=on_result)

