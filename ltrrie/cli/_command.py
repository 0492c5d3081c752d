"""What every command module's parser starts and ends with: the sub-parser, its positional inputs and its
``func``; the ``--json`` flag the commands that print results share; and the one form of every ``KEY=VALUE``
flag (``--set``, ``--options``)."""
from __future__ import annotations

from typing import Callable

ENV_INPUTS = (("build", "build folder"), ("env", "environment id (folder under BUILD/scenes/)"))  # one env's exports


def command(sub, name: str, run: Callable, help: str, *inputs: tuple, **parser_kw):
    """``ltrrie <name>``: a sub-parser of ``sub`` (``parser_kw``: description, epilog, ...) with the positional
    ``inputs`` ``(name, help)`` or ``(name, help, nargs)``, calling ``run(args)``; the command's flags are added to
    the parser returned."""
    p = sub.add_parser(name, help=help, **parser_kw)
    for arg, arg_help, *nargs in inputs:
        p.add_argument(arg, help=arg_help, **({"nargs": nargs[0]} if nargs else {}))
    p.set_defaults(func=run)
    return p


def add_json_flag(p, what: str) -> None:
    """``--json``: print ``what`` (e.g. "the manifest as JSON") instead of the lines for a reader."""
    p.add_argument("--json", action="store_true", help=f"print {what}")


def add_assignments(p, flag: str, help: str, metavar: str = "KEY=VALUE", dest=None) -> None:
    """``--set KEY=VALUE ...`` (or ``--options``): one or more items after the flag, and the flag repeatable
    (``--set a=1 b=2`` is ``--set a=1 --set b=2``); the items in the order given, a later key winning."""
    p.add_argument(flag, nargs="+", action="extend", default=[], metavar=metavar, dest=dest,
                   help=f"{help} (several after one flag, or the flag repeated)")


def out_folder(path, flag: str = "--out"):
    """An output folder given on the command line, checked before any work starts: an InputError naming the file
    when a file stands where the folder (or a folder above it) is to be; else the path."""
    from pathlib import Path

    from ltrrie.core.errors import InputError

    path = Path(path)
    for p in (path, *path.parents):
        if p.exists():
            if not p.is_dir():
                raise InputError(p, f"{flag}: exists and is not a folder")
            break
    return path
