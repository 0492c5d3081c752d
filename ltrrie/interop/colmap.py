"""``ltrrie export-colmap``: the views of an environment as a COLMAP project, written with pycolmap.

DIR/
  images/<view_id>.jpg        the views' images (copied)
  sparse/0/                   cameras, images, rigs, frames, points3D (.bin; and .txt with ``text=True``)
  ltrrie_export.json          env id, scale (metric), view ids: read by ``ltrrie ingest colmap``

Cameras are PINHOLE, one per distinct intrinsics. Images hold COLMAP's ``cam_from_world`` (world -> camera), the
inverse of the view's ``camera_to_world``; COLMAP and ltrrie share the OpenCV camera axes and the pixel
convention (pixel centres at +0.5), so fx, fy, cx, cy are copied unchanged. There are no 3D points.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from ltrrie.core.errors import InputError
from ltrrie.core.io import write_json
from ltrrie.core.layout import COLMAP_MARKER
from ltrrie.core.records import View
from ltrrie.dataset.export import read_env_views



def build_reconstruction(views: list[View]):
    """A pycolmap.Reconstruction of the views (image names ``<view_id>.jpg``)."""
    import pycolmap

    rec = pycolmap.Reconstruction()
    cam_ids: dict[tuple, int] = {}
    for image_id, v in enumerate(views, 1):
        i = v.intrinsics
        key = (i.width, i.height, i.fx, i.fy, i.cx, i.cy)
        if key not in cam_ids:
            cam_ids[key] = len(cam_ids) + 1
            rec.add_camera_with_trivial_rig(pycolmap.Camera(
                camera_id=cam_ids[key], model="PINHOLE", width=i.width, height=i.height,
                params=[i.fx, i.fy, i.cx, i.cy]))
        w2c = np.linalg.inv(np.asarray(v.camera_to_world, dtype=float))
        cam_from_world = pycolmap.Rigid3d(pycolmap.Rotation3d(w2c[:3, :3]), w2c[:3, 3])
        image = pycolmap.Image(name=f"{v.view_id}.jpg", camera_id=cam_ids[key], image_id=image_id)
        rec.add_image_with_trivial_frame(image, cam_from_world)
    return rec


def export_colmap(build, env_id: str, out, text: bool = False, copy_images: bool = True) -> dict:
    env, views = read_env_views(build, env_id)
    out = Path(out)
    sparse = out / "sparse" / "0"
    sparse.mkdir(parents=True, exist_ok=True)
    if copy_images:
        (out / "images").mkdir(parents=True, exist_ok=True)
        for v in views:
            src = env / v.image
            if not src.exists():
                raise InputError(src, f"image of view {v.view_id} not found")
            shutil.copyfile(src, out / "images" / f"{v.view_id}.jpg")
    rec = build_reconstruction(views)
    rec.write(sparse)
    if text:
        rec.write_text(sparse)
    scale_known = all(v.scale_known for v in views)
    write_json(out / COLMAP_MARKER, {"env_id": env_id, "model": "sparse/0", "images": "images",
                                     "scale_known": scale_known, "units": "metres" if scale_known else "unknown",
                                     "view_ids": [v.view_id for v in views]})
    return {"images": rec.num_images(), "cameras": rec.num_cameras(), "model": str(sparse)}
