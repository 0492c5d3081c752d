"""Shared helpers of the ingest/export tests (imported by test_ingest_*.py and test_export_{mcap,colmap}.py):
a small demo home (ltrrie.synth.demo) rendered with the project's raycast backend, real ROS 2 MCAP logs written
with mcap_ros2.writer.Writer of a robot driving through it, and a small rendered environment written through the
ingest writer.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ltrrie.core.frames import intrinsics_from_hfov


# -- a demo home and the project's renderer ---------------------------------------------------------------------
@dataclass
class Home:
    """The largest ground-floor room of a small demo home, and a renderer for it."""

    backend: object
    rect: tuple  # x0, y0, x1, y1 of the room (world metres)
    floor_z: float

    def at(self, fx: float, fy: float, height: float) -> np.ndarray:
        """A point at fractions (fx, fy) of the room's extent, ``height`` above its floor."""
        x0, y0, x1, y1 = self.rect
        return np.array([x0 + fx * (x1 - x0), y0 + fy * (y1 - y0), self.floor_z + height])

    def render(self, camera_to_world, intr) -> tuple[np.ndarray, np.ndarray]:
        """(rgb uint8 (H, W, 3), depth metres (H, W), z along the optical axis)."""
        r = self.backend.render(intr, np.asarray(camera_to_world, dtype=float), instances=False)
        return r.rgb, r.depth.astype(np.float64)


@pytest.fixture(scope="session")
def home(tmp_path_factory) -> Home:
    from ltrrie.stages.render.raycast import RaycastBackend
    from ltrrie.stages.scan import scan
    from ltrrie.synth import demo
    from ltrrie.sources import load_scene

    root = tmp_path_factory.mktemp("demo_home")
    (h,) = demo.generate(root / "raw", hm3d=1, mp3d=0, seed=3, size="small")
    scan(root / "raw", root / "build")
    loaded = load_scene(root / "build" / "scenes" / h.env_id / "scene.json")
    rooms = [r for r in h.rooms if r["level"] == 0]
    room = max(rooms, key=lambda r: (r["rect"][2] - r["rect"][0]) * (r["rect"][3] - r["rect"][1]))
    return Home(RaycastBackend(loaded), tuple(room["rect"]), float(h.floor_heights[0]))


def look_at(position, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """camera_to_world (OpenCV axes) of a camera at ``position`` looking at ``target``."""
    p, t = np.asarray(position, float), np.asarray(target, float)
    z = t - p
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, p
    return T


# -- ROS 2 message definitions (as ROS 2 bags store them: the type, then each dependency after a separator) -----
SEP = "=" * 80 + "\n"
_DEFS = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "sensor_msgs/RegionOfInterest": "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/Transform": "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
    "geometry_msgs/TransformStamped": ("std_msgs/Header header\nstring child_frame_id\n"
                                       "geometry_msgs/Transform transform\n"),
}
_TOP = {
    "sensor_msgs/msg/Image": ("std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
                              "uint8 is_bigendian\nuint32 step\nuint8[] data\n",
                              ["std_msgs/Header", "builtin_interfaces/Time"]),
    "sensor_msgs/msg/CompressedImage": ("std_msgs/Header header\nstring format\nuint8[] data\n",
                                        ["std_msgs/Header", "builtin_interfaces/Time"]),
    "sensor_msgs/msg/CameraInfo": ("std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n"
                                   "float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n"
                                   "uint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
                                   ["std_msgs/Header", "builtin_interfaces/Time", "sensor_msgs/RegionOfInterest"]),
    "tf2_msgs/msg/TFMessage": ("geometry_msgs/TransformStamped[] transforms\n",
                               ["geometry_msgs/TransformStamped", "std_msgs/Header", "builtin_interfaces/Time",
                                "geometry_msgs/Transform", "geometry_msgs/Vector3", "geometry_msgs/Quaternion"]),
}


def msgdef(name: str) -> str:
    text, deps = _TOP[name]
    return text + "".join(SEP + f"MSG: {d}\n" + _DEFS[d] for d in deps)


def stamp(t_ns: int) -> dict:
    return {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000}


def header(t_ns: int, frame: str) -> dict:
    return {"stamp": stamp(t_ns), "frame_id": frame}


def tf_msg(t_ns: int, parent: str, child: str, T: np.ndarray) -> dict:
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    return {"header": header(t_ns, parent), "child_frame_id": child,
            "transform": {"translation": dict(zip("xyz", map(float, T[:3, 3]))),
                          "rotation": dict(zip("xyzw", map(float, q)))}}


def camera_info_msg(t_ns: int, frame: str, intr: dict, D=(0.0, 0.0, 0.0, 0.0, 0.0)) -> dict:
    fx, fy, cx, cy = intr["fx"], intr["fy"], intr["cx"] - 0.5, intr["cy"] - 0.5  # ROS: pixel centres at integers
    return {"header": header(t_ns, frame), "height": intr["height"], "width": intr["width"],
            "distortion_model": "plumb_bob", "d": list(D), "k": [fx, 0, cx, 0, fy, cy, 0, 0, 1],
            "r": [1, 0, 0, 0, 1, 0, 0, 0, 1], "p": [fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0],
            "binning_x": 0, "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}


def image_msg(t_ns: int, frame: str, img: np.ndarray, encoding: str) -> dict:
    h, w = img.shape[:2]
    data = np.ascontiguousarray(img).tobytes()
    return {"header": header(t_ns, frame), "height": h, "width": w, "encoding": encoding, "is_bigendian": 0,
            "step": len(data) // h, "data": data}


# -- a robot: map -> odom -> base_link -> head_camera -> head_camera_optical -----------------------------------
def rt(yaw=0.0, pitch=0.0, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("zy", [yaw, pitch]).as_matrix()
    T[:3, 3] = t
    return T


T_BASE_HEAD = rt(0.0, math.radians(8.0), (0.12, 0.0, 1.05))  # head tilted 8 degrees down (about +y)
T_HEAD_OPTICAL = np.eye(4)
T_HEAD_OPTICAL[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # optical z = body x, x = -body y, y = -body z


class Robot:
    """Starts near a corner of the home's room, facing across it; odom is turned 10 degrees from map."""

    def __init__(self, home: Home):
        self.T_map_odom = rt(math.radians(10.0), 0.0, home.at(0.15, 0.1, 0.0))

    @staticmethod
    def odom_base(t_s: float) -> np.ndarray:
        """Straight line at constant speed and constant turn rate: exactly what lerp + slerp reproduce."""
        return rt(0.35 * t_s, 0.0, (0.45 * t_s, 0.3 * t_s, 0.0))

    def camera_pose(self, t_s: float) -> np.ndarray:
        return self.T_map_odom @ self.odom_base(t_s) @ T_BASE_HEAD @ T_HEAD_OPTICAL


def write_robot_log(path, home: Home, *, n_images=12, width=320, height=240, blurred=(), compressed=False,
                    depth=True, camera_info=True, static_head=True, encoding="rgb8", extra_image_topic=None,
                    truncate=None, tf_end_s=None):
    """A ROS 2 MCAP log: images at 10 Hz (stamps between tf samples), /tf at 30 Hz (odom -> base_link) and 2 Hz
    (map -> odom), /tf_static for the head links. Returns {image stamp ns: (camera_to_world, rgb, depth_m)}."""
    import cv2
    from mcap_ros2.writer import Writer

    intr = intrinsics_from_hfov(width, height, 60.0)
    robot = Robot(home)
    truth = {}
    with open(path, "wb") as f:
        w = Writer(f)
        s_img = w.register_msgdef("sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image",
                                  msgdef("sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"))
        s_raw = s_img if not compressed else w.register_msgdef("sensor_msgs/msg/Image", msgdef("sensor_msgs/msg/Image"))
        s_info = w.register_msgdef("sensor_msgs/msg/CameraInfo", msgdef("sensor_msgs/msg/CameraInfo"))
        s_tf = w.register_msgdef("tf2_msgs/msg/TFMessage", msgdef("tf2_msgs/msg/TFMessage"))
        events = []  # (t_ns, order, topic, schema, msg)
        t_end = n_images * 0.1 + 0.3 if tf_end_s is None else tf_end_s
        if static_head:
            events.append((0, 0, "/tf_static", s_tf, {"transforms": [
                tf_msg(0, "base_link", "head_camera", T_BASE_HEAD),
                tf_msg(0, "head_camera", "head_camera_optical", T_HEAD_OPTICAL)]}))
        for k in range(int(t_end * 30) + 1):
            t = round(k * 1e9 / 30)
            tr = tf_msg(t, "odom", "base_link", robot.odom_base(t / 1e9))
            events.append((t, 1, "/tf", s_tf, {"transforms": [tr]}))
        for k in range(int(t_end * 2) + 2):
            t = k * 500_000_000
            events.append((t, 1, "/tf", s_tf, {"transforms": [tf_msg(t, "map", "odom", robot.T_map_odom)]}))
        for k in range(n_images):
            t = 100_000_000 + k * 100_000_000 + 13_000_000  # 0.113 s, 0.213 s, ...: never on a tf sample
            T = robot.camera_pose(t / 1e9)
            rgb, dep = home.render(T, intr)
            if k in blurred:
                rgb = cv2.GaussianBlur(rgb, (0, 0), 4.0)
            truth[t] = (T, rgb, dep)
            if compressed:
                ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 92])
                msg = {"header": header(t, "head_camera_optical"), "format": "jpeg", "data": buf.tobytes()}
            elif encoding == "bgr8":
                msg = image_msg(t, "head_camera_optical", rgb[:, :, ::-1], "bgr8")
            else:
                msg = image_msg(t, "head_camera_optical", rgb, encoding)
            events.append((t, 2, "/head_camera/image_raw", s_img, msg))
            if extra_image_topic:
                events.append((t, 2, extra_image_topic, s_img, msg))
            if camera_info:
                info = camera_info_msg(t, "head_camera_optical", intr)
                events.append((t, 2, "/head_camera/camera_info", s_info, info))
            if depth:
                mm = np.round(dep * 1000).astype(np.uint16)
                events.append((t + 2_000_000, 3, "/head_camera/depth/image_raw", s_raw,
                               image_msg(t + 2_000_000, "head_camera_optical", mm, "16UC1")))
        events.sort(key=lambda e: (e[0], e[1]))
        for t, _, topic, schema, msg in events:
            w.write_message(topic, schema, msg, log_time=t, publish_time=t)
        w.finish()
    if truncate:
        data = open(path, "rb").read()
        open(path, "wb").write(data[: int(len(data) * truncate)])
    return truth, intr


# -- a small rendered environment (views.jsonl + images + depth), written through the ingest writer ----------
def write_rendered_env(build, env_id: str, home: Home, n=6, width=320, height=240, depth=True, view_ids=None):
    """Views on a small circle in the middle of the room, looking outwards."""
    from ltrrie.sources.robot.writer import EnvWriter

    intr = intrinsics_from_hfov(width, height, 60.0)
    w = EnvWriter(build, env_id)
    poses = []
    c = home.at(0.5, 0.5, 1.0)
    for k in range(n):
        a = 2 * math.pi * k / n
        p = c + (0.5 * math.cos(a), 0.5 * math.sin(a), 0.05 * k)
        T = look_at(p, c + (3 * math.cos(a + 0.7), 3 * math.sin(a + 0.7), -0.1))
        rgb, dep = home.render(T, intr)
        w.add_view(rgb, intr, T, depth=dep if depth else None, viewpoint_id=f"vp{k // 3}",
                   view_id=view_ids[k] if view_ids else None,
                   yaw_offset_deg=[-60.0, 0.0, 60.0][k % 3], renderer="test-raycast")
        poses.append(T)
    w.finish(scene_id=env_id, files={}, world_frame="world: demo home", report={}, source="generic")
    return poses
