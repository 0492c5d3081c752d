"""Errors a user can act on: which file, which line, what was expected."""
from __future__ import annotations

from typing import Optional


class LtrrieError(Exception):
    """Base class; the CLI prints these without a traceback."""


class InputError(LtrrieError):
    """Bad input data: names the file, the line (when there is one) and what was wrong."""

    def __init__(self, path, reason: str, line: Optional[int] = None):
        self.path = str(path)
        self.line = line
        self.reason = reason
        where = self.path if line is None else f"{self.path}:{line}"
        super().__init__(f"{where}: {reason}")

    def to_dict(self) -> dict:
        return {"file": self.path, "line": self.line, "reason": self.reason}


class MissingExtra(LtrrieError):
    def __init__(self, extra: str, module: str, what: str = ""):
        self.extra = extra
        msg = f"{what + ' needs' if what else 'this needs'} the '{extra}' extra (module '{module}' is not installed): pip install 'ltrrie[{extra}]'"
        super().__init__(msg)


def require(module: str, extra: str, what: str = ""):
    """Import an optional module or raise MissingExtra naming the extra."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as e:  # pragma: no cover - exercised in tests by a missing module name
        raise MissingExtra(extra, module, what) from e
