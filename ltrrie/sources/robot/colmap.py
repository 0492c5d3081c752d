"""``ltrrie ingest colmap``: an environment from an existing COLMAP reconstruction and its images.

Registered images become views: intrinsics from the camera, ``camera_to_world`` the inverse of COLMAP's
``cam_from_world`` (same OpenCV axes and pixel convention as ltrrie, so nothing else changes). Cameras that are not
pinhole (SIMPLE_RADIAL, OPENCV, ...) are undistorted first with COLMAP's undistorter, so every view is an honest
pinhole image. Scale: metric when ``scale`` is given (metres per model unit) or the model was written by
``ltrrie export-colmap`` with known scale; otherwise ``View.scale_known`` is false. The model (undistorted, scaled,
its images named ``<view_id>.jpg``) is kept in ``scenes/<env>/colmap/``: its 3D points, where it has any, place the
boxes of the views in 3D (:mod:`ltrrie.stages.model_points`).
"""
from __future__ import annotations

import json
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from ltrrie.core.errors import InputError
from ltrrie.core.layout import COLMAP_MARKER
from ltrrie.sources.robot.ingester import Ingester
from ltrrie.sources.robot.options import ColmapOptions
from ltrrie.sources.robot.writer import EnvWriter, count_reasons

PINHOLE_MODELS = {"PINHOLE", "SIMPLE_PINHOLE"}


@contextmanager
def colmap_log(verbose: bool = False, quiet: bool = False):
    """COLMAP's INFO log is thousands of lines: only warnings and errors unless ``verbose``; ``quiet`` (and not
    ``verbose``): errors only (its warnings, e.g. an image it could not register, are counted in the report's
    ``dropped`` anyway)."""
    import pycolmap

    level = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = 0 if verbose else 2 if quiet else 1
    try:
        yield
    finally:
        pycolmap.logging.minloglevel = level


def read_model(model_dir):
    import pycolmap

    model_dir = Path(model_dir)
    if not model_dir.is_dir():
        raise InputError(model_dir, "COLMAP model folder not found")
    # accept a project folder too: DIR/sparse/0 (export-colmap, COLMAP's GUI) or DIR/sparse
    for cand in (model_dir, model_dir / "sparse" / "0", model_dir / "sparse", model_dir / "0"):
        if (cand / "cameras.bin").exists() or (cand / "cameras.txt").exists():
            model_dir = cand
            break
    else:
        raise InputError(model_dir, "not a COLMAP model: no cameras.bin or cameras.txt "
                                    "(looked in the folder, sparse/0 and sparse)")
    try:
        return pycolmap.Reconstruction(model_dir), model_dir
    except Exception as e:  # noqa: BLE001 - pycolmap raises plain RuntimeError / ValueError for damaged models
        raise InputError(model_dir, f"cannot read the COLMAP model ({type(e).__name__}: {e})") from None


def project_name(model_dir: Path) -> str:
    """The project folder's name for DIR/sparse/0 or DIR/sparse, else the model folder's."""
    parts = model_dir.resolve().parts
    if len(parts) >= 3 and parts[-2] == "sparse":
        return parts[-3]
    if len(parts) >= 2 and parts[-1] == "sparse":
        return parts[-2]
    return parts[-1]


def camera_intrinsics(cam) -> dict:
    name = cam.model.name
    p = list(cam.params)
    if name == "PINHOLE":
        fx, fy, cx, cy = p[:4]
    elif name == "SIMPLE_PINHOLE":
        fx = fy = p[0]
        cx, cy = p[1], p[2]
    else:
        raise ValueError(f"camera {cam.camera_id} is {name}, not a pinhole model")
    return {"width": int(cam.width), "height": int(cam.height), "fx": float(fx), "fy": float(fy),
            "cx": float(cx), "cy": float(cy)}


def undistort(rec_dir: Path, images_dir: Path, work: Path):
    """COLMAP's undistorter: returns (pinhole reconstruction, its images folder). The undistorted images keep the
    photos' size, focal length and principal point (COLMAP's own choice crops to the pixels every photo has: a
    320x240 photo of a camera without distortion came out 319x239); a lens that bends the edges a lot loses them
    or gets blank corners."""
    import pycolmap

    same_size = pycolmap.UndistortCameraOptions()
    same_size.min_scale = same_size.max_scale = 1.0
    pycolmap.undistort_images(output_path=work, input_path=rec_dir, image_path=images_dir, output_type="COLMAP",
                              undistort_options=same_size)
    return pycolmap.Reconstruction(work / "sparse"), work / "images"


def export_marker(model_dir: Path) -> Optional[dict]:
    """The ``ltrrie_export.json`` written by export-colmap beside (or above) the model, if any."""
    for d in (model_dir, model_dir.parent, model_dir.parent.parent):
        f = d / COLMAP_MARKER
        if f.exists():
            try:
                return json.loads(f.read_text())
            except json.JSONDecodeError:
                return None
    return None


def write_views(rec, images_dir: Path, writer: EnvWriter, *, scale: Optional[float], scale_known: bool,
                renderer: str) -> tuple[dict, list]:
    """Add a view per registered image in image id order (export-colmap's view order, COLMAP's import order);
    returns ({image name: view id}, [dropped])."""
    names, dropped = {}, []
    s = 1.0 if scale is None else float(scale)
    for image in sorted(rec.images.values(), key=lambda im: im.image_id):
        if not image.has_pose:
            dropped.append({"image": image.name, "reason": "not registered by COLMAP"})
            continue
        cam = rec.cameras[image.camera_id]
        intr = camera_intrinsics(cam)
        path = images_dir / image.name
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise InputError(path, f"image {image.name} of the COLMAP model is missing or unreadable")
        if bgr.shape[:2] != (intr["height"], intr["width"]):
            raise InputError(path, f"image is {bgr.shape[1]}x{bgr.shape[0]}, its COLMAP camera {cam.camera_id} "
                                   f"says {intr['width']}x{intr['height']}")
        w2c = np.eye(4)
        w2c[:3, :4] = image.cam_from_world().matrix()
        c2w = np.linalg.inv(w2c)
        c2w[:3, 3] *= s
        v = writer.add_view(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), intr, c2w, scale_known=scale_known,
                            renderer=renderer)
        names[image.name] = v.view_id
    return names, dropped


def keep_model(rec, name_to_view: dict, env_root: Path, env_id: str, scale_known: bool) -> None:
    """Write the model, in the environment's world frame, into ``<env_root>/colmap/`` with its images named like
    the environment's (``<view_id>.jpg``), beside a marker saying whether its units are metres."""
    from ltrrie.core.io import write_json
    from ltrrie.core.layout import COLMAP_MODEL_DIR

    for im in rec.images.values():
        if im.name in name_to_view:
            im.name = f"{name_to_view[im.name]}.jpg"
    kept = env_root / COLMAP_MODEL_DIR
    kept.mkdir()
    rec.write(kept)
    write_json(kept / COLMAP_MARKER, {"env_id": env_id, "model": ".", "images": "../images",
                                      "scale_known": scale_known, "units": "metres" if scale_known else "unknown"})


def ingest_colmap(model_dir, images_dir, build, env_id: str, scale: Optional[float] = None,
                  overwrite: bool = False, quiet: bool = False) -> Path:
    rec, model_dir = read_model(model_dir)
    images_dir = src_images = Path(images_dir)
    if not images_dir.is_dir():
        raise InputError(images_dir, "images folder not found")
    if rec.num_reg_images() == 0:
        raise InputError(model_dir, "the COLMAP model has no registered images")
    marker = export_marker(model_dir)
    scale_known = scale is not None or bool(marker and marker.get("scale_known"))
    notes = []
    models = sorted({c.model.name for c in rec.cameras.values()})
    with (EnvWriter(build, env_id, overwrite=overwrite, view_prefix="image") as writer,
          tempfile.TemporaryDirectory() as tmp, colmap_log(quiet=quiet)):
        if set(models) - PINHOLE_MODELS:
            notes.append(f"cameras {models} undistorted to PINHOLE with COLMAP's undistorter")
            rec, images_dir = undistort(model_dir, images_dir, Path(tmp))
        names, dropped = write_views(rec, images_dir, writer, scale=scale, scale_known=scale_known, renderer="colmap")
        if scale is not None:
            import pycolmap

            rec.transform(pycolmap.Sim3d(float(scale), pycolmap.Rotation3d(np.eye(3)), np.zeros(3)))
        keep_model(rec, names, writer.root, env_id, scale_known)
        report = {"source": str(model_dir.resolve()), "images": str(src_images.resolve()),
                  "camera_models": models, "scale": scale, "scale_known": scale_known,
                  "image_to_view": names, "dropped": dropped,
                  "dropped_by_reason": count_reasons(d["reason"] for d in dropped),
                  "notes": notes}
        world = ("world: frame of the COLMAP model" + (" (metres)" if scale_known else " (scale unknown)"))
        return writer.finish(scene_id=project_name(model_dir),
                             files={"colmap_model": model_dir.resolve(), "images": src_images.resolve()},
                             world_frame=world, report=report)


class ColmapIngester(Ingester):
    """``ltrrie ingest colmap``: an environment from an existing COLMAP model and the images it names."""

    name = "colmap"
    Options = ColmapOptions

    def ingest(self, source, build, env_id: str, images=None, overwrite: bool = False, quiet: bool = True) -> Path:
        if not images:
            raise InputError(source, "a colmap source needs 'images': the folder of the images the model names")
        return ingest_colmap(source, images, build, env_id, scale=self.options.scale, overwrite=overwrite,
                             quiet=quiet)
