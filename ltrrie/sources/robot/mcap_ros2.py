"""``ltrrie ingest mcap``: an environment from a robot's MCAP log (ROS 2, or the Foxglove JSON channels that
``ltrrie export-mcap`` writes). The reader: one pass in log order through the MCAP index, with errors that say how
far a damaged file is readable; the ingest itself is :mod:`ltrrie.sources.robot.log_ingest`'s, shared with ROS bags.

A log cut off while recording (a crash, the power lost: no summary or footer, the last chunk unfinished) is read as
a ROS 1 bag without its index is: its records in file order up to the cut (the complete chunks), and the ingest
report says so, how far it got and how to make an indexed copy (``mcap recover``). A file with no readable message
is refused with that advice.
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

from ltrrie.core.errors import InputError
from ltrrie.sources.robot.ingester import Ingester
from ltrrie.sources.robot.keyframes import read_stops
from ltrrie.sources.robot.log_ingest import RobotLog, _t, ingest_log
from ltrrie.sources.robot.messages import JsonDecoderFactory
from ltrrie.sources.robot.options import McapIngestOptions
from ltrrie.sources.robot.writer import check_target


class McapIngester(Ingester):
    """``ltrrie ingest mcap``: an environment from a robot's MCAP log."""

    name = "mcap"
    Options = McapIngestOptions

    def ingest(self, source, build, env_id: str, images=None, overwrite: bool = False, quiet: bool = True) -> Path:
        return ingest_mcap(source, build, env_id, self.options, overwrite=overwrite, quiet=quiet)


class _Log(RobotLog):
    """An MCAP file opened for indexed reads, with clear errors for damaged files."""

    renderer = "mcap"

    def __init__(self, path: Path):
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

        self.path = path
        if not path.exists():
            raise InputError(path, "file not found")
        self.files, self.scene_id, self.notes = {"mcap": path.resolve()}, path.stem, []
        self._topics = None
        self._factories = [Ros2DecoderFactory(), JsonDecoderFactory()]
        self.cut = None  # a log cut off while recording: what the stream scan found before the cut
        self._f = open(path, "rb")
        try:
            self.reader = make_reader(self._f, decoder_factories=self._factories)
            summary = self.reader.get_summary()
        except Exception:  # noqa: BLE001 - McapError, struct.error, ...: no usable summary; read as a stream
            summary = None
        if summary is None:  # no summary or footer: read it as a stream up to the cut, if anything is readable
            self._f.close()
            self._read_to_the_cut()
            return
        self.summary = summary
        self.channels = {c.id: c for c in summary.channels.values()}
        self.schemas = summary.schemas
        self.counts = dict(summary.statistics.channel_message_counts) if summary.statistics else {}

    def _read_to_the_cut(self) -> None:
        """A log without summary or footer: its schemas, channels and message counts from one pass as a stream,
        which stops at the damage; messages are then read in file order up to there (:meth:`iter`)."""
        scan = _scan_stream(self.path)
        if not scan["messages"]:
            raise InputError(self.path, self._damage_report(scan))
        self.summary = None
        self.channels, self.schemas, self.counts = scan["channels"], scan["schemas"], scan["counts"]
        self.cut = scan
        last = scan["last"]
        self.notes.append(f"{self.path}: truncated MCAP (no summary or footer: a recording cut off?): read in file "
                          f"order up to the cut, {scan['messages']} messages, the last on {last[0]} at "
                          f"{_t(last[1])}; `mcap recover {self.path.name} -o recovered.mcap` writes an indexed copy")

    def _damage_report(self, scan: dict) -> str:
        """How far a damaged file is readable (topic and time of the last good message) and what to do."""
        n, last = scan["messages"], scan["last"]
        where = (f"{n} messages are readable, the last on {last[0]} at {_t(last[1])}" if last
                 else "no message is readable")
        return (f"truncated or damaged MCAP: no valid summary/footer; {where}. "
                "Re-record, or repair it with `mcap recover` and ingest the recovered file")

    def topics(self) -> dict[str, str]:
        if self._topics is None:
            self._topics = {}
            for c in self.channels.values():
                s = self.schemas.get(c.schema_id)
                self._topics.setdefault(c.topic, s.name if s is not None else "")
        return self._topics

    def check_encoding(self, topic: str) -> None:
        for c in self.channels.values():
            if c.topic == topic and c.message_encoding not in ("cdr", "json"):
                raise InputError(self.path, f"{topic}: message encoding {c.message_encoding!r} is not read by ltrrie "
                                            "(supported: cdr, as ROS 2 writes; json, as ltrrie export-mcap writes)")

    def count(self, topic: str) -> Optional[int]:
        ids = [c.id for c in self.channels.values() if c.topic == topic]
        return sum(self.counts.get(i, 0) for i in ids) if self.counts else None

    def iter(self, topics: list[str]):
        """Yield (topic, schema name, log_time, decoded message). Damage mid-file (a chunk that does not decompress
        or decode) ends the messages there with a note naming the topic and time of the last good one, as a damaged
        ROS bag is read as far as it goes; damage before any message on ``topics`` is an InputError."""
        if self.cut is not None:
            yield from self._iter_to_the_cut(topics)
            return
        last = None
        try:
            for schema, channel, message, decoded in self.reader.iter_decoded_messages(topics=topics):
                last = (channel.topic, message.log_time)
                yield channel.topic, schema.name if schema else "", message.log_time, decoded
        except Exception as e:  # noqa: BLE001 - damage: a chunk that does not decompress (ZstdError, lz4's
            # RuntimeError), McapError, a message that does not decode; the consumer's errors never come in here
            if last is None:
                raise InputError(self.path, f"damaged MCAP: no message on {', '.join(topics)} is readable "
                                            f"({type(e).__name__}: {e})") from None
            self.note_damage(self.path, last, e, self._repair)

    @property
    def _repair(self) -> str:
        return f"`mcap doctor {self.path.name}` checks it, `mcap recover` copies what is readable"

    def _iter_to_the_cut(self, topics: list[str]):
        """A cut-off log's messages on ``topics``, decoded, in file order up to the cut the scan found."""
        from mcap.records import Message

        wanted = set(topics)
        want = {cid for cid, c in self.channels.items() if c.topic in wanted}
        decoders: dict = {}
        last = None
        for rec in _stream_records(self.path, self.cut["messages"]):
            if not isinstance(rec, Message) or rec.channel_id not in want:
                continue
            channel = self.channels[rec.channel_id]
            schema = self.schemas.get(channel.schema_id)
            decoder = decoders.get(rec.channel_id)
            if decoder is None:
                decoder = next((d for f in self._factories
                                if (d := f.decoder_for(channel.message_encoding, schema)) is not None), None)
                if decoder is None:
                    raise InputError(self.path, f"{channel.topic}: no decoder for message encoding "
                                                f"{channel.message_encoding!r} (schema {schema.name if schema else None})")
                decoders[rec.channel_id] = decoder
            try:
                decoded = decoder(rec.data)
            except Exception as e:  # noqa: BLE001 - a message that does not decode: the log ends there, as above
                if last is None:
                    raise InputError(self.path, f"damaged MCAP: the first message on {channel.topic} does not "
                                                f"decode ({type(e).__name__}: {e})") from None
                self.note_damage(self.path, last, e, self._repair)
                return
            last = (channel.topic, rec.log_time)
            yield channel.topic, schema.name if schema else "", rec.log_time, decoded

    def close(self):
        self._f.close()


def _stream_records(path: Path, max_messages: Optional[int] = None):
    """The file's records as a stream (the records inside chunks included), ending quietly at damage or after
    ``max_messages`` messages."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    n = 0
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                yield rec
                if isinstance(rec, Message):
                    n += 1
                    if max_messages is not None and n >= max_messages:
                        return
        except Exception:  # noqa: BLE001 - the damage itself: the records before it are what the file holds
            return


def _scan_stream(path: Path) -> dict:
    """One pass over a file as a stream up to its damage: schemas and channels by id, messages per channel, the
    message count and the last message's (topic, log time)."""
    from mcap.records import Channel, Message, Schema

    schemas, channels, counts, n, last = {}, {}, {}, 0, None
    for rec in _stream_records(path):
        if isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
        elif isinstance(rec, Message):
            n += 1
            counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
            c = channels.get(rec.channel_id)
            last = (c.topic if c else f"channel {rec.channel_id}", rec.log_time)
    return {"schemas": schemas, "channels": channels, "counts": counts, "messages": n, "last": last}


def ingest_mcap(log_path, build, env_id: str, opt: Optional[McapIngestOptions] = None, overwrite: bool = False,
                quiet: bool = False) -> Path:
    """``BUILD/scenes/<env_id>/`` from the log at ``log_path`` with the ingester's options (``ltrrie ingest mcap``'s
    flags, a build config's ``robot[].options``); ``opt.stops``, the stop points file, is read first."""
    opt = opt or McapIngestOptions()
    stops = read_stops(opt.stops) if opt.stops else None
    check_target(build, env_id, overwrite)
    log = _Log(Path(log_path))
    try:
        return ingest_log(log, build, env_id, opt, stops, overwrite, quiet)
    finally:
        log.close()
