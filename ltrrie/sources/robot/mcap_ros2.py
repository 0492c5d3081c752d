"""``ltrrie ingest mcap``: an environment from a robot's MCAP log (ROS 2, or the Foxglove JSON channels that
``ltrrie export-mcap`` writes). The reader: one pass in log order through the MCAP index, with errors that say how
far a damaged file is readable; the ingest itself is :mod:`ltrrie.sources.robot.log_ingest`'s, shared with ROS bags.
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
        self._topics = None
        self.files, self.scene_id, self.notes = {"mcap": path.resolve()}, path.stem, []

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
