"""Matterport3DSimulator connectivity graphs: ``connectivity/<scan>_connectivity.json``.

An array, one entry per panorama of the scan: ``image_id`` (the skybox file prefix), ``pose`` (16 numbers, a
row-major 4x4 from the panorama frame (x right, y down, z towards skybox face 3) to the world, Z up, metres),
``included`` (excluded panoramas are duplicates the simulator never uses), ``visible`` and ``unobstructed`` (one
bool per entry of the array: line of sight, navigable edge) and ``height`` (camera height above the floor).

:func:`read_connectivity` reads a file; a broken entry (no image id, a pose that is not 16 finite numbers or not a
rigid transform, lists of the wrong length) becomes an :class:`~ltrrie.core.errors.InputError` naming the file, the
entry and its panorama, while the other entries still load. A file that is not a JSON array is an error as a whole.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from ltrrie.core.errors import InputError
from ltrrie.core.io import json_error

ROTATION_TOLERANCE = 1e-3  # |R^T R - I| and |det R - 1|; the released poses are orthonormal to about 1e-6


def connectivity_file(folder, scan: str) -> Path:
    return Path(folder) / f"{scan}_connectivity.json"


@dataclass
class Panorama:
    """One connectivity entry. ``index`` is its position in the array (what ``visible``/``unobstructed`` of the
    other entries refer to)."""

    image_id: str
    index: int
    pose: np.ndarray  # (4, 4) panorama frame -> world
    included: bool
    visible: list = field(default_factory=list)
    unobstructed: list = field(default_factory=list)
    height: Optional[float] = None

    @property
    def position(self) -> np.ndarray:
        return self.pose[:3, 3].copy()

    @property
    def floor_z(self) -> Optional[float]:
        """z of the floor under the camera (position minus ``height``), when the height is given."""
        return None if self.height is None else float(self.pose[2, 3] - self.height)


@dataclass
class Connectivity:
    path: Path
    panoramas: list  # every entry that read cleanly, in file order (excluded ones too)
    errors: list  # InputError per broken entry
    size: int  # entries in the file

    def included(self) -> list:
        return [p for p in self.panoramas if p.included]

    def by_id(self) -> dict:
        return {p.image_id: p for p in self.panoramas}

    def neighbours(self, pano: Panorama, kind: str = "unobstructed") -> list:
        """The image ids of the entries ``pano`` has ``kind`` (unobstructed | visible) edges to."""
        ids = {p.index: p.image_id for p in self.panoramas}
        flags = getattr(pano, kind)
        return [ids[j] for j, f in enumerate(flags) if f and j in ids and j != pano.index]


def parse_pose(values, path, what: str) -> np.ndarray:
    """A 4x4 rigid transform from 16 row-major numbers; InputError (``what`` names the entry) when they are not."""
    if not isinstance(values, list):
        raise InputError(path, f"{what}: pose is {type(values).__name__}, expected a list of 16 numbers")
    if len(values) != 16:
        raise InputError(path, f"{what}: pose has {len(values)} numbers, expected 16 (a row-major 4x4)")
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
        bad = next(v for v in values if not (isinstance(v, (int, float)) and not isinstance(v, bool)
                                             and math.isfinite(v)))
        raise InputError(path, f"{what}: pose holds {bad!r}, expected 16 finite numbers")
    T = np.asarray(values, dtype=np.float64).reshape(4, 4)
    if np.abs(T[3] - [0, 0, 0, 1]).max() > ROTATION_TOLERANCE:
        raise InputError(path, f"{what}: pose's last row is {T[3].tolist()}, expected [0, 0, 0, 1]")
    R = T[:3, :3]
    ortho = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if ortho > ROTATION_TOLERANCE or abs(det - 1.0) > ROTATION_TOLERANCE:
        raise InputError(path, f"{what}: pose's 3x3 part is not a rotation (|R^T R - I| = {ortho:.3g}, "
                               f"det = {det:.4g})")
    return T


def _flags(value, n: int, name: str, path, what: str) -> list:
    if value is None:
        return []
    if not isinstance(value, list) or not all(isinstance(v, bool) for v in value):
        raise InputError(path, f"{what}: {name} should be a list of true/false")
    if len(value) != n:
        raise InputError(path, f"{what}: {name} has {len(value)} entries, the file has {n} panoramas")
    return list(value)


def _entry(e, k: int, n: int, path) -> Panorama:
    if not isinstance(e, dict):
        raise InputError(path, f"entry {k}: {type(e).__name__}, expected an object")
    pid = e.get("image_id")
    if not isinstance(pid, str) or not pid:
        raise InputError(path, f"entry {k}: no image_id")
    what = f"entry {k} (panorama {pid})"
    if "pose" not in e:
        raise InputError(path, f"{what}: no pose")
    pose = parse_pose(e["pose"], path, what)
    included = e.get("included", True)
    if not isinstance(included, bool):
        raise InputError(path, f"{what}: included is {included!r}, expected true or false")
    height = e.get("height")
    if height is not None and not (isinstance(height, (int, float)) and not isinstance(height, bool)
                                   and math.isfinite(height)):
        raise InputError(path, f"{what}: height is {height!r}, expected a number")
    return Panorama(image_id=pid, index=k, pose=pose, included=included,
                    visible=_flags(e.get("visible"), n, "visible", path, what),
                    unobstructed=_flags(e.get("unobstructed"), n, "unobstructed", path, what),
                    height=None if height is None else float(height))


def read_connectivity(path) -> Connectivity:
    """Every entry of a connectivity file; broken entries are in ``errors`` (the others load)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "connectivity file not found")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as e:
        raise InputError(path, f"not UTF-8 text (byte {e.start})") from None
    except json.JSONDecodeError as e:
        raise InputError(path, json_error(e), e.lineno) from None
    if not isinstance(data, list):
        raise InputError(path, f"a connectivity file is a JSON array of panoramas, this one is a {type(data).__name__}")
    panoramas, errors, seen = [], [], {}
    for k, e in enumerate(data):
        try:
            p = _entry(e, k, len(data), path)
        except InputError as err:
            errors.append(err)
            continue
        if p.image_id in seen:
            errors.append(InputError(path, f"entry {k} (panorama {p.image_id}): the image_id of entry "
                                           f"{seen[p.image_id]} again"))
            continue
        seen[p.image_id] = k
        panoramas.append(p)
    return Connectivity(path=path, panoramas=panoramas, errors=errors, size=len(data))


def connectivity_json(panoramas: list) -> list:
    """The JSON form (a list of dicts) of ``panoramas`` (Panorama records in index order), as the simulator's
    files write it."""
    out = []
    for p in panoramas:
        d = {"image_id": p.image_id, "pose": [float(x) for x in np.asarray(p.pose, float).reshape(-1)],
             "included": bool(p.included), "visible": [bool(x) for x in p.visible],
             "unobstructed": [bool(x) for x in p.unobstructed]}
        if p.height is not None:
            d["height"] = float(p.height)
        out.append(d)
    return out
