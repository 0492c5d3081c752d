"""A plug-in installed the way a package installs one: a ``.dist-info`` with an ``entry_points.txt`` on
``sys.path``, so the registries (``ltrrie.core.plugins``) find it by name through importlib.metadata."""
from __future__ import annotations

from pathlib import Path


def install_plugin(folder, group: str, name: str, module: str, attr: str, source: str, monkeypatch) -> Path:
    """Write ``module.py`` (``source``) and its dist-info under ``folder`` (entry point ``name = module:attr`` of
    ``group``) and put ``folder`` first on sys.path for the test (in this process: stage commands with one worker
    run their environments here)."""
    folder = Path(folder)
    info = folder / f"{module}-0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {module.replace('_', '-')}\nVersion: 0\n")
    (info / "entry_points.txt").write_text(f"[{group}]\n{name} = {module}:{attr}\n")
    (folder / f"{module}.py").write_text(source)
    monkeypatch.syspath_prepend(str(folder))
    return folder
