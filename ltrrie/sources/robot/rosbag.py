"""``ltrrie ingest rosbag``: an environment from a ROS 1 ``.bag`` (several split files of one recording given
together: read as one), a ROS 2 bag folder (sqlite3 or mcap storage) or its ``metadata.yaml``.

Reading and deserialisation are the ``rosbags`` library's (ROS 1 and CDR messages from the definitions stored in
the bag; ROS 2 bags without them with the Humble definitions). The ingest is :mod:`ltrrie.sources.robot.log_ingest`'s,
shared with MCAP logs. A ROS 1 bag cut off while recording has no index (rosbags refuses it): its records are read
in file order up to the cut, and the report says so and how to index it (``rosbag reindex``). A ROS 2 bag with MCAP
storage cut off while recording (rosbags refuses it: no metadata.yaml, the last file without summary or footer) is
read through its storage files as MCAP logs (:class:`_Ros2McapFiles`), the cut one up to the cut.
"""
from __future__ import annotations

import bz2
import heapq
import os
import re
from io import BytesIO
from pathlib import Path
from typing import Iterator, Optional

from ltrrie.core.errors import InputError
from ltrrie.sources.robot.ingester import Ingester
from ltrrie.sources.robot.keyframes import read_stops
from ltrrie.sources.robot.log_ingest import RobotLog, _t, ingest_log
from ltrrie.sources.robot.options import McapIngestOptions
from ltrrie.sources.robot.writer import check_target

ROS1_MAGIC = b"#ROSBAG V2.0\n"
STORAGE_MAGIC = {b"SQLite format 3\x00": "sqlite3", b"\x89MCAP0\r\n": "mcap"}


class RosbagIngester(Ingester):
    """``ltrrie ingest rosbag``: an environment from a ROS 1 bag (or its split files) or a ROS 2 bag."""

    name = "rosbag"
    Options = McapIngestOptions

    def ingest(self, source, build, env_id: str, images=None, overwrite: bool = False, quiet: bool = True) -> Path:
        return ingest_rosbag(source, build, env_id, self.options, overwrite=overwrite, quiet=quiet)


def ingest_rosbag(paths, build, env_id: str, opt: Optional[McapIngestOptions] = None, overwrite: bool = False,
                  quiet: bool = False) -> Path:
    """``BUILD/scenes/<env_id>/`` from the bag at ``paths`` (a path, or a list of the split files of one ROS 1
    recording) with ``ltrrie ingest rosbag``'s options."""
    opt = opt or McapIngestOptions()
    stops = read_stops(opt.stops) if opt.stops else None
    check_target(build, env_id, overwrite)
    log = open_bag(paths)
    try:
        return ingest_log(log, build, env_id, opt, stops, overwrite, quiet)
    finally:
        log.close()


def _magic(path: Path) -> str:
    with open(path, "rb") as f:
        head = f.read(16)
    if head.startswith(ROS1_MAGIC):
        return "ros1"
    return next((kind for m, kind in STORAGE_MAGIC.items() if head.startswith(m)), "")


def open_bag(paths) -> RobotLog:
    """The reader for what ``paths`` names (see the module docstring); an InputError naming the file otherwise."""
    paths = [Path(p) for p in ([paths] if isinstance(paths, (str, os.PathLike)) else paths)]
    if not paths:
        raise InputError("rosbag", "no bag given")
    for p in paths:
        if not p.exists():
            raise InputError(p, "file not found")
    if len(paths) == 1 and paths[0].name == "metadata.yaml":
        paths = [paths[0].parent]
    dirs = [p for p in paths if p.is_dir()]
    if dirs:
        if len(paths) > 1:
            raise InputError(dirs[0], "a ROS 2 bag folder is one recording: give it alone")
        return _ros2(dirs[0])
    kinds = {p: _magic(p) for p in paths}
    bad = [p for p, k in kinds.items() if not k]
    if bad:
        raise InputError(bad[0], "not a ROS bag: neither a ROS 1 bag (#ROSBAG V2.0) nor ROS 2 storage (sqlite3, mcap); "
                                 "a ROS 2 bag is its folder or its metadata.yaml")
    if set(kinds.values()) == {"ros1"}:
        return _Ros1Bag(paths)
    if "ros1" in kinds.values():
        raise InputError(paths[0], "ROS 1 and ROS 2 files given together: give the split files of one recording")
    return _ros2(paths[0].parent, paths)


def _ros2(folder: Path, storage_files: Optional[list[Path]] = None) -> RobotLog:
    """A ROS 2 bag through rosbags. Where rosbags refuses it: with a metadata.yaml it cannot read (damaged, cut
    off), the storage files directly, as for a folder without one; a bag whose storage is MCAP (a recording cut
    off while writing: the last file has no summary or footer), its storage files as MCAP logs
    (:class:`_Ros2McapFiles`). The first refusal is the error where none of these reads it."""
    try:
        return _Ros2Bag(folder, storage_files)
    except InputError as refused:
        first = refused
    direct = storage_files or sorted(folder.glob("*.db3"), key=_natural) + sorted(folder.glob("*.mcap"), key=_natural)
    if storage_files is None and direct and (folder / "metadata.yaml").exists():
        try:
            bag = _Ros2Bag(folder, direct)
            bag.notes.insert(0, f"{folder / 'metadata.yaml'}: not readable ({first.reason.split(';')[0]}): the "
                                f"storage files {[f.name for f in direct]} are read directly; `ros2 bag reindex "
                                f"{folder}` rewrites it")
            return bag
        except InputError:
            pass
    mcaps = [f for f in direct if f.suffix == ".mcap"]
    if not mcaps or len(mcaps) != len(direct) or any(_magic(f) != "mcap" for f in mcaps):
        raise first
    return _Ros2McapFiles(folder, sorted(mcaps, key=_natural))


def _natural(path: Path) -> list:
    """A sort key that puts ``run_2.mcap`` before ``run_10.mcap`` (ROS 2 numbers its split files)."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


def _default_typestore(ros1: bool):
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


class _Bag(RobotLog):
    renderer = "rosbag"

    def _setup(self, path: Path, files: list[Path]) -> None:
        self.path = path
        self.scene_id = (path.stem if path.is_file() else path.name) or "rosbag"
        self.files = ({"bag": files[0].resolve()} if len(files) == 1
                      else {f"bag{i}": f.resolve() for i, f in enumerate(files)})
        self.notes: list[str] = []
        self._types: dict[str, str] = {}
        self._counts: dict[str, int] = {}

    def topics(self) -> dict[str, str]:
        return self._types

    def count(self, topic: str) -> Optional[int]:
        return self._counts.get(topic)


# -- ROS 1 ------------------------------------------------------------------------------------------------------
class _Ros1Bag(_Bag):
    """ROS 1 bags (one recording, possibly split over several files), read with ``rosbags.rosbag1``; a file
    without a (valid) index with :class:`_UnindexedBag`."""

    def __init__(self, paths: list[Path]):
        from rosbags.rosbag1 import Reader, ReaderError
        from rosbags.typesys import get_types_from_msg

        self._setup(paths[0], paths)
        self.sources: list = []
        typs: dict = {}
        for p in paths:
            reader = Reader(p)
            try:
                reader.open()
                conns = [(c.id, c.topic, c.msgtype, c.msgdef.data, c.msgcount) for c in reader.connections]
                self.sources.append(("indexed", p, reader, conns))
            except ReaderError as e:
                if "index" not in str(e).lower() and "reindex" not in str(e).lower():
                    raise InputError(p, f"not a readable ROS 1 bag: {e}") from None
                scan = _UnindexedBag(p)
                conns = [(cid, *c, scan.counts.get(cid, 0)) for cid, c in scan.connections.items()]
                self.sources.append(("scan", p, scan, conns))
                self.notes.append(scan.note())
            for _, topic, msgtype, msgdef, n in conns:
                prev = self._types.setdefault(topic, msgtype)
                if prev != msgtype:
                    raise InputError(p, f"{topic} is {msgtype} here, {prev} in another file: not one recording")
                self._counts[topic] = self._counts.get(topic, 0) + n
                if msgdef:
                    try:
                        typs.update(get_types_from_msg(msgdef, msgtype))
                    except Exception as e:  # noqa: BLE001 - the bag's own definition does not parse
                        raise InputError(p, f"{topic}: its message definition of {msgtype} does not parse "
                                            f"({e})") from None
        self.typestore = _default_typestore(ros1=True)
        self.typestore.register(typs)

    def iter(self, topics: list[str]) -> Iterator[tuple[str, str, int, object]]:
        want = set(topics)
        streams = [self._stream(src, want) for src in self.sources]
        deser = self.typestore.deserialize_ros1
        for t, _, p, topic, msgtype, raw in heapq.merge(*streams, key=lambda m: (m[0], m[1])):
            try:
                msg = deser(raw, msgtype)
            except Exception as e:  # noqa: BLE001 - a message that does not match its definition
                raise InputError(p, f"{topic} at {_t(t)}: message does not deserialise as {msgtype} ({e})") from None
            yield topic, msgtype, t, msg

    def _stream(self, src, want: set[str]):
        """(time, order, file, topic, type, raw bytes) of one file, in time order; damage ends it with a note."""
        from rosbags.rosbag1 import ReaderError

        kind, p, reader, conns = src
        order = self.sources.index(src)
        last = None
        if kind == "scan":
            for t, topic, msgtype, raw in reader.messages(want):
                yield t, order, p, topic, msgtype, raw
            return
        sel = [c for c in reader.connections if c.topic in want]
        if not sel:
            return
        try:
            for c, t, raw in reader.messages(connections=sel):
                last = (c.topic, t)
                yield t, order, p, c.topic, c.msgtype, raw
        except (ReaderError, OSError, ValueError, RuntimeError, EOFError) as e:
            self.note_damage(p, last, e, f"check it with `rosbag check {p.name}`")

    def close(self) -> None:
        for kind, _, reader, _ in self.sources:
            if kind == "indexed":
                reader.close()


class _UnindexedBag:
    """A ROS 1 bag without an index (``rosbag record`` writes it last, so a recording cut off has none): its
    records in file order, up to where the file ends or stops making sense. Counted once when opened (topics and
    types are known only from the connection records inside the chunks), read again for the messages."""

    def __init__(self, path: Path):
        self.path = path
        self.connections: dict[int, tuple[str, str, str]] = {}  # id -> (topic, type, definition)
        self.counts: dict[int, int] = {}
        self.last: Optional[tuple[str, int]] = None
        self.stopped = ""
        for rec in self._records():
            if rec[0] == "msg":
                cid = rec[1]
                self.counts[cid] = self.counts.get(cid, 0) + 1
                if cid in self.connections:
                    self.last = (self.connections[cid][0], rec[2])
        if not self.counts:
            raise InputError(path, f"not indexed and no message is readable ({self.stopped or 'no message records'}): "
                                   f"a recording cut off before its first chunk was written; try `rosbag reindex "
                                   f"{path.name}`")

    def note(self) -> str:
        n = sum(self.counts.values())
        last = f", the last on {self.last[0]} at {_t(self.last[1])}" if self.last else ""
        cut = f"; {self.stopped}" if self.stopped else ""
        return (f"{self.path}: not indexed (a recording cut off?): read in file order, {n} messages{last}{cut}; "
                f"`rosbag reindex {self.path.name}` indexes it")

    def messages(self, want: set[str]):
        """(time, topic, type, raw) of the messages on ``want``, in time order (file order, sorted within a short
        window: a bag's chunks hold messages in the order they arrived)."""
        buf: list = []
        seq = 0
        for rec in self._records():
            if rec[0] != "msg":
                continue
            _, cid, t, raw = rec
            c = self.connections.get(cid)
            if c is None or c[0] not in want:
                continue
            heapq.heappush(buf, (t, seq, c[0], c[1], raw))
            seq += 1
            if len(buf) > 64:
                t0, _, topic, msgtype, data = heapq.heappop(buf)
                yield t0, topic, msgtype, data
        while buf:
            t0, _, topic, msgtype, data = heapq.heappop(buf)
            yield t0, topic, msgtype, data

    def _records(self):
        """("conn", id) / ("msg", conn id, time ns, raw) records; sets ``stopped`` when the file ends early."""
        from rosbags.rosbag1.reader import RecordType

        size = self.path.stat().st_size
        with open(self.path, "rb") as f:
            f.readline()
            while f.tell() < size:
                head = _record_head(f)
                if head is None:
                    self.stopped = "the last record is cut off"
                    return
                header, op, n = head
                if op == RecordType.CHUNK:
                    comp = header.get_string("compression")
                    cut = n == 0 or f.tell() + n > size  # an unfinished chunk: its size is written when it closes
                    data = f.read() if n == 0 else f.read(n)
                    raw = _decompress(comp, data, partial=cut)
                    if raw is None:
                        self.stopped = f"a chunk ({comp}) does not decompress"
                        return
                    yield from self._chunk(BytesIO(raw))
                    if cut:
                        self.stopped = "the last chunk is cut off (its messages up to the cut are read)"
                        return
                elif op in (RecordType.CONNECTION, RecordType.MSGDATA):
                    data = f.read(n)
                    if len(data) < n:
                        self.stopped = "the last record is cut off"
                        return
                    yield from self._record(header, op, data)
                else:
                    f.seek(n, os.SEEK_CUR)

    def _chunk(self, bio: BytesIO):
        end = len(bio.getbuffer())
        while bio.tell() < end:
            head = _record_head(bio)
            if head is None:
                return
            header, op, n = head
            data = bio.read(n)
            if len(data) < n:
                return
            yield from self._record(header, op, data)

    def _record(self, header, op, data: bytes):
        from rosbags.rosbag1.reader import Header, RecordType, normalize
        from rosbags.typesys.msg import normalize_msgtype

        if op == RecordType.CONNECTION:
            cid = header.get_uint32("conn")
            if cid not in self.connections:
                body = Header.read(BytesIO(len(data).to_bytes(4, "little") + data))
                self.connections[cid] = (normalize(header.get_string("topic")),
                                         normalize_msgtype(body.get_string("type")),
                                         body.get_string("message_definition"))
            yield ("conn", cid)
        elif op == RecordType.MSGDATA:
            yield ("msg", header.get_uint32("conn"), header.get_time("time"), data)


def _decompress(comp: str, data: bytes, partial: bool) -> Optional[bytes]:
    """A chunk's records; of a cut-off chunk, what its complete compressed blocks hold."""
    try:
        if comp == "none":
            return data
        if comp == "bz2":
            return bz2.BZ2Decompressor().decompress(data) if partial else bz2.decompress(data)
        if comp == "lz4":
            import lz4.frame

            if partial:
                return lz4.frame.LZ4FrameDecompressor().decompress(data)
            return lz4.frame.decompress(data)
    except (OSError, ValueError, RuntimeError, EOFError):
        return None
    return None


# -- ROS 2 ------------------------------------------------------------------------------------------------------
class _Ros2Bag(_Bag):
    """A ROS 2 bag folder (metadata.yaml + sqlite3 or mcap storage), read with ``rosbags.highlevel.AnyReader``; a
    folder without metadata.yaml (a recording cut off) through its storage files."""

    def __init__(self, folder: Path, storage_files: Optional[list[Path]] = None):
        from rosbags.highlevel import AnyReader, AnyReaderError

        if storage_files is None and not (folder / "metadata.yaml").exists():
            storage_files = sorted(folder.glob("*.db3")) + sorted(folder.glob("*.mcap"))
            if not storage_files:
                raise InputError(folder, "not a ROS 2 bag folder: no metadata.yaml and no .db3 or .mcap storage "
                                         "files (a ROS 1 bag is a .bag file)")
            self._setup(folder, storage_files)
            self.notes.append(f"{folder}: no metadata.yaml (a recording cut off?): read its storage files "
                              f"{[p.name for p in storage_files]} directly; `ros2 bag reindex {folder}` writes it")
        else:
            self._setup(folder if storage_files is None else storage_files[0], storage_files or [folder])
        inputs = storage_files or [folder]
        try:
            self.reader = AnyReader(inputs, default_typestore=_default_typestore(ros1=False))
            self.reader.open()
        except (AnyReaderError, FileNotFoundError, OSError, ValueError, KeyError) as e:
            if "malformed" in str(e):  # SQLite's word for a damaged or cut-off database file
                db = next((f for f in (storage_files or sorted(folder.glob("*.db3")))
                           if f.suffix == ".db3"), None)
                fix = (f"its sqlite3 storage is damaged (a copy cut off?): copy it again, or recover what SQLite can "
                       f"read with `sqlite3 {db.name if db else 'FILE.db3'} .recover | sqlite3 recovered.db3`")
            else:
                fix = f"if the recording was cut off, `ros2 bag reindex {folder}` rewrites its metadata.yaml"
            raise InputError(self.path, f"not a readable ROS 2 bag ({type(e).__name__}: {e}); {fix}") from None
        for topic, info in self.reader.topics.items():
            self._types[topic] = info.msgtype or ""
            self._counts[topic] = info.msgcount

    def iter(self, topics: list[str]) -> Iterator[tuple[str, str, int, object]]:
        from rosbags.highlevel import AnyReaderError

        want = set(topics)
        conns = [c for c in self.reader.connections if c.topic in want]
        if not conns:
            return
        last = None
        it = self.reader.messages(connections=conns)
        while True:
            try:
                c, t, raw = next(it)
            except StopIteration:
                return
            except Exception as e:  # noqa: BLE001 - storage damage (sqlite, mcap chunk) mid-file
                self.note_damage(self.path, last, e, f"check it with `ros2 bag info {self.path}`")
                return
            try:
                msg = self.reader.deserialize(raw, c.msgtype)
            except (AnyReaderError, KeyError, ValueError) as e:
                raise InputError(self.path, f"{c.topic} at {_t(t)}: message does not deserialise as {c.msgtype} "
                                            f"({e})") from None
            last = (c.topic, t)
            yield c.topic, c.msgtype, t, msg

    def close(self) -> None:
        self.reader.close()


def _record_head(stream):
    """(header, op, data length) of the ROS 1 record at the stream's position (rosbags' header reader), or None
    where the stream ends inside it."""
    from rosbags.rosbag1.reader import Header, ReaderError

    try:
        header = Header.read(stream)
        return header, header.get_uint8("op"), int.from_bytes(stream.read(4), "little")
    except (ReaderError, ValueError):
        return None


class _Ros2McapFiles(_Bag):
    """A ROS 2 bag's MCAP storage files read as MCAP logs (:mod:`ltrrie.sources.robot.mcap_ros2`), one after the
    other in their numbered order, where rosbags refuses the bag: a recording cut off while writing leaves its last
    file without summary or footer (and the folder without metadata.yaml). Each complete file is read through its
    index, the cut one in file order up to the cut; a split file with no readable message is left out with a note."""

    def __init__(self, folder: Path, storage_files: list[Path]):
        from ltrrie.sources.robot.mcap_ros2 import _Log

        self._setup(folder, storage_files)
        self.logs: list = []
        refused: list[InputError] = []
        for f in storage_files:
            try:
                self.logs.append(_Log(f))
            except InputError as e:
                refused.append(e)
        if not self.logs:
            raise refused[0]
        missing = "" if (folder / "metadata.yaml").exists() else "no metadata.yaml and "
        self.notes.append(f"{folder}: {missing}rosbags cannot read this ROS 2 bag (a recording cut off?): its MCAP "
                          f"storage files {[f.name for f in storage_files]} are read directly")
        self.notes += [n for log in self.logs for n in log.notes]
        self.notes += [f"{e.path}: left out, {e.reason}" for e in refused]
        for log in self.logs:
            for topic, kind in log.topics().items():
                self._types.setdefault(topic, kind)
                n = log.count(topic)
                if n is not None:
                    self._counts[topic] = self._counts.get(topic, 0) + n

    def check_encoding(self, topic: str) -> None:
        for log in self.logs:
            if topic in log.topics():
                log.check_encoding(topic)

    def iter(self, topics: list[str]) -> Iterator[tuple[str, str, int, object]]:
        read = False
        for log in self.logs:
            have = [t for t in topics if t in log.topics()]
            if not have:
                continue
            seen = len(log.notes)
            try:
                for item in log.iter(have):
                    read = True
                    yield item
            except InputError as e:  # a later file damaged from its start: the recording ends before it
                if not read:
                    raise
                self.notes.append(f"{e.path}: {e.reason}; the recording is read up to the file before it")
                return
            finally:
                self.notes += log.notes[seen:]  # damage found while reading (the file read as far as it goes)

    def close(self) -> None:
        for log in self.logs:
            log.close()
