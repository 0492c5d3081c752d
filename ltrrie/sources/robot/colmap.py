"""``ltrrie ingest colmap``: an environment from an existing COLMAP reconstruction and its images.

Registered images become views: intrinsics from the camera, ``camera_to_world`` the inverse of COLMAP's
``cam_from_world`` (same OpenCV axes and pixel convention as ltrrie, so nothing else changes). Cameras that are not
pinhole (SIMPLE_RADIAL, OPENCV, ...) are undistorted first with COLMAP's undistorter, so every view is an honest
pinhole image; a perspective camera whose distortion parameters are all zero is a pinhole camera already, taken as
PINHOLE with its images as they are (the undistorter leaves such a camera under its model). A camera that is still not
a pinhole one after that (a fisheye model without distortion, ...) is an :class:`InputError`. Scale: metric when
``scale`` is given (metres per model unit) or the model was written by ``ltrrie export-colmap`` with known scale;
otherwise ``View.scale_known`` is false. The model (undistorted, scaled, its images named ``<view_id>.jpg``) is
kept in ``scenes/<env>/colmap/``: its 3D points, where it has any, place the boxes of the views in 3D
(:mod:`ltrrie.stages.model_points`).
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
# perspective models that are a pinhole when their distortion (extra) parameters are all zero; fisheye and
# equirectangular models are not, whatever their parameters
ZERO_DISTORTION_PINHOLE_MODELS = {"SIMPLE_RADIAL", "RADIAL", "OPENCV", "FULL_OPENCV", "FOV", "SIMPLE_DIVISION",
                                  "DIVISION"}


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
    check_binary_model(model_dir)
    try:
        return pycolmap.Reconstruction(model_dir), model_dir
    except Exception as e:  # noqa: BLE001 - pycolmap raises plain RuntimeError / ValueError for damaged models
        raise InputError(model_dir, f"cannot read the COLMAP model ({type(e).__name__}: {e})") from None


def _num_params(model_id: int) -> Optional[int]:
    """The parameter count of COLMAP camera model ``model_id`` (pycolmap's models), None for an unknown id."""
    import pycolmap

    try:
        model = pycolmap.CameraModelId(model_id)
        if model == pycolmap.CameraModelId.INVALID:
            return None
        return len(pycolmap.Camera.create_from_model_id(1, model, 1.0, 1, 1).params)
    except Exception:  # noqa: BLE001 - not a model id pycolmap knows
        return None


def check_binary_model(model_dir: Path) -> None:
    """The binary model files' records walked as COLMAP's binary format lays them out (cameras.bin, images.bin,
    points3D.bin): a file that ends before its last record or goes on after it is an InputError naming it. COLMAP's
    reader does not check: a cameras.bin cut inside a camera's parameters loads with the missing ones made up (a
    principal point cy equal to cx, say), and the views would get those intrinsics."""
    import struct

    def walk(name: str, record) -> None:
        path = model_dir / name
        if not path.exists():
            return
        data = path.read_bytes()
        n = i = 0
        try:
            (n,) = struct.unpack_from("<Q", data, 0)
            pos = 8
            for i in range(n):
                pos = record(data, pos, i)
        except struct.error:
            where = f"inside record {i + 1} of {n}" if len(data) >= 8 else "before its record count"
            raise InputError(path, f"truncated: it ends {where} (a copy cut off?)") from None
        if pos != len(data):
            raise InputError(path, f"damaged: {len(data) - pos} bytes after its {n} records" if pos < len(data)
                             else f"truncated: it ends inside record {n} of {n} (a copy cut off?)")

    def camera(data: bytes, pos: int, i: int) -> int:
        _, model_id, _, _ = struct.unpack_from("<iiQQ", data, pos)
        k = _num_params(model_id)
        if k is None:
            raise InputError(model_dir / "cameras.bin", f"camera record {i + 1}: unknown camera model id {model_id}")
        struct.unpack_from(f"<{k}d", data, pos + 24)
        return pos + 24 + 8 * k

    def image(data: bytes, pos: int, i: int) -> int:
        struct.unpack_from("<I7dI", data, pos)
        end = data.find(b"\0", pos + 64)
        if end < 0:
            raise struct.error("no end to the image name")
        (n2d,) = struct.unpack_from("<Q", data, end + 1)
        pos = end + 9 + 24 * n2d
        if pos > len(data):
            raise struct.error("the image's points run past the end")
        return pos

    def point(data: bytes, pos: int, i: int) -> int:
        (track,) = struct.unpack_from("<Q", data, pos + 43)
        pos += 51 + 8 * track
        if pos > len(data):
            raise struct.error("the point's track runs past the end")
        return pos

    walk("cameras.bin", camera)
    walk("images.bin", image)
    walk("points3D.bin", point)


def project_name(model_dir: Path) -> str:
    """The project folder's name for DIR/sparse/0 or DIR/sparse, else the model folder's."""
    parts = model_dir.resolve().parts
    if len(parts) >= 3 and parts[-2] == "sparse":
        return parts[-3]
    if len(parts) >= 2 and parts[-1] == "sparse":
        return parts[-2]
    return parts[-1]


def pinhole_params(cam) -> Optional[tuple[float, float, float, float]]:
    """(fx, fy, cx, cy) of a pinhole camera: PINHOLE, SIMPLE_PINHOLE, or a perspective model with zero distortion
    (SIMPLE_RADIAL f,cx,cy,k with k = 0, OPENCV fx,fy,cx,cy,k1,k2,p1,p2 with k1..p2 = 0, ...: parameter order as
    pycolmap gives it); None for a camera that needs undistorting (or that no undistorting makes pinhole)."""
    name, p = cam.model.name, np.asarray(cam.params, dtype=float)
    if name not in PINHOLE_MODELS:
        extra = p[list(cam.extra_params_idxs())]
        if name not in ZERO_DISTORTION_PINHOLE_MODELS or np.any(extra != 0):  # a NaN counts as distortion
            return None
    f = [float(p[i]) for i in cam.focal_length_idxs()]
    fx, fy = (f[0], f[0]) if len(f) == 1 else f
    cx, cy = (float(p[i]) for i in cam.principal_point_idxs())
    return fx, fy, cx, cy


def cameras_file(model_dir: Path) -> Path:
    """The cameras file pycolmap reads in ``model_dir`` (binary before text, as COLMAP does)."""
    return model_dir / "cameras.bin" if (model_dir / "cameras.bin").exists() else model_dir / "cameras.txt"


def camera_intrinsics(cam, model_file=None) -> dict:
    """The pinhole intrinsics of ``cam``; :class:`InputError` naming ``model_file`` (the cameras file the camera
    came from) and the camera if it is not a pinhole camera (see :func:`pinhole_params`)."""
    pp = pinhole_params(cam)
    if pp is None:
        params = ", ".join(f"{x:g}" for x in cam.params)
        raise InputError(model_file or "COLMAP model",
                         f"camera {cam.camera_id} is {cam.model.name} ({cam.params_info}: {params}), not a pinhole "
                         f"camera, and COLMAP's undistorter left it so (it leaves a camera whose distortion "
                         f"parameters are all zero, or that has none, under its model); ltrrie needs pinhole images")
    fx, fy, cx, cy = pp
    return {"width": int(cam.width), "height": int(cam.height), "fx": fx, "fy": fy, "cx": cx, "cy": cy}


def to_pinhole(rec) -> None:
    """Turn the cameras of ``rec`` that are pinhole cameras under another model (zero distortion) into PINHOLE."""
    import pycolmap

    for cam in rec.cameras.values():
        if cam.model.name not in PINHOLE_MODELS and (pp := pinhole_params(cam)) is not None:
            cam.model = pycolmap.CameraModelId.PINHOLE
            cam.params = list(pp)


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


MISSING_IMAGE = "image file missing or unreadable"  # a registered image left out (write_views' dropped reason)


def write_views(rec, images_dir: Path, writer: EnvWriter, *, scale: Optional[float], scale_known: bool,
                renderer: str, model_file=None) -> tuple[dict, list]:
    """Add a view per registered image in image id order (export-colmap's view order, COLMAP's import order);
    returns ({image name: view id}, [dropped]). An image file that is missing or unreadable is left out (dropped,
    with its reason: a model whose images were culled afterwards keeps the rest); none readable at all is an error
    naming the folder. ``model_file``: the cameras file named by the error for a camera that is not pinhole."""
    names, dropped = {}, []
    unreadable: list[Path] = []
    s = 1.0 if scale is None else float(scale)
    for image in sorted(rec.images.values(), key=lambda im: im.image_id):
        if not image.has_pose:
            dropped.append({"image": image.name, "reason": "not registered by COLMAP"})
            continue
        cam = rec.cameras[image.camera_id]
        intr = camera_intrinsics(cam, model_file)
        path = images_dir / image.name
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR) if path.is_file() else None
        if bgr is None:
            unreadable.append(path)
            dropped.append({"image": image.name, "reason": MISSING_IMAGE})
            continue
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
    if unreadable and not names:
        raise InputError(images_dir, f"none of the COLMAP model's {len(unreadable)} registered images is readable "
                                     f"there (the first: {unreadable[0].name}): is it the model's images folder?")
    return names, dropped


def keep_model(rec, name_to_view: dict, env_root: Path, env_id: str, scale_known: bool) -> None:
    """Write the model, in the environment's world frame, into ``<env_root>/colmap/`` with its images named like
    the environment's (``<view_id>.jpg``), beside a marker saying whether its units are metres."""
    from ltrrie.core.io import write_json
    from ltrrie.core.layout import COLMAP_MODEL_DIR

    for im in rec.images.values():
        if im.name in name_to_view:
            im.name = f"{name_to_view[im.name]}.jpg"
    to_pinhole(rec)  # zero-distortion cameras, kept as the PINHOLE cameras their views are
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
        if any(pinhole_params(c) is None for c in rec.cameras.values()):
            notes.append(f"cameras {models} undistorted to PINHOLE with COLMAP's undistorter")
            rec, images_dir = undistort(model_dir, images_dir, Path(tmp))
        elif set(models) - PINHOLE_MODELS:
            notes.append(f"cameras {models} have no distortion: taken as PINHOLE, their images as they are")
        names, dropped = write_views(rec, images_dir, writer, scale=scale, scale_known=scale_known, renderer="colmap",
                                     model_file=cameras_file(model_dir))
        missing = [d["image"] for d in dropped if d["reason"] == MISSING_IMAGE]
        if missing:
            notes.append(f"{len(missing)} registered images are missing or unreadable in {src_images} and were left "
                         f"out: {', '.join(missing[:10])}{' ...' if len(missing) > 10 else ''}")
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
