"""The 3D points of an environment's structure-from-motion model, for lifting the boxes of views without depth.

``ltrrie ingest photos`` and ``ltrrie ingest colmap`` keep their COLMAP model in ``scenes/<env>/colmap/`` (in the
environment's world frame, images named ``<view_id>.jpg``). Each registered photo observes some of the model's
triangulated points: the pixels of those observations and their 3D points are what
:func:`ltrrie.geometry.lift.lift_points` lifts a box with.

Units: a model of unknown scale (``View.scale_known`` false) is in its own units; the lifting and association
tolerances are metric, so they are scaled by the model's units per metre, estimated from the cameras' height above
the floor of the points (the lowest dense layer under the cameras) against an assumed ``camera_height`` (metres).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from ltrrie.core.errors import InputError
from ltrrie.core.layout import COLMAP_MODEL_DIR
from ltrrie.geometry.lift import estimate_floor_z


@dataclass
class ModelPoints:
    """The observations of a model's registered images by view id, and where the model's floor and units are."""

    folder: Path
    observations: dict  # view id -> (uv (N, 2) pixels, xyz (N, 3) world, point ids (N,)): lift_points' order
    points: int  # 3D points in the model
    floor_z: Optional[float]  # world height of the floor of its points (model units), None when none is found
    unit: float  # model units per metre (1 when the scale is known)
    unit_estimated: bool  # the scale is unknown: ``unit`` is estimated from the cameras' height

    def of_view(self, view_id: str):
        return self.observations.get(view_id)


def model_folder(env_dir) -> Optional[Path]:
    folder = Path(env_dir) / COLMAP_MODEL_DIR
    return folder if (folder / "points3D.bin").exists() or (folder / "points3D.txt").exists() else None


def read_model_points(env_dir, views: dict, camera_height: float = 1.3) -> Optional[ModelPoints]:
    """The model of ``env_dir`` (None when it has none, or no 3D points), its observations for the views of
    ``views`` (view id -> View record), its floor and units. ``camera_height``: the cameras' assumed height above
    the floor (metres) where the scale is unknown."""
    folder = model_folder(env_dir)
    if folder is None:
        return None
    import pycolmap

    try:
        rec = pycolmap.Reconstruction(folder)
    except Exception as e:  # noqa: BLE001 - pycolmap raises plain RuntimeError / ValueError for damaged models
        raise InputError(folder, f"cannot read the COLMAP model kept by the ingest ({type(e).__name__}: {e}); "
                                 "ingest the photos again") from None
    if rec.num_points3D() == 0:
        return None
    ids = np.fromiter(rec.points3D.keys(), np.int64, rec.num_points3D())
    xyz = np.array([rec.points3D[int(i)].xyz for i in ids], dtype=np.float64).reshape(-1, 3)
    order = np.argsort(ids)
    ids, xyz = ids[order], xyz[order]
    obs = {}
    for im in rec.images.values():
        view_id = Path(im.name).stem
        if view_id not in views or not im.has_pose:
            continue
        pts = [(p.xy[0], p.xy[1], p.point3D_id) for p in im.points2D if p.has_point3D()]
        if not pts:
            continue
        a = np.array(pts, dtype=np.float64)
        pid = a[:, 2].astype(np.int64)
        obs[view_id] = (a[:, :2], xyz[np.searchsorted(ids, pid)], pid)
    if not obs:
        return None
    scale_known = all(views[v].scale_known for v in obs)
    cam_z = float(np.median([np.asarray(views[v].camera_to_world)[2][3] for v in obs]))
    z = xyz[:, 2]
    if scale_known:
        floor, unit = estimate_floor_z(z, cam_z), 1.0
    else:  # the lowest points first guess the units, the floor's layer found with them gives them
        low = cam_z - float(np.percentile(z, 1))
        guess = low / camera_height if low > 0 else 1.0
        floor = estimate_floor_z(z, cam_z, bin_size=0.02 * guess, below=0.3 * guess)
        unit = (cam_z - floor) / camera_height if floor is not None else guess
    return ModelPoints(folder, obs, len(ids), floor, float(unit), not scale_known)
