"""One ingest for every robot log: MCAP files (``ingest mcap``), ROS 1 bags and ROS 2 bag folders (``ingest
rosbag``). A reader (:class:`RobotLog`: :mod:`~ltrrie.sources.robot.mcap_ros2`, :mod:`~ltrrie.sources.robot.rosbag`)
yields decoded messages in log order; everything after it is shared: topic choice, the tf buffer, keyframe
selection, undistortion and the writer.

One pass over the log, streaming: tf (``/tf``, ``/tf_static``) and camera info fill their buffers as they come;
each colour frame waits (with its message, not decoded) until tf has samples past its stamp and the depth frames
around it have been read (all those logged before images or depth frames stamped DEPTH_WAIT_NS after it: header
stamps need not come in log order), then gets its pose (the tf chain from the world frame to the camera frame of
the image header, interpolated at the image stamp) and goes to keyframe selection, which decodes its image only
when the motion thresholds (or the stops) would keep it. Kept frames are written at once, with the registered depth
frame whose header stamp is nearest the image's, at most DEPTH_MAX_DT_NS away. What is held at any moment is the
waiting messages and depth frames of half a second and tf samples of the last seconds, whatever the length of the
log.
"""
from __future__ import annotations

import bisect
import heapq
from pathlib import Path
from typing import Iterator, Optional


from ltrrie.core.errors import InputError
from ltrrie.core.progress import progress
from ltrrie.sources.robot.keyframes import FrameInfo, Keyframe, Selector, sharpness
from ltrrie.sources.robot.messages import (
    CAMERA_INFO_TYPES, IMAGE_COMPRESSED, IMAGE_TYPES, TF_TYPES, CameraModel, MessageError, Undistorter, camera_model,
    compressed_kind, decode_colour, decode_depth, field, image_meta, payload, transforms,
)
from ltrrie.sources.robot.options import McapIngestOptions
from ltrrie.sources.robot.tf import TfBuffer, TfError, TfNoPath
from ltrrie.sources.robot.writer import EnvWriter, count_reasons

DEPTH_MAX_DT_NS = 25_000_000  # a colour frame pairs with the depth frame of the nearest stamp, at most 25 ms away
TF_WAIT_NS = 2_000_000_000  # a frame waits for tf samples after its stamp until images this much later are read
DEPTH_WAIT_NS = 500_000_000  # ... and for depth frames around it (logged in any order) until images or depth
# frames stamped this much later are read; depth frames are kept that long behind the newest image too
TF_KEEP_NS = 10_000_000_000  # tf samples older than this before the oldest waiting frame are dropped
KEYFRAME_OPTIONS = ("blur_threshold", "min_translation", "min_rotation", "stop_radius", "stop_yaw_tolerance")

# Toyota HSR (ROS 1 Noetic): the head RGB-D camera the defaults choose among the robot's cameras
HSR_HEAD_RGB = "/hsrb/head_rgbd_sensor/rgb/image_rect_color"
HSR_HEAD_DEPTH = "/hsrb/head_rgbd_sensor/depth_registered/image_rect_raw"


class RobotLog:
    """What the ingest needs of a log reader. ``path``: named in errors; ``files``: scene.json's files;
    ``notes``: what the reader found (a bag cut off while recording, ...), for the report."""

    path: Path
    files: dict
    scene_id: str
    renderer: str = "log"
    damaged_hint: str = ""
    notes: list

    def topics(self) -> dict[str, str]:  # pragma: no cover - interface
        """topic -> message type name (ROS 2 ``pkg/msg/Type`` or Foxglove ``foxglove.Type``)."""
        raise NotImplementedError

    def check_encoding(self, topic: str) -> None:
        """An error when the topic's messages are in an encoding this reader does not decode."""

    def count(self, topic: str) -> Optional[int]:
        return None

    def iter(self, topics: list[str]) -> Iterator[tuple[str, str, int, object]]:  # pragma: no cover - interface
        """(topic, type name, log time ns, decoded message) in log-time order."""
        raise NotImplementedError

    def close(self) -> None:
        pass

    def note_damage(self, where, last, e: Exception, fix: str) -> None:
        """A note that damage ended the log at ``where`` after the message ``last`` ((topic, log time) or None)."""
        after = f" after the message on {last[0]} at {_t(last[1])}" if last else ""
        self.notes.append(f"{where}: damaged, read as far as it goes{after} ({type(e).__name__}: {e}); {fix}")


def _t(t_ns: int) -> str:
    return f"t={t_ns / 1e9:.6f}s"


class _Batched:
    """Progress in steps of ``every`` frames (a plain-text log gets a line per step, not per frame)."""

    def __init__(self, advance, every: int = 50):
        self._advance, self._every, self._n = advance, every, 0

    def __call__(self) -> None:
        self._n += 1
        if self._n >= self._every:
            self.flush()

    def flush(self) -> None:
        if self._n:
            self._advance(self._n)
            self._n = 0


# -- topics ---------------------------------------------------------------------------------------------------
def camera_base(topic: str) -> str:
    """The camera's image topic without an image_transport suffix (``.../image_rect_color/compressed``)."""
    for suffix in ("/compressed", "/compressedDepth", "/theora"):
        if topic.endswith(suffix):
            return topic[: -len(suffix)]
    return topic


def _namespace(topic: str) -> str:
    return camera_base(topic).rsplit("/", 1)[0]


def _common_prefix(a: str, b: str) -> int:
    n = 0
    for x, y in zip(a.strip("/").split("/"), b.strip("/").split("/")):
        if x != y:
            break
        n += 1
    return n


def _check_given(log: RobotLog, given: str, types: set[str], what: str, option: str) -> str:
    found = {t: ty for t, ty in log.topics().items() if ty in types}
    if given not in log.topics():
        raise InputError(log.path, f"{option} {given}: no such topic; {what} topics: {sorted(found) or 'none'}")
    if given not in found:
        raise InputError(log.path, f"{option} {given} is a {log.topics()[given]} topic, not a {what} topic "
                                   f"(types: {sorted(types)}); {what} topics: {sorted(found) or 'none'}")
    return given


def _none_found(log: RobotLog, types: set[str], what: str) -> InputError:
    return InputError(log.path, f"no {what} topic (message types {sorted(types)}); topics in the log: "
                                f"{sorted(f'{t} ({ty})' for t, ty in log.topics().items())}")


def pick_image_topic(log: RobotLog, given: Optional[str]) -> str:
    """The colour camera: the given topic, else the one camera whose images are in the log (a camera's raw and
    ``/compressed`` topics are one camera: raw preferred); among several, HSR's head camera."""
    if given:
        return _check_given(log, given, IMAGE_TYPES, "image", "--image-topic")
    colour = sorted(t for t, ty in log.topics().items() if ty in IMAGE_TYPES and "depth" not in t.lower())
    if not colour:
        raise _none_found(log, IMAGE_TYPES, "image")
    cameras: dict[str, list[str]] = {}
    for t in colour:
        cameras.setdefault(camera_base(t), []).append(t)
    if len(cameras) > 1 and HSR_HEAD_RGB in cameras:
        cameras = {HSR_HEAD_RGB: cameras[HSR_HEAD_RGB]}
    if len(cameras) > 1:
        raise InputError(log.path, f"several image topics: {colour}; choose one with --image-topic")
    (base, topics), = cameras.items()
    return base if base in topics else topics[0]


def pick_camera_info_topic(log: RobotLog, given: Optional[str], image_topic: str) -> str:
    """The given topic, else ``camera_info`` beside the image topic, else the one CameraInfo topic in its
    namespace, else the only one."""
    if given:
        return _check_given(log, given, CAMERA_INFO_TYPES, "camera info", "--camera-info-topic")
    cands = sorted(t for t, ty in log.topics().items() if ty in CAMERA_INFO_TYPES)
    if not cands:
        raise _none_found(log, CAMERA_INFO_TYPES, "camera info")
    ns = _namespace(image_topic)
    if f"{ns}/camera_info" in cands:
        return f"{ns}/camera_info"
    same_ns = [t for t in cands if t.rsplit("/", 1)[0] == ns]
    if len(same_ns) == 1:
        return same_ns[0]
    if len(cands) > 1:
        raise InputError(log.path, f"several camera info topics: {cands}, none beside {image_topic}; choose one with "
                                   "--camera-info-topic")
    return cands[0]


def pick_depth_topic(log: RobotLog, given: Optional[str], image_topic: str) -> tuple[str, bool, Optional[str]]:
    """(depth topic or '', chosen automatically, a note). Unset: among the image topics with 'depth' in their
    name, the one of the colour camera's sensor (longest common namespace with the image topic), registered,
    raw before compressed; HSR's registered head depth among equals."""
    if given is not None:
        return (_check_given(log, given, IMAGE_TYPES, "image", "--depth-topic") if given else ""), False, None
    cands = sorted(t for t, ty in log.topics().items()
                   if ty in IMAGE_TYPES and "depth" in t.lower() and t != image_topic)
    if len(cands) <= 1:
        return (cands[0] if cands else ""), True, None

    def rank(t):
        return (_common_prefix(_namespace(t), _namespace(image_topic)), "registered" in t.lower())

    best = max(rank(t) for t in cands)
    top = [t for t in cands if rank(t) == best]
    bases = sorted({camera_base(t) for t in top})
    if len(bases) > 1 and HSR_HEAD_DEPTH in bases:
        bases = [HSR_HEAD_DEPTH]
    if len(bases) > 1:
        return "", True, f"no depth written: several depth topics {cands}; choose one with --depth-topic"
    raw = [t for t in top if camera_base(t) == bases[0] and log.topics()[t] not in IMAGE_COMPRESSED]
    return (raw or [t for t in top if camera_base(t) == bases[0]])[0], True, None


# -- the ingest -----------------------------------------------------------------------------------------------
class _Cameras:
    """Camera models over time, kept only where they change (a log repeats the same one with every frame)."""

    def __init__(self):
        self.times: list[int] = []
        self.models: list[CameraModel] = []

    def add(self, cam: CameraModel) -> None:
        if self.models and self.models[-1].key() == cam.key():
            return
        i = bisect.bisect_right(self.times, cam.t_ns)
        self.times.insert(i, cam.t_ns)
        self.models.insert(i, cam)

    def at(self, t_ns: int) -> CameraModel:
        i = bisect.bisect_right(self.times, t_ns) - 1
        return self.models[max(i, 0)]


class _Frame:
    __slots__ = ("index", "t_ns", "meta", "msg", "camera_frame", "rgb", "depth_msg", "info", "cam")

    def __init__(self, index, t_ns, meta, msg, camera_frame):
        self.index, self.t_ns, self.meta, self.msg, self.camera_frame = index, t_ns, meta, msg, camera_frame
        self.rgb = self.depth_msg = self.info = self.cam = None


def ingest_log(log: RobotLog, build, env_id: str, opt: McapIngestOptions, stops, overwrite: bool,
               quiet: bool) -> Path:
    """``BUILD/scenes/<env_id>/`` from an open log (see the module docstring)."""
    return _Ingest(log, build, env_id, opt, stops, overwrite, quiet).run()


class _Ingest:
    def __init__(self, log: RobotLog, build, env_id, opt, stops, overwrite, quiet):
        self.log, self.path, self.opt, self.stops = log, log.path, opt, stops
        self.build, self.env_id, self.overwrite, self.quiet = build, env_id, overwrite, quiet
        self.notes: list[str] = []
        self.image_topic = pick_image_topic(log, opt.image_topic)
        self.info_topic = pick_camera_info_topic(log, opt.camera_info_topic, self.image_topic)
        self.depth_topic, self.auto_depth, note = pick_depth_topic(log, opt.depth_topic, self.image_topic)
        if note:
            self.notes.append(note)
        self.tf_topics = sorted(t for t, ty in log.topics().items() if ty in TF_TYPES)
        if not self.tf_topics:
            raise InputError(self.path, "no tf topic (tf2_msgs/msg/TFMessage on /tf, /tf_static, or "
                                        "foxglove.FrameTransform): the camera pose is unknown")
        for t in [self.image_topic, self.info_topic, *self.tf_topics, self.depth_topic]:
            if t:
                log.check_encoding(t)
        if log.count(self.info_topic) == 0:
            raise InputError(self.path, f"missing camera info: {self.info_topic} has no messages, so the intrinsics "
                                        "are unknown")
        self.tf = TfBuffer()
        self.cams = _Cameras()
        self.world = opt.frame
        self.camera_frame: Optional[str] = None
        self.selector = Selector(opt, stops)
        self.undistort = Undistorter()
        self.waiting: list = []  # heap of (t_ns, index, _Frame)
        self.held: dict[int, _Frame] = {}  # frames the selector may still keep
        self.depths: list = []  # (t_ns, read number, meta, msg) of recent depth frames, in stamp order
        self.depth_frame_checked = False
        self.depth_seen = 0
        self.n_images = 0
        self.unstamped = 0
        self.no_depth = 0
        self.kept: list[tuple[int, int]] = []  # (t_ns, index) of written frames
        self.frame_t: dict[int, int] = {}  # index -> t_ns of dropped frames (for the report)
        self.tf_messages = 0

    # -- reading ----------------------------------------------------------------------------------------------
    def run(self) -> Path:
        topics = self.tf_topics + [self.info_topic, self.image_topic] + ([self.depth_topic] if self.depth_topic else [])
        self.writer = EnvWriter(self.build, self.env_id, overwrite=self.overwrite, view_prefix="frame")
        with self.writer, progress(f"{self.env_id}: reading {self.image_topic}", self.log.count(self.image_topic),
                                   quiet=self.quiet) as advance:
            self.advance = _Batched(advance)
            image, info, depth = self.image_topic, self.info_topic, self.depth_topic
            for topic, sname, log_t, msg in self.log.iter(topics):
                if topic == image:
                    self._image(sname, log_t, msg)
                elif topic == info:
                    self._info(topic, log_t, msg)
                elif topic == depth:
                    self._depth(sname, log_t, msg)
                else:
                    self._tf(topic, sname, msg)
                self._resolve()
            self._resolve(done=True)
            self._finish_selection()
            self.advance.flush()
            return self._finish()

    def _tf(self, topic, sname, msg) -> None:
        static = topic.rstrip("/").endswith("tf_static")
        for parent, child, t_ns, tr, q in transforms(msg, sname):
            try:
                self.tf.add(parent, child, t_ns, tr, q, static=static)
            except TfError as e:
                raise InputError(self.path, f"{topic}: {e}") from None
        self.tf_messages += 1
        if self.tf_messages % 2000 == 0:
            oldest = self.waiting[0][0] if self.waiting else self._last_t
            self.tf.prune(oldest - TF_KEEP_NS)

    _last_t = 0  # the latest image stamp read
    _last_depth_t = -1  # the latest depth stamp read

    def _info(self, topic, log_t, msg) -> None:
        try:
            self.cams.add(camera_model(msg))
        except MessageError as e:
            raise InputError(self.path, f"{topic} at {_t(log_t)}: {e}") from None

    def _image(self, sname, log_t, msg) -> None:
        meta = image_meta(msg, sname)
        t_ns = meta.t_ns or log_t
        self.unstamped += not meta.t_ns
        f = _Frame(self.n_images, t_ns, meta, msg, self.opt.camera_frame or meta.frame_id)
        self.n_images += 1
        self._last_t = max(self._last_t, t_ns)
        heapq.heappush(self.waiting, (t_ns, f.index, f))

    def _depth(self, sname, log_t, msg) -> None:
        meta = image_meta(msg, sname)
        t_ns = meta.t_ns or log_t
        self.depth_seen += 1
        self._last_depth_t = max(self._last_depth_t, t_ns)
        if self.depth_topic:
            bisect.insort(self.depths, (t_ns, self.depth_seen, meta, msg))  # (t_ns, n) unique: meta never compared

    def _depth_problem(self, problem: str) -> None:
        if not self.auto_depth:
            raise InputError(self.path, problem)
        self.notes.append(f"no depth written: {problem}")
        self.depth_topic = ""
        self.depths.clear()

    def _ready(self, f: _Frame, done: bool) -> bool:
        """Whether a waiting frame can get its pose and depth now. Times are the logged stamps (the log's own
        clock may differ from them): tf has samples past the frame's stamp and, with depth, images or depth frames
        stamped DEPTH_WAIT_NS later were read (stamps may come out of log order: a depth frame stamped past it says
        nothing of those logged after it; waiting that long also hands frames to the selection in stamp order); or
        images TF_WAIT_NS later have been read (then the pose is looked up as far as tf goes)."""
        if done or self._last_t >= f.t_ns + TF_WAIT_NS:
            return True
        if not self.cams.models:
            return False
        if self.depth_topic and max(self._last_t, self._last_depth_t) < f.t_ns + DEPTH_WAIT_NS:
            return False
        cf = f.camera_frame or self.cams.at(f.t_ns).frame_id
        return bool(cf) and self.tf.covers(cf, f.t_ns) and (not self.world or self.tf.covers(self.world, f.t_ns))

    def _resolve(self, done: bool = False) -> None:
        while self.waiting and self._ready(self.waiting[0][2], done):
            _, _, f = heapq.heappop(self.waiting)
            self._select(f)
            self.advance()
        # a frame still to come may be stamped up to DEPTH_WAIT_NS before the newest image (as the wait allows)
        oldest = min(self.waiting[0][0] if self.waiting else self._last_t, self._last_t - DEPTH_WAIT_NS)
        del self.depths[:bisect.bisect_left(self.depths, (oldest - DEPTH_MAX_DT_NS,))]

    def _select(self, f: _Frame) -> None:
        if not self.cams.models:
            raise InputError(self.path, f"missing camera info: {self.info_topic} has no messages before the end of "
                                        "the log, so the intrinsics are unknown")
        where = f"{self.image_topic} at {_t(f.t_ns)}"
        cam = f.cam = self.cams.at(f.t_ns)
        w, h = field(f.msg, "width"), field(f.msg, "height")
        if not f.meta.compressed and w is not None and (cam.width, cam.height) != (int(w), int(h)):
            raise InputError(self.path, f"{where}: image is {w}x{h} but the camera info on {self.info_topic} at "
                                        f"{_t(cam.t_ns)} says {cam.width}x{cam.height}")
        cf = f.camera_frame or cam.frame_id
        if not cf:
            raise InputError(self.path, f"{where}: the image header has no frame_id; pass --camera-frame")
        if self.camera_frame is None:
            self.camera_frame = cf
            self.world = _world_frame(self.tf, self.world, cf, self.path, where)
        T, dropped = None, None
        try:
            T = self.tf.lookup(self.world, cf, f.t_ns)
        except TfNoPath as e:
            raise InputError(self.path, f"{where}: {e}") from None
        except TfError as e:
            dropped = f"no camera pose: {e}"
        info = FrameInfo(f.index, f.t_ns, T, None, dropped)
        f.info = info
        self.frame_t[f.index] = f.t_ns
        kept = self.selector.offer(info, lambda: self._measure(f, where))
        if f.index in self.selector.pending:
            self._pair_depth(f)
            self.held[f.index] = f
        for k in kept:
            self._pair_depth(f)
            self._write(f, k)
        for i in [i for i in self.held if i not in self.selector.pending]:
            del self.held[i]

    def _measure(self, f: _Frame, where: str) -> float:
        try:
            rgb = decode_colour(f.msg, f.meta)
        except MessageError as e:
            raise InputError(self.path, f"{where}: {e}") from None
        cam = f.cam
        if (cam.width, cam.height) != (rgb.shape[1], rgb.shape[0]):
            raise InputError(self.path, f"{where}: image is {rgb.shape[1]}x{rgb.shape[0]} but the camera info on "
                                        f"{self.info_topic} at {_t(cam.t_ns)} says {cam.width}x{cam.height}")
        f.rgb = rgb
        return sharpness(rgb)

    def _pair_depth(self, f: _Frame) -> None:
        if not self.depth_topic or not self.depths:
            return
        if not self.depth_frame_checked:
            self.depth_frame_checked = True
            frame = self.depths[0][2].frame_id
            if frame and frame != self.camera_frame:
                self._depth_problem(f"{self.depth_topic} is in frame {frame!r}, not the colour camera's "
                                    f"{self.camera_frame!r}: only depth registered to the colour image is supported")
                return
        # the nearest stamp; of two as near the earlier, of equal stamps the first read
        i = bisect.bisect_left(self.depths, (f.t_ns,))
        best = None
        if i > 0:
            before = self.depths[i - 1][0]
            best = self.depths[bisect.bisect_left(self.depths, (before,))]
        if i < len(self.depths) and (best is None or self.depths[i][0] - f.t_ns < f.t_ns - best[0]):
            best = self.depths[i]
        if best is not None and abs(best[0] - f.t_ns) <= DEPTH_MAX_DT_NS:
            f.depth_msg = (best[0], best[2], best[3])

    def _write(self, f: _Frame, k: Keyframe) -> None:
        cam = f.cam
        if f.meta.compressed and compressed_kind(f.meta.encoding) == "jpeg" and not cam.distorted:
            rgb, jpeg = None, payload(f.msg)
        else:
            rgb, jpeg = self.undistort(f.rgb if f.rgb is not None else decode_colour(f.msg, f.meta), cam), None
        depth = None
        if f.depth_msg is not None:
            t_d, meta, msg = f.depth_msg
            where = f"{self.depth_topic} at {_t(t_d)}"
            try:
                depth = decode_depth(msg, meta)
            except MessageError as e:
                raise InputError(self.path, f"{where}: {e}") from None
            if depth.shape != (cam.height, cam.width):
                raise InputError(self.path, f"{where}: depth is {depth.shape[1]}x{depth.shape[0]}, the colour image "
                                            f"{cam.width}x{cam.height}: only registered depth is supported")
            depth = self.undistort(depth, cam, nearest=True)
        elif self.depth_topic:
            self.no_depth += 1
        self.writer.add_view(rgb, cam.intrinsics(), f.info.camera_to_world, jpeg=jpeg, depth=depth,
                             viewpoint_id=k.viewpoint, yaw_offset_deg=k.yaw_offset_deg, timestamp_ns=f.t_ns,
                             renderer=self.log.renderer)
        self.kept.append((f.t_ns, f.index))
        f.msg = f.rgb = f.depth_msg = None

    def _finish_selection(self) -> None:
        for k in self.selector.finish():
            self._write(self.held.pop(k.index), k)
        self.held.clear()

    # -- the report -------------------------------------------------------------------------------------------
    def _finish(self) -> Path:
        path = self.path
        # where the reader stopped at damage, the topic's messages may all lie beyond it: say so
        damage = "".join(f"; {n}" for n in self.log.notes if "damaged" in n or "cut" in n)
        none = f"has no messages{' that can be read' if damage else ''}{damage}"
        if not self.n_images:
            raise InputError(path, f"{self.image_topic} {none}")
        if self.opt.depth_topic and self.depth_topic and not self.depth_seen:
            raise InputError(path, f"{self.depth_topic} {none}")
        notes = list(self.log.notes) + self.notes
        if self.unstamped:
            notes.append(f"{self.unstamped} images have no header stamp: their log time is used")
        if self.depth_topic and not self.depth_seen:
            notes.append(f"no depth written: {self.depth_topic} has no messages")
            self.depth_topic = ""
        if self.no_depth:
            notes.append(f"{self.no_depth} kept frames have no depth frame within {DEPTH_MAX_DT_NS / 1e6:g} ms")
        self.writer.views.sort(key=lambda v: (v.timestamp_ns, v.view_id))
        reasons = self.selector.reasons
        dropped = [{"t_ns": self.frame_t[i], "reason": r} for i, r in sorted(reasons.items())]
        report = {
            "source": str(path.resolve()),
            "image_topic": self.image_topic,
            "camera_info_topic": self.info_topic,
            "depth_topic": self.depth_topic or None,
            "world_frame": self.world,
            "camera_frame": self.camera_frame,
            "frames_read": self.n_images,
            "kept": len(self.kept),
            "dropped_by_reason": count_reasons(r["reason"] for r in dropped),
            "dropped": dropped,
            "keyframes": self.opt.model_dump(include=set(KEYFRAME_OPTIONS)) | {"stops": len(self.stops or [])},
            "notes": notes,
        }
        return self.writer.finish(
            scene_id=self.log.scene_id,
            files=self.log.files,
            world_frame=f"world: tf frame {self.world!r} of the log (ROS REP 103: right-handed, Z up, metres)",
            report=report,
        )


def _world_frame(tf: TfBuffer, given: Optional[str], camera_frame: str, path, where: str) -> str:
    if camera_frame not in tf.frames:
        raise InputError(path, f"{where}: the camera frame {camera_frame!r} is not in the tf tree "
                               f"(frames: {sorted(tf.frames)}); pass --camera-frame if the header is wrong")
    if given:
        if given.lstrip("/") not in tf.frames:
            raise InputError(path, f"--frame {given}: not in the tf tree (frames: {sorted(tf.frames)})")
        return given.lstrip("/")
    try:
        return tf.default_world(camera_frame)
    except TfError as e:
        raise InputError(path, f"{where}: {e}") from None
