"""The one definition of ltrrie's coordinate frames and pixel conventions.

World frame
    The scan's own file frame: right-handed, **Z up**, metres. HM3D and Matterport3D files are Z-up (habitat
    rotates them to Y-up at load time; ltrrie does not), so every pose lines up with the original data.

Camera frame
    OpenCV axes: x right, y down, z forward (optical axis). The same as COLMAP and the ROS optical frames
    (``*_optical_frame``). ``camera_to_world`` maps camera-frame points to world points; it is stored as a 4x4
    row-major nested list.

Pixel convention
    Continuous image coordinates have their origin at the top-left *corner* of the top-left pixel, u to the right,
    v down. Integer pixel (col, row) covers [col, col+1) x [row, row+1); its centre is (col + 0.5, row + 0.5).
    This is COLMAP's convention; a centred principal point is cx = width / 2, cy = height / 2.
    Boxes are ``[x0, y0, x1, y1]`` in pixels with x1, y1 exclusive: the box of pixel columns x0..x1-1 and rows
    y0..y1-1 (for integer boxes this is also the continuous extent of those pixels).

Depth
    z along the optical axis (not the ray length), metres in memory, uint16 millimetres in ``depth/*.png``;
    0 means no hit.
"""
from __future__ import annotations

import math

import numpy as np

WORLD_FRAME = "world: scan file frame, right-handed, Z up, metres"
CAMERA_FRAME = "camera: OpenCV (x right, y down, z forward); camera_to_world maps camera points to world points"
PIXEL_CONVENTION = (
    "origin at the top-left corner of the top-left pixel; pixel (col,row) centre at (col+0.5,row+0.5); "
    "bbox [x0,y0,x1,y1] in pixels, x1/y1 exclusive; depth = z along optical axis"
)
DEPTH_SCALE_MM = 1000.0  # depth PNG stores uint16 millimetres


def intrinsics_from_hfov(width: int, height: int, hfov_deg: float) -> dict:
    """Pinhole intrinsics (square pixels, centred principal point) for a horizontal field of view."""
    fx = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return {"width": int(width), "height": int(height), "fx": fx, "fy": fx, "cx": width / 2.0, "cy": height / 2.0}


def K_matrix(intr: dict) -> np.ndarray:
    return np.array([[intr["fx"], 0.0, intr["cx"]], [0.0, intr["fy"], intr["cy"]], [0.0, 0.0, 1.0]])


def camera_to_world_from_yaw(position, yaw_rad: float, pitch_rad: float = 0.0) -> np.ndarray:
    """Camera-to-world (4x4) for a camera at ``position`` looking along world heading ``yaw_rad``.

    Yaw is measured in the world XY plane from +X towards +Y (counter-clockwise seen from above); positive pitch
    tilts the optical axis up. Roll is zero: the image rows stay level with the floor.
    """
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    forward = np.array([cy * cp, sy * cp, sp])
    right = np.array([sy, -cy, 0.0])  # forward x up(world Z), normalised; level with the floor
    down = np.cross(forward, right)
    T = np.eye(4)
    T[:3, 0] = right
    T[:3, 1] = down
    T[:3, 2] = forward
    T[:3, 3] = np.asarray(position, dtype=float)
    return T


def project(points_world: np.ndarray, camera_to_world: np.ndarray, intr: dict) -> tuple[np.ndarray, np.ndarray]:
    """Project world points to continuous pixel coordinates; returns (uv (N,2), z (N,))."""
    w2c = np.linalg.inv(np.asarray(camera_to_world, dtype=float))
    p = np.asarray(points_world, dtype=float) @ w2c[:3, :3].T + w2c[:3, 3]
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intr["fx"] * p[:, 0] / z + intr["cx"]
        v = intr["fy"] * p[:, 1] / z + intr["cy"]
    return np.stack([u, v], axis=1), z


def pixel_rays(intr: dict, camera_to_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-space ray origins and unit directions through every pixel centre, shape (H, W, 3) each.

    Also usable to convert ray distance t to depth: depth = t * (d_cam . z) where d_cam is the camera-frame unit ray.
    """
    W, H = int(intr["width"]), int(intr["height"])
    cols = np.arange(W) + 0.5
    rows = np.arange(H) + 0.5
    u, v = np.meshgrid(cols, rows)
    d_cam = np.stack([(u - intr["cx"]) / intr["fx"], (v - intr["cy"]) / intr["fy"], np.ones_like(u)], axis=-1)
    d_cam /= np.linalg.norm(d_cam, axis=-1, keepdims=True)
    T = np.asarray(camera_to_world, dtype=float)
    d_world = d_cam @ T[:3, :3].T
    origins = np.broadcast_to(T[:3, 3], d_world.shape).copy()
    return origins, d_world
