"""A view of a skybox panorama, pixel for pixel as the Matterport3DSimulator computes it (its 36 discretized views:
peteanderson80/Matterport3DSimulator, src/lib/MatterSim.cpp; conventions in :mod:`ltrrie.sources.formats.skybox`).

A pixel (col, row): camera ray d = ((col + 0.5 - cx) / fx, (row + 0.5 - cy) / fy, 1), world ray w = R d
(R = the view's camera-to-world rotation), panorama ray d_P = R_pose^T w; its colour is the bilinear lookup of
d_P in the face whose look axis is closest to d_P, at u = N/2 (c_x / c_z + 1) - 0.5, v = N/2 (c_y / c_z + 1) - 0.5
(c = d_P in that face's right / down / look axes), clamped inside the face, rounded to the nearest grey level.

:func:`lookup` runs the compiled kernel (:mod:`.skybox_kernel`); :func:`lookup_numpy` is the same formula in plain
numpy, written as the formula reads (the reference of the tests and of ``ltrrie bench skybox``).
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from ltrrie.sources.formats.skybox import FACE_AXES, FACE_OF_AXIS


def _size(intrinsics: dict) -> tuple[int, int]:
    return int(intrinsics["width"]), int(intrinsics["height"])


def _check_faces(faces: np.ndarray) -> None:
    if faces.ndim != 4 or faces.shape[0] != 6 or faces.shape[1] != faces.shape[2] or faces.dtype != np.uint8:
        raise ValueError(f"faces must be a (6, N, N, C) uint8 array, got {faces.shape} {faces.dtype}")


def panorama_from_camera(pose, camera_to_world) -> np.ndarray:
    """The 3x3 matrix taking a camera-frame ray to the panorama frame: R_pose^T R_camera."""
    pose = np.asarray(pose, dtype=np.float64)
    T = np.asarray(camera_to_world, dtype=np.float64)
    return pose[:3, :3].T @ T[:3, :3]


def lookup(faces: np.ndarray, pose, camera_to_world, intrinsics: dict, out: Optional[np.ndarray] = None,
           threads: int = 0) -> np.ndarray:
    """The view (H, W, C) uint8 of ``faces`` (6, N, N, C) uint8 seen with ``camera_to_world`` and ``intrinsics``
    from a panorama with connectivity ``pose``; compiled, every core (or ``threads``)."""
    from . import skybox_kernel

    _check_faces(faces)
    W, H = _size(intrinsics)
    if out is None:
        out = np.empty((H, W, faces.shape[3]), np.uint8)
    skybox_kernel.set_threads(threads)
    M = np.ascontiguousarray(panorama_from_camera(pose, camera_to_world))
    with skybox_kernel.row_chunks():
        return skybox_kernel.cube_lookup(np.ascontiguousarray(faces), M, float(intrinsics["fx"]),
                                         float(intrinsics["fy"]), float(intrinsics["cx"]), float(intrinsics["cy"]),
                                         FACE_AXES, FACE_OF_AXIS, out)


def camera_rays(intrinsics: dict) -> np.ndarray:
    """(H, W, 3) camera-frame rays through the pixel centres, z = 1."""
    W, H = _size(intrinsics)
    col, row = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    return np.stack([(col + 0.5 - intrinsics["cx"]) / intrinsics["fx"],
                     (row + 0.5 - intrinsics["cy"]) / intrinsics["fy"], np.ones_like(col)], axis=-1)


def face_coordinates(d_P: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For panorama-frame rays (..., 3): the face each falls in, and its texel coordinates (u, v) in that face
    (texel centres at integers), clamped inside the face."""
    looks = FACE_AXES[FACE_OF_AXIS, 0]  # look axes in the order +x, -x, +y, -y, +z, -z: ties go to x, then y
    face = FACE_OF_AXIS[np.argmax(d_P @ looks.T, axis=-1)]
    axes = FACE_AXES[face]  # (..., 3, 3): look, right, down
    c = np.einsum("...ij,...j->...i", axes, d_P)
    half = size / 2.0
    u = np.clip(half * (c[..., 1] / c[..., 0] + 1.0) - 0.5, 0.0, size - 1.0)
    v = np.clip(half * (c[..., 2] / c[..., 0] + 1.0) - 0.5, 0.0, size - 1.0)
    return face, u, v


def lookup_numpy(faces: np.ndarray, pose, camera_to_world, intrinsics: dict) -> np.ndarray:
    """:func:`lookup` in plain numpy, float64, following the formula step by step."""
    _check_faces(faces)
    N = faces.shape[1]
    d = camera_rays(intrinsics)
    w = d @ np.asarray(camera_to_world, dtype=np.float64)[:3, :3].T
    d_P = w @ np.asarray(pose, dtype=np.float64)[:3, :3]  # R_pose^T w for every pixel
    face, u, v = face_coordinates(d_P, N)
    u0, v0 = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
    u1, v1 = np.minimum(u0 + 1, N - 1), np.minimum(v0 + 1, N - 1)
    au, av = (u - u0)[..., None], (v - v0)[..., None]
    def texel(vv, uu):
        return faces[face, vv, uu].astype(np.float64)

    val = ((1 - au) * (1 - av) * texel(v0, u0) + au * (1 - av) * texel(v0, u1)
           + (1 - au) * av * texel(v1, u0) + au * av * texel(v1, u1))
    return np.minimum(np.floor(val + 0.5), 255).astype(np.uint8)
