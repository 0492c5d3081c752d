"""Where numba keeps its compiled kernels, when neither of its own places can be written.

numba caches a ``cache=True`` kernel beside its source (``__pycache__``) or, where that folder is read-only (a
system-wide or container install), in the user's cache folder (``$XDG_CACHE_HOME/numba``, ``~/.cache/numba``). With
both read-only (a read-only image with no home, a locked-down service account) it refuses to import the module at all
("cannot cache function ...: no locator available"), and every stage that has kernels fails. :func:`ensure` then
points ``NUMBA_CACHE_DIR`` at a folder of this user under the system's temporary folder, so the kernels compile (once
a process, or once while that folder lasts) instead. A ``NUMBA_CACHE_DIR`` set by the user is left as it is. No numba
import here: the check is a few ``stat`` calls, at the package's import."""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path


def _writable(folder: Path) -> bool:
    """``folder`` can be written, or created inside its nearest existing parent."""
    for f in (folder, *folder.parents):
        if f.exists():
            return f.is_dir() and os.access(f, os.W_OK | os.X_OK)
    return False


def _user_cache() -> Path | None:
    try:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    except (RuntimeError, KeyError):  # no home to be found
        return None
    return base / "numba" if base.is_absolute() else None


def ensure(package_dir: Path | None = None) -> str | None:
    """Set ``NUMBA_CACHE_DIR`` (returned) where numba could cache nowhere; None where it can, or the user chose."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    package_dir = Path(package_dir or Path(__file__).resolve().parents[1])  # ltrrie/
    user = _user_cache()
    if _writable(package_dir / "__pycache__") or (user is not None and _writable(user)):
        return None
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    folder = str(Path(tempfile.gettempdir()) / f"ltrrie-numba-cache-{uid}")
    os.environ["NUMBA_CACHE_DIR"] = folder
    if "numba" in sys.modules:  # already imported: its configuration was read then
        sys.modules["numba"].config.CACHE_DIR = folder
    return folder
