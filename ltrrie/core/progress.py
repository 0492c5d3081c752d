"""Progress display for long work: a rich live bar on a terminal, plain lines otherwise, nothing with quiet."""
from __future__ import annotations

import sys
from contextlib import contextmanager


@contextmanager
def progress(description: str, total: int | None, quiet: bool = False):
    """Yield an ``advance(n=1, **fields)`` callable."""
    if quiet:
        yield lambda n=1, **kw: None
        return
    if sys.stderr.isatty():
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      TimeRemainingColumn(), transient=False, console=None) as p:
            task = p.add_task(description, total=total)
            yield lambda n=1, **kw: p.update(task, advance=n)
        return
    state = {"done": 0}

    def advance(n=1, **kw):
        state["done"] += n
        print(f"{description}: {state['done']}/{total if total is not None else '?'}", file=sys.stderr, flush=True)

    yield advance
