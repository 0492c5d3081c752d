"""Top-down picture of a floor's navigable grid and viewpoints (``scenes/<env>/topdown_floor<k>.png``), with opencv.

North (+Y) is up, +X to the right. Colours: white = no floor; light grey = floor the robot cannot stand on (near
obstacles or walls, or outside); dark grey = obstacles in the robot's height band; pale orange = free islands (not
reachable); pale green = the reachable region; small green dots = grid points; red discs = chosen viewpoints with a
red arrow for the aimed view and blue arrows for the views turned 60 degrees left and right; red rectangles = the
aimed objects' boxes (a labelled object's, or a geometric segment's); orange rectangles = the floor's geometric
segments (things standing in the room, found without labels), where the floor was aimed by geometry.
"""
from __future__ import annotations

import math

import numpy as np

from ltrrie.core.io import atomic_write_bytes


def draw_topdown(grid, viewpoints, scene=None, yaw_offsets=(-60.0, 60.0), max_px: int = 1200,
                 segments=()) -> np.ndarray:
    import cv2

    H, W = grid.floor_mask.shape
    s = max(1, min(10, int(max_px // max(H, W))))
    img = np.full((H, W, 3), 255, np.uint8)
    img[grid.floor_mask] = (215, 215, 215)
    img[grid.free & ~grid.region] = (170, 210, 250)
    img[grid.region] = (200, 235, 200)
    img[grid.occupied] = (90, 90, 90)
    img = cv2.resize(img[::-1], (W * s, H * s), interpolation=cv2.INTER_NEAREST)
    img = np.ascontiguousarray(img)

    def px(x, y):
        c = (x - grid.origin[0]) / grid.resolution
        r = (y - grid.origin[1]) / grid.resolution
        return int(round((c + 0.5) * s)), int(round((H - 1 - r + 0.5) * s))

    dot = max(1, s // 2)
    for x, y, _ in grid.points:
        cv2.circle(img, px(x, y), dot, (40, 140, 40), -1)
    objects = {o.instance_id: o for o in scene.objects} if scene is not None else {}
    arrow = max(12, int(round(0.8 / grid.resolution * s)))
    for seg in segments:
        b = seg.aabb
        cv2.rectangle(img, px(b[0][0], b[1][1]), px(b[1][0], b[0][1]), (0, 140, 255), 1)
    for vp in viewpoints:
        box = getattr(vp, "aimed_box", None)
        if box is None and vp.aimed_instance_id in objects:
            box = objects[vp.aimed_instance_id].aabb
        if box is not None:
            cv2.rectangle(img, px(box[0][0], box[1][1]), px(box[1][0], box[0][1]), (40, 40, 220), 1)
    for vp in viewpoints:
        p0 = px(vp.position[0], vp.position[1])
        for off, colour, width in [(o, (200, 120, 30), 1) for o in yaw_offsets] + [(0.0, (30, 30, 220), 2)]:
            a = math.radians(vp.yaw_deg + off)
            p1 = (int(round(p0[0] + arrow * math.cos(a))), int(round(p0[1] - arrow * math.sin(a))))
            cv2.arrowedLine(img, p0, p1, colour, width, tipLength=0.25)
        cv2.circle(img, p0, max(3, s), (30, 30, 220), -1)
    label = f"floor {grid.floor.index}  z={grid.floor.height:.2f} m  grid {len(grid.points)}  viewpoints {len(viewpoints)}"
    if segments:
        label += f"  segments {len(segments)} (aim: geometry)"
    cv2.putText(img, label, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def write_topdown(path, grid, viewpoints, scene=None, segments=()) -> None:
    import cv2

    ok, buf = cv2.imencode(".png", draw_topdown(grid, viewpoints, scene, segments=segments))
    if not ok:  # pragma: no cover
        raise RuntimeError(f"could not encode {path}")
    atomic_write_bytes(path, buf.tobytes())
