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


# what a path error means to whoever typed the path (OSError.strerror is the C library's wording)
_PATH_ERRORS = {FileNotFoundError: "no such file or folder", NotADirectoryError: "not a folder (it, or a folder "
                "above it, is a file)", IsADirectoryError: "is a folder, not a file", FileExistsError: "exists "
                "already (a file where a folder is wanted?)", PermissionError: "permission denied"}


def path_error(e: OSError) -> tuple[str, bool]:
    """(one line naming the path and what is wrong with it, whether it is the input's fault: a path that is not
    there, a file where a folder is wanted, ... as against a full disk)."""
    why = next((text for kind, text in _PATH_ERRORS.items() if isinstance(e, kind)), None)
    where = e.filename if e.filename is not None else ""
    if e.filename2 is not None:
        where = f"{where} -> {e.filename2}"
    text = why or e.strerror or str(e)
    return (f"{where}: {text}" if where else text), why is not None


def require(module: str, extra: str, what: str = ""):
    """Import an optional module or raise MissingExtra naming the extra."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as e:  # pragma: no cover - exercised in tests by a missing module name
        raise MissingExtra(extra, module, what) from e
