"""Matterport3D skybox panoramas and the Matterport3DSimulator's 36 discretized views of each
(conventions from the simulator's source, peteanderson80/Matterport3DSimulator: src/lib/MatterSim.cpp,
src/lib/NavGraph.cpp, scripts/downsize_skybox.py).

Files: ``v1/scans/<scan>/matterport_skybox_images/<pano>_skybox<i>_sami.jpg``, i = 0..5, square faces of one size
(1024 px in the release), or the simulator master's ``<pano>_skybox_small.jpg``: the six faces at 512 px side by
side in order 0..5. ``<pano>`` is the connectivity ``image_id``.

Panorama frame P (the connectivity pose maps it to the world): x right, y down, z towards face 3. Every face is an
ideal 90 degree pinhole image (f = N / 2, principal point N / 2, pixel centres at +0.5) looking along an axis of P:
:data:`FACE_AXES` holds, per face, its look axis and its image-right and image-down axes.

Views: index k = 0..35, heading (k mod 12) x 30 degrees (0 = world +y, growing towards +x), elevation
(k div 12 - 1) x 30 degrees (positive up); 640 x 480, vertical FOV 60 degrees. The heading is a world angle: the
pose's rotation does not enter it. A view pixel's colour is the bilinear lookup of its ray, turned into P, in the
face whose look axis is nearest, clamped inside that face (:func:`ltrrie.stages.render.skybox_lookup.lookup_numpy`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from ltrrie.core.errors import InputError

SKYBOX_DIR = "matterport_skybox_images"
FACE_COUNT = 6
SMALL_FACE = 512  # the simulator's downsize_skybox.py

# per face: rows (look, image right, image down) in the panorama frame P (x right, y down, z towards face 3)
FACE_AXES = np.array([
    [[0, -1, 0], [-1, 0, 0], [0, 0, -1]],  # 0: up (seen facing face 1, tilting up)
    [[0, 0, -1], [-1, 0, 0], [0, 1, 0]],   # 1: behind
    [[-1, 0, 0], [0, 0, 1], [0, 1, 0]],    # 2: 90 degrees left of face 3
    [[0, 0, 1], [1, 0, 0], [0, 1, 0]],     # 3: front, the pose faces it
    [[1, 0, 0], [0, 0, -1], [0, 1, 0]],    # 4: 90 degrees right of face 3
    [[0, 1, 0], [-1, 0, 0], [0, 0, 1]],    # 5: down (seen facing face 1, tilting down)
], dtype=np.float64)
# the face looking along +x, -x, +y, -y, +z, -z of P (index 2 * axis + (1 if negative else 0))
FACE_OF_AXIS = np.array([4, 2, 5, 0, 3, 1], dtype=np.int64)

VIEW_COUNT = 36
HEADING_COUNT = 12
STEP_DEG = 30.0
VIEW_WIDTH, VIEW_HEIGHT, VIEW_VFOV_DEG = 640, 480, 60.0


def face_file(pano: str, i: int) -> str:
    return f"{pano}_skybox{i}_sami.jpg"


def small_file(pano: str) -> str:
    return f"{pano}_skybox_small.jpg"


# --- the 36 views ------------------------------------------------------------------------------------------------
def view_heading_elevation(k: int) -> tuple[float, float]:
    """(heading, elevation) in degrees of view index ``k`` (0..35)."""
    k = int(k)
    if not 0 <= k < VIEW_COUNT:
        raise ValueError(f"view index {k} outside 0..{VIEW_COUNT - 1}")
    return (k % HEADING_COUNT) * STEP_DEG, (k // HEADING_COUNT - 1) * STEP_DEG


def view_index(heading_step: int, elevation: int = 0) -> int:
    """View index of heading step ``heading_step`` (any integer, taken mod 12) and elevation -1 (down), 0, 1 (up)."""
    if elevation not in (-1, 0, 1):
        raise ValueError(f"elevation step {elevation} is not -1, 0 or 1")
    return (elevation + 1) * HEADING_COUNT + int(heading_step) % HEADING_COUNT


def lab_image_name(k: int) -> str:
    """The lab's (and MultiRankIt's) file name of view ``k``: ``idNN.jpg``."""
    return f"id{int(k):02d}.jpg"


def heading_of_yaw(yaw_deg: float) -> float:
    """Simulator heading (from world +y towards +x) of an ltrrie yaw (from +x towards +y), in [0, 360)."""
    return (90.0 - float(yaw_deg)) % 360.0


def yaw_of_heading(heading_deg: float) -> float:
    """ltrrie yaw (from +x towards +y) of a simulator heading, in (-180, 180]."""
    y = (90.0 - float(heading_deg)) % 360.0
    return y - 360.0 if y > 180.0 else y


def nearest_heading_step(yaw_deg: float) -> int:
    """The heading step (0..11) whose heading is nearest the direction ``yaw_deg`` (ltrrie yaw)."""
    return int(math.floor(heading_of_yaw(yaw_deg) / STEP_DEG + 0.5)) % HEADING_COUNT


def view_rotation(heading_deg: float, elevation_deg: float) -> np.ndarray:
    """Camera-to-world rotation (OpenCV camera axes: x right, y down, z forward) of a view."""
    h, e = math.radians(heading_deg), math.radians(elevation_deg)
    ch, sh, ce, se = math.cos(h), math.sin(h), math.cos(e), math.sin(e)
    return np.array([[ch, sh * se, sh * ce],
                     [-sh, ch * se, ch * ce],
                     [0.0, -ce, se]])


def view_camera_to_world(heading_deg: float, elevation_deg: float, position) -> np.ndarray:
    """4x4 camera-to-world of a view at ``position`` (the panorama's pose translation)."""
    T = np.eye(4)
    T[:3, :3] = view_rotation(heading_deg, elevation_deg)
    T[:3, 3] = np.asarray(position, dtype=np.float64)
    return T


def view_intrinsics(width: int = VIEW_WIDTH, height: int = VIEW_HEIGHT, vfov_deg: float = VIEW_VFOV_DEG) -> dict:
    """Square-pixel pinhole intrinsics with a vertical field of view, principal point at the image centre (the
    simulator's; 640 x 480, 60 degrees: f = 240 / tan(30 deg) = 415.692)."""
    f = (height / 2.0) / math.tan(math.radians(vfov_deg) / 2.0)
    return {"width": int(width), "height": int(height), "fx": f, "fy": f, "cx": width / 2.0, "cy": height / 2.0}


def face_camera_to_world(pose: np.ndarray, face: int) -> np.ndarray:
    """4x4 camera-to-world (OpenCV axes) of skybox face ``face`` of a panorama with connectivity ``pose``."""
    pose = np.asarray(pose, dtype=np.float64)
    look, right, down = FACE_AXES[face]
    T = np.eye(4)
    T[:3, :3] = pose[:3, :3] @ np.stack([right, down, look], axis=1)
    T[:3, 3] = pose[:3, 3]
    return T


def face_intrinsics(size: int) -> dict:
    """A face's intrinsics: 90 degrees, f = N / 2, principal point N / 2."""
    return {"width": int(size), "height": int(size), "fx": size / 2.0, "fy": size / 2.0, "cx": size / 2.0,
            "cy": size / 2.0}


# --- files ---------------------------------------------------------------------------------------------------
@dataclass
class SkyboxFiles:
    """Where a panorama's skybox is: the six faces, the small strip, or both."""

    pano: str
    folder: Path  # matterport_skybox_images/
    faces: Optional[list]  # the six Paths, or None when any is missing
    small: Optional[Path]  # the strip, or None
    missing_faces: list  # names of the faces that are not there

    def use(self, which: str = "auto") -> str:
        """``faces`` or ``small``: the six faces where all are there (auto), else the strip; raises InputError
        naming the missing file and the panorama when the asked kind is not there."""
        if which not in ("auto", "faces", "small"):
            raise ValueError(f"skybox kind must be auto, faces or small, not {which!r}")
        if which in ("auto", "faces") and self.faces is not None:
            return "faces"
        if which in ("auto", "small") and self.small is not None:
            return "small"
        if which == "small":
            raise InputError(self.folder / small_file(self.pano), f"panorama {self.pano}: no skybox strip")
        also = f" (and {len(self.missing_faces) - 1} more face(s))" if len(self.missing_faces) > 1 else ""
        strip = "" if which == "faces" else f", and no {small_file(self.pano)}"
        raise InputError(self.folder / self.missing_faces[0], f"panorama {self.pano}: skybox face missing{also}{strip}")


def find_skybox(folder, pano: str) -> SkyboxFiles:
    """The skybox files of panorama ``pano`` in ``folder`` (``matterport_skybox_images/``); never raises."""
    folder = Path(folder)
    paths = [folder / face_file(pano, i) for i in range(FACE_COUNT)]
    missing = [p.name for p in paths if not p.is_file()]
    small = folder / small_file(pano)
    return SkyboxFiles(pano=pano, folder=folder, faces=None if missing else paths,
                       small=small if small.is_file() else None, missing_faces=missing)


def image_size(path) -> tuple[int, int]:
    """(width, height) of an image from its header (no decoding); InputError when it is not an image."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            return int(im.size[0]), int(im.size[1])
    except (UnidentifiedImageError, OSError) as e:
        raise InputError(path, f"not a readable image ({type(e).__name__}: {e})") from None


def check_skybox(files: SkyboxFiles, which: str = "auto") -> int:
    """The face size N of a panorama's skybox, from the image headers: six square faces of one size, or a strip
    six faces wide (6N x N). A face of another size is an InputError naming that file and the panorama."""
    kind = files.use(which)
    if kind == "small":
        w, h = image_size(files.small)
        if w != 6 * h or h < 1:
            raise InputError(files.small, f"panorama {files.pano}: the skybox strip is {w}x{h}, expected six square "
                                          f"faces side by side ({6 * h}x{h})")
        return h
    sizes = [image_size(p) for p in files.faces]
    n = sizes[0][1]
    for i, ((w, h), p) in enumerate(zip(sizes, files.faces)):
        if w != h:
            raise InputError(p, f"panorama {files.pano}: skybox face {i} is {w}x{h}, not square")
        if h != n:
            raise InputError(p, f"panorama {files.pano}: skybox face {i} is {w}x{h}, face 0 is {n}x{n} "
                                f"(all six faces must have one size)")
    return n


def _read(path: Path, pano: str) -> np.ndarray:
    import cv2

    data = np.fromfile(str(path), np.uint8) if path.is_file() else None
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data is not None and data.size else None
    if img is None:
        raise InputError(path, f"panorama {pano}: missing, or not a decodable image")
    return img


def read_skybox(files: SkyboxFiles, which: str = "auto") -> np.ndarray:
    """The six faces as one (6, N, N, 3) uint8 array, RGB, row 0 at the top (as cv2 reads them, BGR -> RGB)."""
    import cv2

    kind = files.use(which)
    if kind == "small":
        strip = _read(files.small, files.pano)
        h, w = strip.shape[:2]
        if w != 6 * h:
            raise InputError(files.small, f"panorama {files.pano}: the skybox strip is {w}x{h}, expected {6 * h}x{h}")
        faces = strip.reshape(h, 6, h, 3).transpose(1, 0, 2, 3)
    else:
        imgs = [_read(p, files.pano) for p in files.faces]
        n = imgs[0].shape[0]
        for i, (img, p) in enumerate(zip(imgs, files.faces)):
            if img.shape[:2] != (n, n):
                raise InputError(p, f"panorama {files.pano}: skybox face {i} is {img.shape[1]}x{img.shape[0]}, "
                                    f"expected {n}x{n}")
        faces = np.stack(imgs)
    out = np.empty(faces.shape, np.uint8)
    for i in range(FACE_COUNT):
        cv2.cvtColor(np.ascontiguousarray(faces[i]), cv2.COLOR_BGR2RGB, dst=out[i])
    return out


def small_strip(faces: np.ndarray, size: int = SMALL_FACE) -> np.ndarray:
    """The simulator's ``_skybox_small`` strip (RGB) of six faces: each resized to ``size`` (INTER_AREA), side by
    side in order 0..5 (``scripts/downsize_skybox.py``)."""
    import cv2

    return np.concatenate([cv2.resize(np.ascontiguousarray(f), (size, size), interpolation=cv2.INTER_AREA)
                           for f in faces], axis=1)


def write_faces(folder, pano: str, faces: Sequence[np.ndarray], quality: int = 95) -> list:
    """Write the six ``_sami`` faces (RGB arrays) as JPEG; returns their paths."""
    import cv2

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for i, f in enumerate(faces):
        p = folder / face_file(pano, i)
        ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(f[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
        if not ok:  # pragma: no cover
            raise RuntimeError(f"JPEG encoding of {p} failed")
        p.write_bytes(buf.tobytes())
        out.append(p)
    return out
