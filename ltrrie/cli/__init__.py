"""The ``ltrrie`` command. Sub-commands are the other modules of this package, one each, found automatically:
a module defines ``register(subparsers)`` that adds its parser(s) with ``func`` (``_command.command``; the stage
commands over a build's environments: ``_per_env.stage_command``); ``func(args)`` returns an exit code (0 ok, 1
something failed or an extra is missing, 2 bad usage or input: an LtrrieError, or a path that is not there or not
a folder, printed as one line). Modules named ``_*`` are the commands' shared helpers."""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from ltrrie import __version__
from ltrrie.core.errors import LtrrieError, MissingExtra, path_error


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ltrrie",
        description="Build LTRRIE-FC-style datasets: scenes -> viewpoints -> views -> detections -> pairs -> "
        "annotations -> splits and exports.",
    )
    parser.add_argument("--version", action="version", version=f"ltrrie {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{__name__}.{info.name}")
        mod.register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        rc = args.func(args)
    except LtrrieError as e:
        print(f"ltrrie {args.command}: error: {e}", file=sys.stderr)
        return 1 if isinstance(e, MissingExtra) else 2  # a missing extra is not the input's fault
    except OSError as e:  # a path given that is not there, a file where a folder is wanted, ...: no traceback
        text, bad_input = path_error(e)
        print(f"ltrrie {args.command}: error: {text}", file=sys.stderr)
        return 2 if bad_input else 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
