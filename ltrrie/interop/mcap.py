"""``ltrrie export-mcap``: the views of an environment as an MCAP file that Foxglove (and any MCAP reader) opens.

Channels, JSON-encoded with Foxglove's published schemas (schema encoding ``jsonschema``):
  /camera/image        foxglove.CompressedImage   the view's JPEG, as it is on disk
  /camera/calibration  foxglove.CameraCalibration K, P, R, D (no distortion), width, height
  /camera/depth        foxglove.RawImage          16UC1 millimetres (only for views with a depth image)
  /tf                  foxglove.FrameTransform    world -> camera optical frame, from camera_to_world
All messages of a view share one timestamp: the view's ``timestamp_ns`` when it has one (ingested logs), else
1 s, 2 s, ... in view order. ``ltrrie ingest mcap`` reads these channels back to the same poses and images.

Pixel convention: Foxglove/ROS intrinsics put pixel centres at integer coordinates, ltrrie at +0.5, so
cx, cy are written 0.5 lower than in the view record.
"""
from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ltrrie import __version__
from ltrrie.core.errors import InputError
from ltrrie.core.records import View
from ltrrie.core.views import jpeg_bytes, read_depth_mm
from ltrrie.dataset.export import read_env_views

WORLD_FRAME_ID = "world"
CAMERA_FRAME_ID = "camera_optical_frame"
IMAGE_TOPIC = "/camera/image"
CALIBRATION_TOPIC = "/camera/calibration"
DEPTH_TOPIC = "/camera/depth"
TF_TOPIC = "/tf"

_TIME = {"type": "object", "title": "time", "properties": {
    "sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}


def _numbers(n: int | None = None, desc: str = "") -> dict:
    s = {"type": "array", "items": {"type": "number"}, "description": desc}
    if n is not None:
        s.update(minItems=n, maxItems=n)
    return s


def _xyz(title: str, keys: str, desc: str) -> dict:
    return {"title": title, "type": "object", "description": desc,
            "properties": {k: {"type": "number"} for k in keys}}


def _schema(name: str, description: str, **properties) -> dict:
    """A Foxglove message schema as JSON Schema: an object with a ``timestamp`` and these properties."""
    return {"title": name, "description": description, "type": "object",
            "properties": {"timestamp": _TIME, **properties}}


_SIZED = {"frame_id": {"type": "string"}, "width": {"type": "integer", "minimum": 0},
          "height": {"type": "integer", "minimum": 0}}  # an image's frame and size, as RawImage and calibration say

# The fields of Foxglove's schemas (https://docs.foxglove.dev/docs/visualization/message-schemas/), as JSON Schema.
SCHEMAS = {
    "foxglove.CompressedImage": _schema(
        "foxglove.CompressedImage", "A compressed image",
        frame_id={"type": "string", "description": "Optical frame of the camera (x right, y down, z forward)"},
        data={"type": "string", "contentEncoding": "base64", "description": "Compressed image data"},
        format={"type": "string", "description": "Image format: jpeg, png, webp"}),
    "foxglove.RawImage": _schema(
        "foxglove.RawImage", "A raw image", **_SIZED,
        encoding={"type": "string", "description": "Pixel encoding, e.g. 16UC1"},
        step={"type": "integer", "minimum": 0, "description": "Bytes per row"},
        data={"type": "string", "contentEncoding": "base64"}),
    "foxglove.CameraCalibration": _schema(
        "foxglove.CameraCalibration", "Camera calibration parameters", **_SIZED,
        distortion_model={"type": "string", "description": "plumb_bob or rational_polynomial"},
        D=_numbers(None, "Distortion parameters"),
        K=_numbers(9, "Intrinsic matrix of the raw image, 3x3 row-major"),
        R=_numbers(9, "Rectification matrix, 3x3 row-major"),
        P=_numbers(12, "Projection matrix of the rectified image, 3x4 row-major")),
    "foxglove.FrameTransform": _schema(
        "foxglove.FrameTransform", "A transform between two reference frames in 3D space",
        parent_frame_id={"type": "string"}, child_frame_id={"type": "string"},
        translation=_xyz("foxglove.Vector3", "xyz", "Origin of the child frame in the parent frame"),
        rotation=_xyz("foxglove.Quaternion", "xyzw", "Orientation of the child frame in the parent frame")),
}


def _time(t_ns: int) -> dict:
    return {"sec": int(t_ns // 1_000_000_000), "nsec": int(t_ns % 1_000_000_000)}


def view_messages(view: View, env: Path, t_ns: int) -> list[tuple[str, str, dict]]:
    """(topic, schema name, message) of one view."""
    intr = view.intrinsics
    cx, cy = intr.cx - 0.5, intr.cy - 0.5
    K = [intr.fx, 0.0, cx, 0.0, intr.fy, cy, 0.0, 0.0, 1.0]
    P = [intr.fx, 0.0, cx, 0.0, 0.0, intr.fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    image_path = env / view.image
    if not image_path.exists():
        raise InputError(image_path, f"image of view {view.view_id} not found")
    stamp = _time(t_ns)
    T = np.asarray(view.camera_to_world, dtype=float)
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    out = [
        (TF_TOPIC, "foxglove.FrameTransform", {
            "timestamp": stamp, "parent_frame_id": WORLD_FRAME_ID, "child_frame_id": CAMERA_FRAME_ID,
            "translation": dict(zip("xyz", map(float, T[:3, 3]))),
            "rotation": dict(zip("xyzw", map(float, q))),
        }),
        (CALIBRATION_TOPIC, "foxglove.CameraCalibration", {
            "timestamp": stamp, "frame_id": CAMERA_FRAME_ID, "width": intr.width, "height": intr.height,
            "distortion_model": "plumb_bob", "D": [0.0] * 5, "K": K,
            "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], "P": P,
        }),
        (IMAGE_TOPIC, "foxglove.CompressedImage", {
            "timestamp": stamp, "frame_id": CAMERA_FRAME_ID, "format": "jpeg",
            "data": base64.b64encode(jpeg_bytes(image_path)).decode("ascii"),
        }),
    ]
    if view.depth:
        d = read_depth_mm(env / view.depth)
        out.append((DEPTH_TOPIC, "foxglove.RawImage", {
            "timestamp": stamp, "frame_id": CAMERA_FRAME_ID, "width": int(d.shape[1]), "height": int(d.shape[0]),
            "encoding": "16UC1", "step": int(d.shape[1] * 2),
            "data": base64.b64encode(d.astype("<u2").tobytes()).decode("ascii"),
        }))
    return out


def export_mcap(build, env_id: str, out) -> dict:
    """Write ``out``; returns counts per topic."""
    from mcap.writer import CompressionType, Writer

    env, views = read_env_views(build, env_id)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    counts: dict[str, int] = {}
    stamps = [v.timestamp_ns for v in views]
    use_own = all(s for s in stamps) and len(set(stamps)) == len(stamps)
    try:
        with open(tmp, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(profile="", library=f"ltrrie {__version__}")
            schema_ids = {name: w.register_schema(name, "jsonschema", json.dumps(s).encode())
                          for name, s in SCHEMAS.items()}
            channels: dict[str, int] = {}
            for i, v in enumerate(views):
                t_ns = v.timestamp_ns if use_own else (i + 1) * 1_000_000_000
                for topic, schema, msg in view_messages(v, env, t_ns):
                    if topic not in channels:
                        channels[topic] = w.register_channel(topic, "json", schema_ids[schema])
                    w.add_message(channels[topic], log_time=t_ns, publish_time=t_ns, sequence=i,
                                  data=json.dumps(msg, separators=(",", ":")).encode())
                    counts[topic] = counts.get(topic, 0) + 1
            w.add_metadata("ltrrie", {"env_id": env_id, "views": str(len(views)), "ltrrie_version": __version__,
                                      "world_frame": WORLD_FRAME_ID, "camera_frame": CAMERA_FRAME_ID,
                                      "view_ids": json.dumps([v.view_id for v in views])})
            w.finish()
        tmp.replace(out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return counts
