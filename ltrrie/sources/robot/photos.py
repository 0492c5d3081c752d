"""``ltrrie ingest photos``: an environment from a folder of photos, posed with pycolmap on the CPU.

SIFT features -> exhaustive matching (sequential for long, ordered sets) -> incremental mapping; the largest
model is kept. The model is turned so that the photos' up is world +Z (people and robots hold cameras without
roll, so the cameras' right axes are level whatever their pitch, which makes the world Z-up like every other ltrrie
environment: :func:`upright_rotation`), scaled by
``scale`` when given (metres per model unit; otherwise ``View.scale_known`` is false), undistorted to PINHOLE,
and kept beside the views in ``scenes/<env>/colmap/`` with image names matching ``images/<view_id>.jpg``.
"""
from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from ltrrie.core.errors import InputError
from ltrrie.sources.robot.colmap import PINHOLE_MODELS, colmap_log, keep_model, undistort, write_views
from ltrrie.sources.robot.ingester import Ingester
from ltrrie.sources.robot.options import PhotosOptions
from ltrrie.sources.robot.writer import EnvWriter, count_reasons

PHOTO_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp"}
EXHAUSTIVE_MAX = 120  # more photos than this: sequential matching (photos in capture order)


def list_photos(folder: Path) -> list[str]:
    names, _ = find_photos(folder)
    return names


def find_photos(folder: Path) -> tuple[list[str], dict[str, int]]:
    """The photos under ``folder`` (paths relative to it, sorted) and the other files it holds by suffix (e.g.
    ``.heic``, which OpenCV and COLMAP do not read: convert them to JPEG), hidden files left out."""
    if not folder.is_dir():
        raise InputError(folder, "photo folder not found")
    names, others = [], {}
    for p in folder.rglob("*"):
        if not p.is_file() or p.name.startswith("."):
            continue
        if p.suffix.lower() in PHOTO_SUFFIXES:
            names.append(p.relative_to(folder).as_posix())
        else:
            suffix = p.suffix.lower() or "(none)"
            others[suffix] = others.get(suffix, 0) + 1
    names.sort()
    if len(names) < 3:
        also = f"; also there: {_suffixes(others)}" if others else ""
        raise InputError(folder, f"found {len(names)} photos ({', '.join(sorted(PHOTO_SUFFIXES))}){also}; "
                                 "posing needs at least 3 overlapping photos")
    return names, dict(sorted(others.items()))


def _suffixes(counts: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def photo_sizes(photo_dir: Path, names: list[str]) -> tuple[dict[str, tuple[int, int]], list[str]]:
    """Each readable photo's (height, width), and the names OpenCV cannot read (an empty or damaged file, another
    format under a photo's suffix)."""
    sizes, unreadable = {}, []
    for n in names:
        img = cv2.imread(str(photo_dir / n), cv2.IMREAD_UNCHANGED)
        if img is None:
            unreadable.append(n)
        else:
            sizes[n] = img.shape[:2]
    return sizes, unreadable


def upright_rotation(rec) -> np.ndarray:
    """Rotation taking the photos' up to +Z: the direction square to every camera's right axis (image +x: level
    for a camera held without roll, whatever its pitch) where the right axes fan out over the headings, else the
    mean camera up (image -y, tilted by the cameras' mean pitch)."""
    ups, rights = [], []
    for im in rec.images.values():
        if im.has_pose:
            R_w2c = im.cam_from_world().rotation.matrix()
            ups.append(-R_w2c.T[:, 1])
            rights.append(R_w2c.T[:, 0])
    up = np.mean(ups, axis=0)
    X = np.asarray(rights)
    w, V = np.linalg.eigh(X.T @ X / len(X))
    if w[1] > 0.01 and w[0] < 0.2 * w[1]:  # headings over 10 degrees or more apart, cameras without much roll
        up = V[:, 0] * (1.0 if V[:, 0] @ up >= 0 else -1.0)
    n = np.linalg.norm(up)
    if n < 1e-6:
        return np.eye(3)
    up /= n
    z = np.array([0.0, 0.0, 1.0])
    v, c = np.cross(up, z), float(up @ z)
    if np.linalg.norm(v) < 1e-9:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx * (1.0 / (1.0 + c))


def pose_photos(photo_dir: Path, names: list[str], work: Path, *, matcher: str = "auto",
                camera_model: str = "SIMPLE_RADIAL", num_threads: int = -1, mapping_threads: int = 1,
                max_features: int = 8192, max_image_size: int = 3200, seed: int = 0,
                sizes: Optional[dict] = None):
    """Run COLMAP; returns (largest reconstruction, stats). The same photos give the same model with any
    ``num_threads`` (extraction, matching); COLMAP's mapping is reproducible with ``mapping_threads`` 1 only.
    ``sizes``: the photos' sizes where :func:`photo_sizes` has read them (else read here; an unreadable photo is
    an error naming it)."""
    import pycolmap

    pycolmap.set_random_seed(seed)
    db = work / "database.db"
    if sizes is None:
        sizes, unreadable = photo_sizes(photo_dir, names)
        if unreadable:
            raise InputError(photo_dir / unreadable[0], "not a readable image")
    sizes = {sizes[n] for n in names}
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = camera_model
    camera_mode = pycolmap.CameraMode.SINGLE if len(sizes) == 1 else pycolmap.CameraMode.AUTO
    # The photos go into the database first, in name order: extraction threads would add them in the order they
    # finish, and the image ids order matching and mapping (the same photos registered 3 or 8 run to run).
    db.touch()
    pycolmap.import_images(db, photo_dir, camera_mode=camera_mode, image_names=names, options=reader)
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = num_threads
    extraction.use_gpu = False
    extraction.max_image_size = max_image_size
    extraction.sift.max_num_features = max_features
    pycolmap.extract_features(db, photo_dir, image_names=names, camera_mode=camera_mode, reader_options=reader,
                              extraction_options=extraction, device=pycolmap.Device.cpu)
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = num_threads
    matching.use_gpu = False
    verification = pycolmap.TwoViewGeometryOptions()
    verification.ransac.random_seed = seed  # seeded per pair: unseeded, each thread's generator depends on scheduling
    if matcher == "auto":
        matcher = "exhaustive" if len(names) <= EXHAUSTIVE_MAX else "sequential"
    if matcher == "exhaustive":
        pycolmap.match_exhaustive(db, matching_options=matching, verification_options=verification,
                                  device=pycolmap.Device.cpu)
    elif matcher == "sequential":
        pycolmap.match_sequential(db, matching_options=matching, verification_options=verification,
                                  device=pycolmap.Device.cpu)
    else:
        raise InputError("--matcher", f"unknown matcher {matcher!r} (auto, exhaustive, sequential)")
    opts = pycolmap.IncrementalPipelineOptions()
    opts.num_threads = mapping_threads  # several: pycolmap 4.2's mapping registers other photos run to run
    opts.random_seed = seed
    models = pycolmap.incremental_mapping(db, photo_dir, work / "sparse", options=opts)
    if not models:
        raise InputError(photo_dir, "COLMAP could not pose the photos (too little overlap or texture between them)")
    best = max(models.values(), key=lambda r: r.num_reg_images())
    stats = {"matcher": matcher, "camera_model": camera_model, "models": len(models),
             "registered": best.num_reg_images(), "points3D": best.num_points3D(),
             "mean_reprojection_error_px": float(best.compute_mean_reprojection_error())}
    return best, stats


def ingest_photos(photo_dir, build, env_id: str, *, scale: Optional[float] = None, matcher: str = "auto",
                  camera_model: str = "SIMPLE_RADIAL", upright: bool = True, num_threads: int = -1,
                  mapping_threads: int = 1, max_features: int = 8192, verbose: bool = False,
                  overwrite: bool = False, quiet: bool = False) -> Path:
    import pycolmap

    photo_dir = Path(photo_dir)
    found, others = find_photos(photo_dir)
    if scale is not None and not scale > 0:
        raise InputError("--scale", f"scale must be positive (metres per model unit), got {scale}")
    sizes, unreadable = photo_sizes(photo_dir, found)
    names = [n for n in found if n in sizes]
    if len(names) < 3:
        raise InputError(photo_dir, f"{len(names)} of {len(found)} photos are readable images (unreadable: "
                                    f"{', '.join(unreadable[:5])}{' ...' if len(unreadable) > 5 else ''}); "
                                    "posing needs at least 3 overlapping photos")
    notes = []
    if unreadable:  # one damaged file among many photos does not stop the ingest: it is left out and named
        notes.append(f"{len(unreadable)} of {len(found)} photos are not readable images and were left out: "
                     f"{', '.join(unreadable[:10])}{' ...' if len(unreadable) > 10 else ''}")
    if others:
        notes.append(f"files under {photo_dir} not read as photos (not {', '.join(sorted(PHOTO_SUFFIXES))}): "
                     f"{_suffixes(others)}" + ("; convert HEIC photos to JPEG to use them" if ".heic" in others
                                               or ".heif" in others else ""))
    with (EnvWriter(build, env_id, overwrite=overwrite, view_prefix="photo") as writer,
          tempfile.TemporaryDirectory() as tmp, colmap_log(verbose, quiet)):
        work = Path(tmp)
        rec, stats = pose_photos(photo_dir, names, work, matcher=matcher, camera_model=camera_model,
                                 num_threads=num_threads, mapping_threads=mapping_threads,
                                 max_features=max_features, sizes=sizes)
        R = upright_rotation(rec) if upright else np.eye(3)
        s = 1.0 if scale is None else float(scale)
        rec.transform(pycolmap.Sim3d(s, pycolmap.Rotation3d(R), np.zeros(3)))
        images_dir = photo_dir
        if {c.model.name for c in rec.cameras.values()} - PINHOLE_MODELS:
            (work / "posed").mkdir()
            rec.write(work / "posed")
            rec, images_dir = undistort(work / "posed", photo_dir, work / "undistorted")
        scale_known = scale is not None
        name_to_view, dropped = write_views(rec, images_dir, writer, scale=None, scale_known=scale_known,
                                            renderer="photos")
        accounted = set(name_to_view) | {d["image"] for d in dropped}
        dropped += [{"image": n, "reason": "not in the largest COLMAP model"} for n in names if n not in accounted]
        dropped += [{"image": n, "reason": "not a readable image"} for n in unreadable]
        keep_model(rec, name_to_view, writer.root, env_id, scale_known)
        report = {"source": str(photo_dir.resolve()), "photos": len(found), **stats,
                  "views": len(name_to_view), "upright_rotation": R.tolist(), "scale": scale,
                  "scale_known": scale_known, "image_to_view": name_to_view, "dropped": dropped,
                  "dropped_by_reason": count_reasons(d["reason"] for d in dropped),
                  "notes": notes + ([] if scale_known else ["scale unknown: pass --scale (metres per model unit)"])}
        world = ("world: COLMAP model of the photos, turned so the mean camera up is +Z"
                 + (f", scaled by {s:g} to metres" if scale_known else ", scale unknown"))
        return writer.finish(scene_id=photo_dir.resolve().name, files={"photos": photo_dir.resolve()},
                             world_frame=world, report=report)


class PhotosIngester(Ingester):
    """``ltrrie ingest photos``: an environment from a folder of photos, posed with pycolmap."""

    name = "photos"
    Options = PhotosOptions

    def ingest(self, source, build, env_id: str, images=None, overwrite: bool = False, quiet: bool = True) -> Path:
        o = self.options
        return ingest_photos(source, build, env_id, scale=o.scale, matcher=o.matcher, camera_model=o.camera_model,
                             upright=o.upright, num_threads=o.threads, mapping_threads=o.mapping_threads,
                             max_features=o.max_features, verbose=o.verbose, overwrite=overwrite, quiet=quiet)
