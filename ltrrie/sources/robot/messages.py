"""Message normalisation for ROS 1 and ROS 2 (``sensor_msgs``, ``tf2_msgs``; deserialised by rosbags for bags and by
mcap-ros2-support for MCAP files) and the Foxglove JSON schemas that ``ltrrie export-mcap`` writes: images to numpy
arrays, camera info to one pinhole model, tf to
(parent, child, time, translation, quaternion) tuples.

Pixel convention: ROS and Foxglove intrinsics (K, P) put pixel centres at integer coordinates (OpenCV); ltrrie and
COLMAP put them at +0.5 (:mod:`ltrrie.core.frames`). :func:`camera_model` adds 0.5 to cx, cy on the way in;
``ltrrie export-mcap`` subtracts it on the way out.
"""
from __future__ import annotations

import base64
import json
import struct
from dataclasses import dataclass
from typing import Any, Callable, Optional

import cv2
import numpy as np
from mcap.decoder import DecoderFactory

# schema name (ROS 2 "pkg/msg/Type" or Foxglove "foxglove.Type") -> role
IMAGE_RAW = {"sensor_msgs/msg/Image", "sensor_msgs/Image", "foxglove.RawImage"}
IMAGE_COMPRESSED = {"sensor_msgs/msg/CompressedImage", "sensor_msgs/CompressedImage", "foxglove.CompressedImage"}
IMAGE_TYPES = IMAGE_RAW | IMAGE_COMPRESSED
CAMERA_INFO_TYPES = {"sensor_msgs/msg/CameraInfo", "sensor_msgs/CameraInfo", "foxglove.CameraCalibration"}
TF_TYPES = {"tf2_msgs/msg/TFMessage", "tf2_msgs/TFMessage", "foxglove.FrameTransform", "foxglove.FrameTransforms"}

DEPTH_ENCODINGS = {"16UC1", "32FC1", "mono16"}


class MessageError(Exception):
    """A message that cannot be used (the caller adds topic and time)."""


class JsonDecoderFactory(DecoderFactory):
    """Decodes ``json`` messages (e.g. Foxglove schemas with ``jsonschema`` encoding) to dicts."""

    def decoder_for(self, message_encoding: str, schema) -> Optional[Callable[[bytes], Any]]:
        if message_encoding != "json":
            return None
        return lambda data: json.loads(data)


def field(msg, *names, default=None):
    """The first present attribute / key among ``names`` (ROS objects and Foxglove dicts alike)."""
    for n in names:
        if isinstance(msg, dict):
            if n in msg:
                return msg[n]
        elif hasattr(msg, n):
            return getattr(msg, n)
    return default


def stamp_ns(msg) -> int:
    """Header stamp (ROS) or timestamp (Foxglove) in nanoseconds; 0 when absent."""
    header = field(msg, "header")
    t = field(header, "stamp") if header is not None else field(msg, "timestamp")
    if t is None:
        return 0
    return int(field(t, "sec", default=0)) * 1_000_000_000 + int(field(t, "nanosec", "nsec", default=0))


def frame_id(msg) -> str:
    header = field(msg, "header")
    f = field(header, "frame_id") if header is not None else field(msg, "frame_id")
    return (f or "").lstrip("/")


def payload(msg) -> bytes:
    """The ``data`` field of an image message as bytes."""
    return _bytes(field(msg, "data"))


def _bytes(data) -> bytes:
    if isinstance(data, str):  # JSON: base64
        return base64.b64decode(data)
    if isinstance(data, bytes):
        return data
    if isinstance(data, np.ndarray):  # rosbags: uint8[] fields are numpy arrays
        return data.tobytes()
    if isinstance(data, (bytearray, memoryview)):
        return bytes(data)
    return bytes(bytearray(data))


# -- images ---------------------------------------------------------------------------------------------------
@dataclass
class ImageMeta:
    t_ns: int
    frame_id: str
    compressed: bool
    encoding: str  # raw: ROS encoding; compressed: format string


def image_meta(msg, schema_name: str) -> ImageMeta:
    compressed = schema_name in IMAGE_COMPRESSED
    enc = field(msg, "format" if compressed else "encoding", default="") or ""
    return ImageMeta(stamp_ns(msg), frame_id(msg), compressed, enc)


def compressed_kind(fmt: str) -> str:
    """'jpeg', 'png', 'webp', 'compressedDepth' or '' for a CompressedImage format string."""
    f = fmt.lower()
    if "compresseddepth" in f:
        return "compressedDepth"
    for k in ("jpeg", "jpg", "png", "webp", "bmp", "tiff"):
        if k in f:
            return "jpeg" if k == "jpg" else k
    return ""


def _raw_array(msg) -> tuple[np.ndarray, str]:
    enc = field(msg, "encoding", default="") or ""
    h, w = int(field(msg, "height")), int(field(msg, "width"))
    step = int(field(msg, "step", default=0) or 0)
    data = payload(msg)
    bpp_by_enc = {"rgb8": 3, "bgr8": 3, "8UC3": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8UC1": 1,
                  "mono16": 2, "16UC1": 2, "32FC1": 4}
    if enc not in bpp_by_enc:
        raise MessageError(f"unknown image encoding {enc!r} (supported: {sorted(bpp_by_enc)})")
    bpp = bpp_by_enc[enc]
    step = step or w * bpp
    if step < w * bpp or len(data) < step * h:
        raise MessageError(f"image data has {len(data)} bytes, expected {h} rows of step {step} ({w}x{h} {enc})")
    rows = np.frombuffer(data, dtype=np.uint8, count=step * h).reshape(h, step)[:, : w * bpp]
    big = bool(field(msg, "is_bigendian", default=0))
    if bpp in (1, 3, 4) and enc != "32FC1":
        arr = rows.reshape(h, w, bpp) if bpp > 1 else rows.reshape(h, w)
    elif enc == "32FC1":
        arr = rows.copy().view(">f4" if big else "<f4").reshape(h, w).astype(np.float32)
    else:
        arr = rows.copy().view(">u2" if big else "<u2").reshape(h, w).astype(np.uint16)
    return np.ascontiguousarray(arr), enc


def decode_colour(msg, meta: ImageMeta) -> np.ndarray:
    """(H, W, 3) uint8 RGB."""
    if meta.compressed:
        kind = compressed_kind(meta.encoding)
        if kind in ("", "compressedDepth"):
            raise MessageError(f"unknown or non-colour compressed image format {meta.encoding!r} "
                               "(supported: jpeg, png, webp)")
        bgr = cv2.imdecode(np.frombuffer(payload(msg), np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise MessageError(f"could not decode the {meta.encoding!r} image data")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    arr, enc = _raw_array(msg)
    if enc in ("rgb8", "8UC3"):
        return arr
    if enc == "bgr8":
        return arr[:, :, ::-1].copy()
    if enc == "rgba8":
        return arr[:, :, :3].copy()
    if enc == "bgra8":
        return arr[:, :, 2::-1].copy()
    if enc in ("mono8", "8UC1"):
        return np.repeat(arr[:, :, None], 3, axis=2)
    if enc == "mono16":
        return np.repeat((arr >> 8).astype(np.uint8)[:, :, None], 3, axis=2)
    raise MessageError(f"image encoding {enc!r} is depth, not colour: pass it as --depth-topic")


def decode_depth(msg, meta: ImageMeta) -> np.ndarray:
    """(H, W) depth: uint16 millimetres (16UC1) or float32 metres (32FC1)."""
    if meta.compressed:
        data = payload(msg)
        kind = compressed_kind(meta.encoding)
        if kind == "compressedDepth":  # compressed_depth_image_transport: 12-byte config header + PNG
            fmt_id, qa, qb = struct.unpack("<iff", data[:12])
            img = cv2.imdecode(np.frombuffer(data[12:], np.uint8), cv2.IMREAD_UNCHANGED)
            if img is None:
                raise MessageError("could not decode the compressedDepth PNG")
            if "32fc1" in meta.encoding.lower():
                inv = img.astype(np.float32)
                with np.errstate(divide="ignore"):
                    d = np.where(img > 0, qa / (inv - qb), 0.0).astype(np.float32)
                return d
            return img.astype(np.uint16)
        if kind == "png":
            img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
            if img is None or img.ndim != 2 or img.dtype != np.uint16:
                raise MessageError(f"depth {meta.encoding!r} image is not a single-channel 16-bit PNG")
            return img
        raise MessageError(f"unknown compressed depth format {meta.encoding!r} (supported: png, compressedDepth)")
    arr, enc = _raw_array(msg)
    if enc not in DEPTH_ENCODINGS:
        raise MessageError(f"depth image encoding {enc!r} is not a depth encoding "
                           f"(supported: {sorted(DEPTH_ENCODINGS)})")
    return arr


# -- camera info ----------------------------------------------------------------------------------------------
@dataclass
class CameraModel:
    t_ns: int
    frame_id: str
    width: int
    height: int
    K: np.ndarray  # 3x3, ROS/OpenCV pixel convention
    D: np.ndarray
    P: np.ndarray  # 3x4
    distortion_model: str

    @property
    def distorted(self) -> bool:
        return bool(np.any(np.abs(self.D) > 1e-12))

    def target_K(self) -> np.ndarray:
        """Intrinsics of the undistorted (rectified) image: P's left 3x3 when set, else K."""
        if self.distorted and abs(self.P[0, 0]) > 0 and abs(self.P[1, 1]) > 0:
            return self.P[:, :3].copy()
        return self.K.copy()

    def intrinsics(self) -> dict:
        """ltrrie intrinsics (pixel centres at +0.5) of the image as it is written."""
        K = self.target_K()
        return {"width": self.width, "height": self.height, "fx": float(K[0, 0]), "fy": float(K[1, 1]),
                "cx": float(K[0, 2]) + 0.5, "cy": float(K[1, 2]) + 0.5}

    def key(self) -> tuple:
        return (self.width, self.height, tuple(self.K.ravel()), tuple(self.D), tuple(self.P.ravel()),
                self.distortion_model)


def _floats(v) -> np.ndarray:
    return np.zeros(0) if v is None else np.asarray(v, dtype=float).ravel()


def camera_model(msg) -> CameraModel:
    w, h = int(field(msg, "width", default=0)), int(field(msg, "height", default=0))
    K = _floats(field(msg, "k", "K"))  # ROS 2 k, d, p; ROS 1 K, D, P (lists, or numpy arrays from rosbags)
    D = _floats(field(msg, "d", "D"))
    P = _floats(field(msg, "p", "P"))
    P = P if P.size else np.zeros(12)
    if w <= 0 or h <= 0:
        raise MessageError(f"camera info has no image size ({w}x{h})")
    if K.size != 9 or K[0] <= 0 or K[4] <= 0:
        raise MessageError(f"camera info has no valid K matrix ({K.tolist()})")
    bx, by = int(field(msg, "binning_x", default=0) or 0), int(field(msg, "binning_y", default=0) or 0)
    if bx > 1 or by > 1:
        raise MessageError(f"camera info uses binning ({bx}x{by}); not supported")
    roi = field(msg, "roi")
    if roi is not None and int(field(roi, "width", default=0) or 0) not in (0, w):
        raise MessageError("camera info has a region of interest smaller than the image; not supported")
    return CameraModel(stamp_ns(msg), frame_id(msg), w, h, K.reshape(3, 3), D,
                       P.reshape(3, 4) if P.size == 12 else np.zeros((3, 4)),
                       str(field(msg, "distortion_model", default="") or ""))


class Undistorter:
    """Undistortion maps per camera model (OpenCV plumb_bob / rational_polynomial / equidistant)."""

    def __init__(self):
        self._maps: dict = {}

    def _map(self, cam: CameraModel):
        key = cam.key()
        if key not in self._maps:
            size = (cam.width, cam.height)
            newK = cam.target_K()
            model = cam.distortion_model.lower()
            if model in ("plumb_bob", "rational_polynomial", "radtan", ""):
                m = cv2.initUndistortRectifyMap(cam.K, cam.D, None, newK, size, cv2.CV_32FC1)
            elif model in ("equidistant", "fisheye", "kannala_brandt"):
                m = cv2.fisheye.initUndistortRectifyMap(cam.K, cam.D[:4], np.eye(3), newK, size, cv2.CV_32FC1)
            else:
                raise MessageError(f"distortion model {cam.distortion_model!r} with non-zero coefficients is not "
                                   "supported (supported: plumb_bob, rational_polynomial, equidistant)")
            self._maps[key] = m
        return self._maps[key]

    def __call__(self, image: np.ndarray, cam: CameraModel, nearest: bool = False) -> np.ndarray:
        if not cam.distorted:
            return image
        mx, my = self._map(cam)
        return cv2.remap(image, mx, my, cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)


# -- tf -------------------------------------------------------------------------------------------------------
def transforms(msg, schema_name: str):
    """Yield (parent, child, t_ns, translation xyz, quaternion xyzw) for a TFMessage / FrameTransform(s)."""
    if schema_name.startswith("foxglove.FrameTransform") and schema_name != "foxglove.FrameTransforms":
        items = [msg]
    else:
        items = field(msg, "transforms", default=[]) or []
    for tr in items:
        if isinstance(tr, dict) and "parent_frame_id" in tr:  # Foxglove
            parent, child = tr["parent_frame_id"], tr["child_frame_id"]
            t = stamp_ns(tr)
            tl, rot = tr.get("translation", {}), tr.get("rotation", {})
        else:
            parent, child, t = frame_id(tr), field(tr, "child_frame_id", default=""), stamp_ns(tr)
            body = field(tr, "transform")
            tl, rot = field(body, "translation"), field(body, "rotation")
        yield (parent.lstrip("/"), child.lstrip("/"), t,
               [float(field(tl, a, default=0.0)) for a in "xyz"],
               [float(field(rot, "x", default=0.0)), float(field(rot, "y", default=0.0)),
                float(field(rot, "z", default=0.0)), float(field(rot, "w", default=1.0))])
