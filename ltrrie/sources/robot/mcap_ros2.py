"""``ltrrie ingest mcap``: an environment from a robot's MCAP log (ROS 2, or the Foxglove JSON channels that
``ltrrie export-mcap`` writes).

Three passes over the log, each reading only the topics it needs through the MCAP index:
1. tf (``/tf``, ``/tf_static``) and camera info, small and kept in memory;
2. the image topic: time, camera pose (tf chained from the world frame to the camera frame of the image header,
   interpolated at the image stamp) and sharpness of every frame, then keyframe selection;
3. the image (and depth) topic again, writing only the kept frames.
"""
from __future__ import annotations

import bisect
from pathlib import Path
from typing import Optional

import numpy as np

from ltrrie.core.errors import InputError
from ltrrie.core.progress import progress
from ltrrie.sources.robot.ingester import Ingester
from ltrrie.sources.robot.keyframes import FrameInfo, read_stops, select, sharpness
from ltrrie.sources.robot.messages import (
    CAMERA_INFO_TYPES, IMAGE_TYPES, TF_TYPES, JsonDecoderFactory, MessageError, Undistorter, camera_model,
    compressed_kind, decode_colour, decode_depth, image_meta, payload, transforms,
)
from ltrrie.sources.robot.options import McapIngestOptions
from ltrrie.sources.robot.tf import TfBuffer, TfError, TfNoPath
from ltrrie.sources.robot.writer import EnvWriter, check_target, count_reasons

DEPTH_MAX_DT_NS = 25_000_000  # a depth frame pairs with the colour frame nearest in time, at most 25 ms away
KEYFRAME_OPTIONS = ("blur_threshold", "min_translation", "min_rotation", "stop_radius", "stop_yaw_tolerance")


class McapIngester(Ingester):
    """``ltrrie ingest mcap``: an environment from a robot's MCAP log."""

    name = "mcap"
    Options = McapIngestOptions

    def ingest(self, source, build, env_id: str, images=None, overwrite: bool = False, quiet: bool = True) -> Path:
        return ingest_mcap(source, build, env_id, self.options, overwrite=overwrite, quiet=quiet)


def _t(t_ns: int) -> str:
    return f"t={t_ns / 1e9:.6f}s"


class _Log:
    """An MCAP file opened for indexed reads, with clear errors for damaged files."""

    def __init__(self, path: Path):
        from mcap.exceptions import McapError
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

        self.path = path
        if not path.exists():
            raise InputError(path, "file not found")
        self._f = open(path, "rb")
        try:
            self.reader = make_reader(self._f, decoder_factories=[Ros2DecoderFactory(), JsonDecoderFactory()])
            summary = self.reader.get_summary()
        except (McapError, ValueError, EOFError, OSError):
            self._f.close()
            raise InputError(path, self._damage_report()) from None
        if summary is None:
            self._f.close()
            raise InputError(path, self._damage_report())
        self.summary = summary
        self.channels = {c.id: c for c in summary.channels.values()}
        self.schemas = summary.schemas
        self.counts = dict(summary.statistics.channel_message_counts) if summary.statistics else {}

    def _damage_report(self) -> str:
        """Scan the file as a stream to say how far it is readable (topic and time of the last good message)."""
        from mcap.stream_reader import StreamReader
        from mcap.records import Channel, Message

        n, last, channels = 0, None, {}
        try:
            with open(self.path, "rb") as f:
                for rec in StreamReader(f, skip_magic=False).records:
                    if isinstance(rec, Channel):
                        channels[rec.id] = rec.topic
                    elif isinstance(rec, Message):
                        n += 1
                        last = (channels.get(rec.channel_id, f"channel {rec.channel_id}"), rec.log_time)
        except Exception:  # noqa: BLE001 - the damage itself; what matters is how far we got
            pass
        where = (f"{n} messages are readable, the last on {last[0]} at {_t(last[1])}" if last
                 else "no message is readable")
        return (f"truncated or damaged MCAP: no valid summary/footer; {where}. "
                "Re-record, or repair it with `mcap recover` and ingest the recovered file")

    def topics_of(self, types: set[str]) -> dict[str, str]:
        out = {}
        for c in self.channels.values():
            s = self.schemas.get(c.schema_id)
            if s is not None and s.name in types:
                out[c.topic] = s.name
        return out

    def check_encoding(self, topic: str) -> None:
        for c in self.channels.values():
            if c.topic == topic and c.message_encoding not in ("cdr", "json"):
                raise InputError(self.path, f"{topic}: message encoding {c.message_encoding!r} is not read by ltrrie "
                                            "(supported: cdr, as ROS 2 writes; json, as ltrrie export-mcap writes)")

    def count(self, topic: str) -> Optional[int]:
        ids = [c.id for c in self.channels.values() if c.topic == topic]
        return sum(self.counts.get(i, 0) for i in ids) if self.counts else None

    def iter(self, topics: list[str]):
        """Yield (topic, schema name, log_time, decoded message); damage mid-file raises InputError naming the
        topic and time of the last good message."""
        from mcap.exceptions import McapError

        last = None
        try:
            for schema, channel, message, decoded in self.reader.iter_decoded_messages(topics=topics):
                last = (channel.topic, message.log_time)
                yield channel.topic, schema.name if schema else "", message.log_time, decoded
        except (McapError, ValueError, EOFError, OSError, KeyError) as e:
            after = f" after the message on {last[0]} at {_t(last[1])}" if last else ""
            raise InputError(self.path, f"damaged MCAP: cannot read further{after} ({type(e).__name__}: {e})") from None

    def close(self):
        self._f.close()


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


def _namespace(topic: str) -> str:
    return topic.rsplit("/", 1)[0]


def _pick(log: _Log, given: Optional[str], types: set[str], what: str, option: str,
          prefer_ns: Optional[str] = None, exclude_depth: bool = False) -> str:
    found = log.topics_of(types)
    if given:
        if given not in {c.topic for c in log.channels.values()}:
            raise InputError(log.path, f"{option} {given}: no such topic; {what} topics: {sorted(found) or 'none'}")
        if given not in found:
            raise InputError(log.path, f"{option} {given} is not a {what} topic (types: {sorted(types)})")
        return given
    cands = sorted(t for t in found if not (exclude_depth and "depth" in t.lower()))
    if not cands:
        raise InputError(log.path, f"no {what} topic (message types {sorted(types)}); topics in the log: "
                                   f"{sorted({c.topic for c in log.channels.values()})}")
    if len(cands) > 1 and prefer_ns is not None:
        same_ns = [t for t in cands if _namespace(t) == prefer_ns]
        if len(same_ns) == 1:
            return same_ns[0]
    if len(cands) > 1:
        raise InputError(log.path, f"several {what} topics: {cands}; choose one with {option}")
    return cands[0]


def ingest_mcap(log_path, build, env_id: str, opt: Optional[McapIngestOptions] = None, overwrite: bool = False,
                quiet: bool = False) -> Path:
    """``BUILD/scenes/<env_id>/`` from the log at ``log_path`` with the ingester's options (``ltrrie ingest mcap``'s
    flags, a build config's ``robot[].options``); ``opt.stops``, the stop points file, is read first."""
    opt = opt or McapIngestOptions()
    stops = read_stops(opt.stops) if opt.stops else None
    path = Path(log_path)
    check_target(build, env_id, overwrite)
    log = _Log(path)
    try:
        return _ingest(log, build, env_id, opt, stops, overwrite, quiet)
    finally:
        log.close()


def _ingest(log: _Log, build, env_id: str, opt: McapIngestOptions, stops, overwrite: bool, quiet: bool) -> Path:
    path = log.path
    notes: list[str] = []
    image_topic = _pick(log, opt.image_topic, IMAGE_TYPES, "image", "--image-topic", exclude_depth=True)
    info_topic = _pick(log, opt.camera_info_topic, CAMERA_INFO_TYPES, "camera info", "--camera-info-topic",
                       prefer_ns=_namespace(image_topic))
    depth_topic = opt.depth_topic
    if depth_topic is None:
        depth_cands = sorted(t for t in log.topics_of(IMAGE_TYPES) if "depth" in t.lower() and t != image_topic)
        depth_topic = depth_cands[0] if len(depth_cands) == 1 else ""
        if len(depth_cands) > 1:
            notes.append(f"no depth written: several depth topics {depth_cands}; choose one with --depth-topic")
        auto_depth = bool(depth_topic)
    else:
        auto_depth = False
        if depth_topic:
            _pick(log, depth_topic, IMAGE_TYPES, "image", "--depth-topic")

    # pass 1: tf and camera info
    tf_topics = sorted(log.topics_of(TF_TYPES))
    if not tf_topics:
        raise InputError(path, "no tf topic (tf2_msgs/msg/TFMessage on /tf, /tf_static, or foxglove.FrameTransform): "
                               "the camera pose is unknown")
    for t in [image_topic, info_topic, *tf_topics] + ([depth_topic] if depth_topic else []):
        log.check_encoding(t)
    tf = TfBuffer()
    infos: list = []
    for topic, sname, log_t, msg in log.iter(tf_topics + [info_topic]):
        if topic == info_topic:
            try:
                infos.append(camera_model(msg))
            except MessageError as e:
                raise InputError(path, f"{topic} at {_t(log_t)}: {e}") from None
            continue
        static = topic.rstrip("/").endswith("tf_static")
        for parent, child, t_ns, tr, q in transforms(msg, sname):
            try:
                tf.add(parent, child, t_ns, tr, q, static=static)
            except TfError as e:
                raise InputError(path, f"{topic}: {e}") from None
    if not infos:
        raise InputError(path, f"missing camera info: {info_topic} has no messages, so the intrinsics are unknown")
    infos.sort(key=lambda c: c.t_ns)
    info_times = [c.t_ns for c in infos]

    def info_at(t_ns: int):
        i = bisect.bisect_right(info_times, t_ns) - 1
        return infos[max(i, 0)]

    # pass 2: metadata of every frame
    frames: list[FrameInfo] = []
    unstamped = 0
    world = opt.frame
    camera_frame = None
    n_images = log.count(image_topic)
    with progress(f"{env_id}: reading {image_topic}", n_images, quiet=quiet) as advance:
        advance = _Batched(advance)
        for topic, sname, log_t, msg in log.iter([image_topic]):
            meta = image_meta(msg, sname)
            t_ns = meta.t_ns or log_t
            unstamped += not meta.t_ns
            where = f"{topic} at {_t(t_ns)}"
            try:
                rgb = decode_colour(msg, meta)
            except MessageError as e:
                raise InputError(path, f"{where}: {e}") from None
            cam = info_at(t_ns)
            if (cam.width, cam.height) != (rgb.shape[1], rgb.shape[0]):
                raise InputError(path, f"{where}: image is {rgb.shape[1]}x{rgb.shape[0]} but the camera info on "
                                       f"{info_topic} at {_t(cam.t_ns)} says {cam.width}x{cam.height}")
            cf = opt.camera_frame or meta.frame_id or cam.frame_id
            if not cf:
                raise InputError(path, f"{where}: the image header has no frame_id; pass --camera-frame")
            if camera_frame is None:
                camera_frame = cf
                world = _world_frame(tf, world, cf, path, where)
            T, dropped = None, None
            try:
                T = tf.lookup(world, cf, t_ns)
            except TfNoPath as e:
                raise InputError(path, f"{where}: {e}") from None
            except TfError as e:
                dropped = f"no camera pose: {e}"
            frames.append(FrameInfo(len(frames), t_ns, T, sharpness(rgb), dropped))
            advance()
        advance.flush()
    if unstamped:
        notes.append(f"{unstamped} images have no header stamp: their log time is used")
    if not frames:
        raise InputError(path, f"{image_topic} has no messages")

    kept, reasons = select(frames, opt, stops)

    # depth pairing: stamps of the depth topic, nearest to each kept frame
    depth_for: dict[int, int] = {}  # frame index -> depth message index
    if depth_topic:
        depth_times, depth_frames = [], []
        for _topic, sname, log_t, msg in log.iter([depth_topic]):
            m = image_meta(msg, sname)
            depth_times.append(m.t_ns or log_t)
            depth_frames.append(m.frame_id)
        depth_problem = None
        if not depth_times:
            depth_problem = f"{depth_topic} has no messages"
        elif depth_frames[0] and camera_frame and depth_frames[0] != camera_frame:
            depth_problem = (f"{depth_topic} is in frame {depth_frames[0]!r}, not the colour camera's "
                             f"{camera_frame!r}: "
                             "only depth registered to the colour image is supported")
        if depth_problem:
            if not auto_depth:
                raise InputError(path, depth_problem)
            notes.append(f"no depth written: {depth_problem}")
            depth_topic = ""
        else:
            order = np.argsort(depth_times)
            st = np.asarray(depth_times)[order]
            for k in kept:
                t = frames[k.index].t_ns
                j = int(np.searchsorted(st, t))
                best = min((c for c in (j - 1, j) if 0 <= c < len(st)), key=lambda c: abs(int(st[c]) - t))
                if abs(int(st[best]) - t) <= DEPTH_MAX_DT_NS:
                    depth_for[k.index] = int(order[best])
            missing = len(kept) - len(depth_for)
            if missing:
                notes.append(f"{missing} kept frames have no depth frame within {DEPTH_MAX_DT_NS / 1e6:g} ms")

    # pass 3: write the kept frames (colour frames wait for their depth frame, and are written in order)
    writer = EnvWriter(build, env_id, overwrite=overwrite, view_prefix="frame")
    with writer:
        undistort = Undistorter()
        by_index = {k.index: k for k in kept}
        consumers: dict[int, set] = {}  # depth message index -> colour frames that want it
        for fi, di in depth_for.items():
            consumers.setdefault(di, set()).add(fi)
        depth_cache: dict[int, np.ndarray] = {}
        waiting: dict[int, tuple] = {}  # colour frames without their depth yet
        ready: dict[int, tuple] = {}
        img_i = dep_i = -1
        topics = [image_topic] + ([depth_topic] if depth_topic else [])
        with progress(f"{env_id}: writing {len(kept)} views", len(kept), quiet=quiet) as advance:
            advance = _Batched(advance)

            def flush(final: bool = False):
                while ready and (final or not waiting or min(ready) < min(waiting)):
                    i = min(ready)
                    _write(writer, frames[i], by_index[i], ready.pop(i))
                    advance()

            for topic, sname, log_t, msg in log.iter(topics):
                if topic == image_topic:
                    img_i += 1
                    if img_i not in by_index:
                        continue
                    meta = image_meta(msg, sname)
                    cam = info_at(frames[img_i].t_ns)
                    if meta.compressed and compressed_kind(meta.encoding) == "jpeg" and not cam.distorted:
                        item = (None, payload(msg), cam)
                    else:
                        item = (undistort(decode_colour(msg, meta), cam), None, cam)
                    di = depth_for.get(img_i)
                    if di is None:
                        ready[img_i] = item + (None,)
                    elif di in depth_cache:
                        ready[img_i] = item + (depth_cache[di],)
                        consumers[di].discard(img_i)
                        if not consumers[di]:
                            del depth_cache[di]
                    else:
                        waiting[img_i] = item
                else:
                    dep_i += 1
                    if dep_i not in consumers:
                        continue
                    meta = image_meta(msg, sname)
                    where = f"{topic} at {_t(meta.t_ns or log_t)}"
                    try:
                        d = decode_depth(msg, meta)
                    except MessageError as e:
                        raise InputError(path, f"{where}: {e}") from None
                    cam = info_at(meta.t_ns or log_t)
                    if d.shape != (cam.height, cam.width):
                        raise InputError(path, f"{where}: depth is {d.shape[1]}x{d.shape[0]}, the colour image "
                                               f"{cam.width}x{cam.height}: only registered depth is supported")
                    d = undistort(d, cam, nearest=True)
                    for fi in sorted(consumers[dep_i] & set(waiting)):
                        ready[fi] = waiting.pop(fi) + (d,)
                        consumers[dep_i].discard(fi)
                    if consumers[dep_i]:
                        depth_cache[dep_i] = d
                flush()
            for fi in waiting:  # cannot happen with a consistent log; written without depth rather than lost
                ready[fi] = waiting[fi] + (None,)
                notes.append(f"frame at {_t(frames[fi].t_ns)}: its depth frame was not found on the second read")
            waiting.clear()
            flush(final=True)
            advance.flush()
        dropped = [{"t_ns": frames[i].t_ns, "reason": r} for i, r in sorted(reasons.items())]
        report = {
            "source": str(path.resolve()),
            "image_topic": image_topic,
            "camera_info_topic": info_topic,
            "depth_topic": depth_topic or None,
            "world_frame": world,
            "camera_frame": camera_frame,
            "frames_read": len(frames),
            "kept": len(kept),
            "dropped_by_reason": count_reasons(r["reason"] for r in dropped),
            "dropped": dropped,
            "keyframes": opt.model_dump(include=set(KEYFRAME_OPTIONS)) | {"stops": len(stops or [])},
            "notes": notes,
        }
        return writer.finish(
            scene_id=path.stem,
            files={"mcap": path.resolve()},
            world_frame=f"world: tf frame {world!r} of the log (ROS REP 103: right-handed, Z up, metres)",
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


def _write(writer: EnvWriter, frame: FrameInfo, k, item) -> None:
    rgb, jpeg, cam, depth = item
    writer.add_view(rgb, cam.intrinsics(), frame.camera_to_world, jpeg=jpeg, depth=depth, viewpoint_id=k.viewpoint,
                    yaw_offset_deg=k.yaw_offset_deg, timestamp_ns=frame.t_ns, renderer="mcap")
