"""The loop every stage command runs: one environment at a time; an environment's error is printed and recorded,
the others go on, and the exit code says what went wrong (the CLI's codes: 1 something failed, 2 bad input)."""
from __future__ import annotations

import sys
from typing import Callable

from ltrrie.core.errors import LtrrieError


def for_each_env(envs: list[str], fn: Callable[[str], dict], label: str, quiet: bool = True
                 ) -> tuple[list[tuple[str, dict]], list[tuple[str, Exception]]]:
    """(env id, fn's result) of the environments that worked, and (env id, error) of those that failed."""
    from ltrrie.core.progress import progress

    done, failed = [], []
    with progress(label, len(envs), quiet) as advance:
        for env_id in envs:
            try:
                done.append((env_id, fn(env_id)))
            except Exception as e:  # one bad environment does not stop the others
                failed.append((env_id, e))
                print(f"{env_id}: error: {e}", file=sys.stderr)
            advance()
    if failed:
        print(f"{label}: {len(failed)} of {len(envs)} environment(s) failed: "
              f"{', '.join(env_id for env_id, _ in failed)}", file=sys.stderr)
    return done, failed


def exit_code(failed: list[tuple[str, Exception]]) -> int:
    """0 when nothing failed; 2 when an environment had bad input (an LtrrieError names it); else 1."""
    if not failed:
        return 0
    return 2 if any(isinstance(e, LtrrieError) for _, e in failed) else 1
