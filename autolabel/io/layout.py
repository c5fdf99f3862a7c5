"""What an MCAP scene log holds: its summary, its channels, and the topics the reader uses.

`LogLayout.open` checks that the file is an indexed MCAP and lists its channels; the
`choose_*` methods pick the topics by schema (autolabel/io/schemas.py) or check the ones an
override names. `messages`, `log_times` and `metadata` read records; every failure of the
MCAP library becomes a CorruptLogError naming the file and the topics (`errors.reading`).
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np
from mcap.reader import SeekingReader
from mcap.records import MessageIndex
from mcap.stream_reader import StreamReader
from mcap.summary import Summary

from autolabel.io import schemas as sch
from autolabel.io.errors import (
    CorruptLogError,
    MissingTopicError,
    NoPointCloudError,
    NoPosesError,
    UnknownSchemaError,
    reading,
)


def int64_times(path: Path, times: list[int], topic: str) -> np.ndarray:
    """int64 nanoseconds; MCAP times are uint64, and past 2^63 (year 2262) they are garbage."""
    with reading(
        path, "timestamp beyond year 2262", topic=topic, catch=OverflowError, with_class=False
    ):
        return np.array(times, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class LogLayout:
    """An opened MCAP file (`file`, read through `mcap`), its summary and channel table."""

    path: Path
    file: BinaryIO
    mcap: SeekingReader
    summary: Summary
    channels: dict[int, sch.ChannelInfo]

    @classmethod
    def open(cls, path: Path, file: BinaryIO, *, validate_crcs: bool) -> LogLayout:
        """The layout of the MCAP in `file` (opened from `path`); CorruptLogError for an empty,
        foreign, truncated or unindexed file."""
        size = os.fstat(file.fileno()).st_size
        if size == 0:
            raise CorruptLogError(path, "file is empty")
        with reading(path, "not an MCAP file"):
            mcap = SeekingReader(
                file, validate_crcs=validate_crcs, record_size_limit=max(size, 1024)
            )
        with reading(
            path,
            "truncated or corrupt MCAP, no valid footer/summary",
            hint="`mcap recover` can rebuild a truncated file",
        ):
            summary = mcap.get_summary()
        if summary is None:
            raise CorruptLogError(
                path,
                "MCAP has no summary section (unindexed or not closed properly); "
                "`mcap recover` can rebuild the index",
            )
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        channels: dict[int, sch.ChannelInfo] = {}
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            channels[cid] = sch.ChannelInfo(
                channel_id=cid,
                topic=ch.topic,
                schema_name=schema.name if schema else "",
                schema_encoding=schema.encoding if schema else "",
                message_encoding=ch.message_encoding,
                message_count=int(counts.get(cid, 0)),
            )
        return cls(path=path, file=file, mcap=mcap, summary=summary, channels=channels)

    # -- topics -----------------------------------------------------------------------------
    def describe_topics(self) -> str:
        """Every topic with its schema, for error messages."""
        items = sorted(
            f"{c.topic} ({c.schema_name or 'no schema'})" for c in self.channels.values()
        )
        return ", ".join(items) if items else "none"

    def by_topic(self, topic: str) -> sch.ChannelInfo:
        for ch in self.channels.values():
            if ch.topic == topic:
                return ch
        raise MissingTopicError(
            self.path, f"topic not in the log (topics: {self.describe_topics()})", topic=topic
        )

    def checked(self, kind: sch.Kind, ch: sch.ChannelInfo) -> sch.ChannelInfo:
        """`ch`, or UnknownSchemaError when it does not carry `kind` in an encoding we read."""
        why = sch.problem(kind, ch)
        if why is not None:
            raise UnknownSchemaError(self.path, why, topic=ch.topic)
        return ch

    def matching(self, kind: sch.Kind) -> list[sch.ChannelInfo]:
        return [ch for ch in self.channels.values() if sch.matches(kind, ch)]

    def choose_lidar(self, topic: str | None, *, required: bool) -> sch.ChannelInfo | None:
        """The point-cloud channel (`topic`, or by schema). Without one: None unless
        `required`, else UnknownSchemaError for a lookalike topic or NoPointCloudError."""
        if topic is not None:
            return self.checked(sch.POINT_CLOUD, self.by_topic(topic))
        ch = sch.pick_lidar(self.channels.values())
        if ch is not None:
            return ch
        if not required:
            return None
        for look in sch.lidar_lookalikes(self.channels.values()):
            self.checked(sch.POINT_CLOUD, look)  # raises UnknownSchemaError for it
        raise self.no_point_cloud()

    def no_point_cloud(self) -> NoPointCloudError:
        return NoPointCloudError(
            self.path, f"no point cloud topic (topics: {self.describe_topics()})"
        )

    def choose_tf(self, topics: str | Sequence[str] | None) -> list[sch.ChannelInfo]:
        """The transform channels (`topics`, or every one by schema); NoPosesError for none."""
        if topics is not None:
            names = [topics] if isinstance(topics, str) else list(topics)
            return [self.checked(sch.TRANSFORMS, self.by_topic(t)) for t in names]
        found = self.matching(sch.TRANSFORMS)
        if found:
            return found
        for ch in self.channels.values():
            if ch.topic.strip("/").lower() in ("tf", "tf_static"):
                self.checked(sch.TRANSFORMS, ch)
        raise NoPosesError(
            self.path, f"no transform topic, so no ego poses (topics: {self.describe_topics()})"
        )

    def choose_optional(
        self, kind: sch.Kind, topic: str | None, *, default_topic: str | None = None
    ) -> sch.ChannelInfo | None:
        """`topic` checked, else the first channel of `kind` (on `default_topic` if given)."""
        if topic is not None:
            return self.checked(kind, self.by_topic(topic))
        found = self.matching(kind)
        if default_topic is not None:
            found = [ch for ch in found if ch.topic == default_topic]
        return found[0] if found else None

    def choose_images(self, topics: Sequence[str] | None) -> list[sch.ChannelInfo]:
        """The camera image channels (`topics` checked, or every one by schema), by topic."""
        if topics is not None:
            return [self.checked(sch.COMPRESSED_IMAGE, self.by_topic(t)) for t in topics]
        return sorted(self.matching(sch.COMPRESSED_IMAGE), key=lambda ch: ch.topic)

    # -- records ----------------------------------------------------------------------------
    def messages(
        self,
        channels: Sequence[sch.ChannelInfo],
        start_ns: int | None = None,
        end_ns: int | None = None,
        *,
        ordered: bool = True,
    ) -> Iterator[tuple[str, int, bytes]]:
        """(topic, log_time, data) of the channels' messages, `start_ns` inclusive, `end_ns`
        exclusive, in log-time order when `ordered` (else file order, which skips the
        library's merge heap)."""
        topics = [ch.topic for ch in channels]
        with reading(self.path, "unreadable record", topic=", ".join(topics)):
            it = self.mcap.iter_messages(
                topics=topics, log_time_order=ordered, starting_at=start_ns, ending_before=end_ns
            )
            for _schema, channel, message in it:
                yield channel.topic, message.log_time, message.data

    def log_times(self, ch: sch.ChannelInfo) -> np.ndarray:
        """Sorted distinct log times of one channel's messages, from the message index (by
        reading the messages when the file has no index)."""
        cid = ch.channel_id
        out: list[int] = []
        indexed = all(ci.message_index_offsets for ci in self.summary.chunk_indexes)
        with reading(self.path, "bad message index", topic=ch.topic):
            if indexed:
                for ci in self.summary.chunk_indexes:
                    off = ci.message_index_offsets.get(cid)
                    if off is None:
                        continue
                    self.file.seek(off)
                    rec = next(StreamReader(self.file, skip_magic=True).records)
                    if not isinstance(rec, MessageIndex) or rec.channel_id != cid:
                        raise ValueError(f"expected a message index at offset {off}")
                    out.extend(ts for ts, _ in rec.records)
        if not indexed:
            out = [t for _, t, _ in self.messages([ch])]
        return np.unique(int64_times(self.path, out, ch.topic))

    def metadata(self, name: str) -> dict[str, str]:
        """The first metadata record called `name` ({} when there is none)."""
        with reading(self.path, "unreadable metadata"):
            for record in self.mcap.iter_metadata():
                if record.name == name:
                    return dict(record.metadata)
        return {}
