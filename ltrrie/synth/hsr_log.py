"""Robot logs as a Toyota HSR records them, written with rosbags' own writers: a ROS 1 ``.bag`` (uncompressed, bz2
or lz4 chunks; optionally split into several files as ``rosbag record --split`` does) or a ROS 2 bag folder (sqlite3
or mcap storage). For the rosbag ingest's tests and ``ltrrie bench ingest``.

What is in it, as on the robot:
- ``/hsrb/head_rgbd_sensor/rgb/image_rect_color`` (``sensor_msgs/Image`` rgb8, or ``.../compressed`` JPEG),
  ``/hsrb/head_rgbd_sensor/rgb/camera_info`` beside it, registered depth
  ``/hsrb/head_rgbd_sensor/depth_registered/image_rect_raw`` (16UC1 millimetres, same frame as the colour image),
  and a hand camera (``/hsrb/hand_camera/image_raw`` + ``camera_info``) that must never be mixed in;
- tf through several frames: ``map -> odom`` (/tf, 10 Hz), ``odom -> base_footprint`` (/tf, 50 Hz), ``base_footprint
  -> base_link -> torso_lift_link`` (/tf_static), ``torso_lift_link -> head_pan_link -> head_tilt_link`` (joints on
  /tf, 50 Hz), ``head_tilt_link -> head_rgbd_sensor_link -> head_rgbd_sensor_rgb_frame`` (/tf_static, latched: once
  at the start, in the first split file only);
- ROS 1 messages with their ROS 1 fields (``header.seq``, CameraInfo ``D K R P``), ROS 2 ones with theirs.

Every dynamic joint moves at a constant rate, so interpolating tf between samples is exact: the pose of each image
is known (:func:`write_hsr_log` returns it).
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np
from scipy.spatial.transform import Rotation

HEAD_RGB = "/hsrb/head_rgbd_sensor/rgb/image_rect_color"
HEAD_INFO = "/hsrb/head_rgbd_sensor/rgb/camera_info"
HEAD_DEPTH = "/hsrb/head_rgbd_sensor/depth_registered/image_rect_raw"
HAND_RGB = "/hsrb/hand_camera/image_raw"
HAND_INFO = "/hsrb/hand_camera/camera_info"
CAMERA_FRAME = "head_rgbd_sensor_rgb_frame"
T0_NS = 1_700_000_000_000_000_000  # stamps in wall-clock seconds, as a robot's


def rt(yaw=0.0, pitch=0.0, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("zy", [yaw, pitch]).as_matrix()
    T[:3, 3] = t
    return T


OPTICAL = np.eye(4)
OPTICAL[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # optical z = body x, x = -body y, y = -body z
STATIC = [  # (parent, child, T) on /tf_static
    ("base_footprint", "base_link", rt(t=(0.0, 0.0, 0.0))),
    ("base_link", "torso_lift_link", rt(t=(0.0, 0.0, 0.752))),
    ("head_tilt_link", "head_rgbd_sensor_link", rt(t=(0.022, 0.0, 0.215))),
    ("head_rgbd_sensor_link", CAMERA_FRAME, OPTICAL @ rt(t=(0.0, 0.0, 0.0))),
    ("base_link", "hand_palm_link", rt(math.radians(-90), 0.0, (0.1, -0.1, 0.6))),
    ("hand_palm_link", "hand_camera_frame", OPTICAL),
]


@dataclass
class Motion:
    """The robot's motion: base at constant speed and turn rate in odom, head panning at a constant rate."""

    T_map_odom: np.ndarray
    speed: tuple = (0.3, 0.1)  # m/s in odom x, y
    turn: float = 0.15  # rad/s of the base
    pan_rate: float = 0.1  # rad/s of the head
    tilt: float = math.radians(-12.0)  # head tilted down

    def odom_base(self, t: float) -> np.ndarray:
        return rt(self.turn * t, 0.0, (self.speed[0] * t, self.speed[1] * t, 0.0))

    def torso_pan(self, t: float) -> np.ndarray:
        return rt(self.pan_rate * t, 0.0, (0.0, 0.0, 0.341))

    def pan_tilt(self, t: float) -> np.ndarray:
        return rt(0.0, -self.tilt, (0.0, 0.0, 0.0))  # about +y: positive pitch looks down

    def camera_pose(self, t: float) -> np.ndarray:
        S = {c: T for _, c, T in STATIC}
        return (self.T_map_odom @ self.odom_base(t) @ S["base_link"] @ S["torso_lift_link"] @ self.torso_pan(t)
                @ self.pan_tilt(t) @ S["head_rgbd_sensor_link"] @ S[CAMERA_FRAME])


def _stores(ros1: bool):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in ts.types:  # rosbags' Noetic store has no tf2_msgs
        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    return ts


class _Msgs:
    """Message objects of the bag's typestore, with ROS 1 or ROS 2 field names."""

    def __init__(self, ts, ros1: bool):
        self.ts, self.ros1 = ts, ros1
        self.T = ts.types
        self.seq = 0

    def header(self, t_ns: int, frame: str):
        H, Time = self.T["std_msgs/msg/Header"], self.T["builtin_interfaces/msg/Time"]
        stamp = Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
        if self.ros1:
            self.seq += 1
            return H(seq=self.seq, stamp=stamp, frame_id=frame)
        return H(stamp=stamp, frame_id=frame)

    def tf(self, t_ns: int, edges) -> object:
        TS, Tr = self.T["geometry_msgs/msg/TransformStamped"], self.T["geometry_msgs/msg/Transform"]
        V, Q = self.T["geometry_msgs/msg/Vector3"], self.T["geometry_msgs/msg/Quaternion"]
        out = []
        for parent, child, T in edges:
            q = Rotation.from_matrix(T[:3, :3]).as_quat()
            out.append(TS(header=self.header(t_ns, parent), child_frame_id=child,
                          transform=Tr(translation=V(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
                                       rotation=Q(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))))
        return self.T["tf2_msgs/msg/TFMessage"](transforms=out)

    def image(self, t_ns: int, frame: str, img: np.ndarray, encoding: str):
        h, w = img.shape[:2]
        data = np.frombuffer(np.ascontiguousarray(img).tobytes(), np.uint8)
        return self.T["sensor_msgs/msg/Image"](header=self.header(t_ns, frame), height=h, width=w, encoding=encoding,
                                               is_bigendian=0, step=len(data) // h, data=data)

    def compressed(self, t_ns: int, frame: str, rgb: np.ndarray):
        import cv2

        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 92])
        return self.T["sensor_msgs/msg/CompressedImage"](header=self.header(t_ns, frame),
                                                         format="rgb8; jpeg compressed bgr8",
                                                         data=np.frombuffer(buf.tobytes(), np.uint8))

    def camera_info(self, t_ns: int, frame: str, intr: dict):
        fx, fy, cx, cy = intr["fx"], intr["fy"], intr["cx"] - 0.5, intr["cy"] - 0.5  # ROS: pixel centres on integers
        K = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], float)
        R = np.eye(3).ravel()
        P = np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], float)
        D = np.zeros(5)
        roi = self.T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        names = ("D", "K", "R", "P") if self.ros1 else ("d", "k", "r", "p")
        return self.T["sensor_msgs/msg/CameraInfo"](
            header=self.header(t_ns, frame), height=intr["height"], width=intr["width"], distortion_model="plumb_bob",
            binning_x=0, binning_y=0, roi=roi, **dict(zip(names, (D, K, R, P))))


class _Bag:
    """One writer for ROS 1 (split into ``split`` files by time) and ROS 2 bags."""

    def __init__(self, out: Path, storage: str, compression: Optional[str], split: int, duration_ns: int,
                 chunk_threshold: Optional[int]):
        self.out, self.storage, self.split, self.duration = out, storage, split, duration_ns
        self.ros1 = storage == "ros1"
        self.ts = _stores(self.ros1)
        self.compression, self.chunk_threshold = compression, chunk_threshold
        self.files: list[Path] = []
        self.writer = None
        self.conns: dict = {}
        self.part = -1

    def _open(self, part: int) -> None:
        if self.writer is not None:
            self.writer.close()
        self.part, self.conns = part, {}
        if self.ros1:
            from rosbags.rosbag1 import Writer

            path = self.out if self.split == 1 else self.out.with_name(f"{self.out.stem}_{part}.bag")
            w = Writer(path)
            if self.compression:
                w.set_compression(Writer.CompressionFormat[self.compression.upper()])
            if self.chunk_threshold:
                w.chunk_threshold = self.chunk_threshold
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            path = self.out
            w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP if self.storage == "mcap"
                       else StoragePlugin.SQLITE3)
        w.open()
        self.writer = w
        self.files.append(path)

    def write(self, t_ns: int, topic: str, msg) -> None:
        part = min(self.split - 1, (t_ns - T0_NS) * self.split // max(self.duration, 1)) if self.ros1 else 0
        if part != self.part:
            self._open(part)
        msgtype = msg.__msgtype__
        if topic not in self.conns:
            kw = {"latching": 1} if self.ros1 and topic == "/tf_static" else {}
            self.conns[topic] = self.writer.add_connection(topic, msgtype, typestore=self.ts, **kw)
        data = self.ts.serialize_ros1(msg, msgtype) if self.ros1 else self.ts.serialize_cdr(msg, msgtype)
        self.writer.write(self.conns[topic], t_ns, data)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def write_hsr_log(out, render: Callable, motion: Motion, *, storage: str = "ros1", n_frames: int = 12,
                  rate_hz: float = 10.0, intrinsics: dict, compressed: bool = False, compression: Optional[str] = None,
                  split: int = 1, depth: bool = True, hand_camera: bool = True, blurred=(), distinct: int = 0,
                  chunk_threshold: Optional[int] = None, keep_truth: bool = True) -> tuple[list[Path], dict]:
    """Write the log (``storage``: ros1 -> ``out`` is the .bag, or ``out_<i>.bag`` with ``split``; sqlite3 / mcap ->
    ``out`` is the ROS 2 bag folder). ``render(camera_to_world, intrinsics) -> (rgb uint8, depth metres)``;
    ``distinct`` > 0 renders only that many views along the way and repeats them (a long log in little time).
    Returns (files written, {image stamp ns: (camera_to_world, rgb, depth metres)}) (images only with
    ``keep_truth``)."""
    import cv2

    out = Path(out)
    duration = int((n_frames + 3) / rate_hz * 1e9)
    bag = _Bag(out, storage, compression, split, duration, chunk_threshold)
    m = _Msgs(bag.ts, bag.ros1)
    events = []  # (t_ns, order, kind, k)
    events.append((T0_NS, 0, "static", 0))
    for k in range(int(duration * 50 / 1e9) + 2):
        events.append((T0_NS + round(k * 1e9 / 50), 1, "tf50", k))
    for k in range(int(duration * 10 / 1e9) + 2):
        events.append((T0_NS + k * 100_000_000, 1, "tf10", k))
    for k in range(n_frames):
        events.append((T0_NS + 100_000_000 + round(k * 1e9 / rate_hz) + 13_000_000, 2, "image", k))
    events.sort()
    truth: dict = {}
    renders: dict = {}
    step = max(1, n_frames // distinct) if distinct else 1
    hand_intr = {"width": 160, "height": 120, "fx": 100.0, "fy": 100.0, "cx": 80.0, "cy": 60.0}
    hand_img = np.full((120, 160, 3), 90, np.uint8)
    later: list = []  # (t_ns, seq, topic, msg) written once the log reaches their time: the file in time order
    seq = 0

    def write_later(t_ns, topic, msg):
        nonlocal seq
        heapq.heappush(later, (t_ns, seq, topic, msg))
        seq += 1

    try:
        for t, _, kind, k in events:
            while later and later[0][0] <= t:
                t_l, _, topic, msg = heapq.heappop(later)
                bag.write(t_l, topic, msg)
            s = (t - T0_NS) / 1e9
            if kind == "static":
                bag.write(t, "/tf_static", m.tf(t, STATIC))
            elif kind == "tf50":
                bag.write(t, "/tf", m.tf(t, [("odom", "base_footprint", motion.odom_base(s)),
                                             ("torso_lift_link", "head_pan_link", motion.torso_pan(s)),
                                             ("head_pan_link", "head_tilt_link", motion.pan_tilt(s))]))
            elif kind == "tf10":
                bag.write(t, "/tf", m.tf(t, [("map", "odom", motion.T_map_odom)]))
            else:
                T = motion.camera_pose(s)
                key = k - k % step
                if key not in renders:
                    renders = {key: render(motion.camera_pose(s - (k - key) / rate_hz), intrinsics)}
                rgb, dep = renders[key]
                if k in blurred:
                    rgb = cv2.GaussianBlur(rgb, (0, 0), 4.0)
                if keep_truth:
                    truth[t] = (T, rgb, dep)
                else:
                    truth[t] = (T, None, None)
                if compressed:
                    bag.write(t, HEAD_RGB + "/compressed", m.compressed(t, CAMERA_FRAME, rgb))
                else:
                    bag.write(t, HEAD_RGB, m.image(t, CAMERA_FRAME, rgb, "rgb8"))
                bag.write(t, HEAD_INFO, m.camera_info(t, CAMERA_FRAME, intrinsics))
                if depth:
                    mm = np.round(dep * 1000).astype(np.uint16)
                    write_later(t + 1_000_000, HEAD_DEPTH, m.image(t + 1_000_000, CAMERA_FRAME, mm, "16UC1"))
                if hand_camera:
                    write_later(t + 2_000_000, HAND_RGB, m.image(t + 2_000_000, "hand_camera_frame", hand_img, "rgb8"))
                    write_later(t + 2_000_000, HAND_INFO, m.camera_info(t + 2_000_000, "hand_camera_frame", hand_intr))
        while later:
            t_l, _, topic, msg = heapq.heappop(later)
            bag.write(t_l, topic, msg)
    finally:
        bag.close()
    return bag.files, truth
