"""Is an uploaded file a scene log worth queueing? Checked with the mcap library before a job
exists: the magic at both ends, a readable summary, a point cloud and a transform channel with
messages (DESIGN.md: bad input gets a clear error and changes nothing). The log's own
geodetic origin (its `scene-info` metadata) is read on the way, so the 202 already shows it."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from mcap.reader import make_reader

from schemas.common import Origin
from server.errors import InvalidLog

MCAP_MAGIC = b"\x89MCAP0\r\n"
POINT_CLOUD_SCHEMAS = frozenset({"foxglove.PointCloud", "sensor_msgs/msg/PointCloud2"})
TRANSFORM_SCHEMAS = frozenset(
    {"foxglove.FrameTransform", "foxglove.FrameTransforms", "tf2_msgs/msg/TFMessage"}
)


# The metadata record autolabel.io.mcap_writer writes (SCENE_INFO there; torch-free import here).
SCENE_INFO = "scene-info"


@dataclass(frozen=True)
class LogCheck:
    """A good log: {topic: message count} and the origin its scene-info states (None: none, or
    only a GPS fix, which the worker turns into an origin while it labels)."""

    topics: dict[str, int] = field(default_factory=dict)
    origin: Origin | None = None


def _stated_origin(meta: dict[str, str], name: str) -> Origin | None:
    if "origin_lat_deg" not in meta or "origin_lon_deg" not in meta:
        return None
    try:
        lat, lon = float(meta["origin_lat_deg"]), float(meta["origin_lon_deg"])
        alt = float(meta.get("origin_alt_m", 0.0))
    except ValueError:
        raise InvalidLog(f"{name}: scene-info origin is not a number") from None
    if not all(math.isfinite(v) for v in (lat, lon, alt)) or abs(lat) > 90 or abs(lon) > 180:
        raise InvalidLog(f"{name}: scene-info origin out of range (lat {lat}, lon {lon})")
    return Origin(lat_deg=lat, lon_deg=lon, alt_m=alt)


def check_mcap(path: Path, *, name: str) -> LogCheck:
    """Raise InvalidLog naming the problem; return the topics and stated origin of a good log."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise InvalidLog(f"{name}: not an MCAP file (bad magic bytes)")
        f.seek(max(0, size - len(MCAP_MAGIC)))
        if size < 2 * len(MCAP_MAGIC) or f.read() != MCAP_MAGIC:
            raise InvalidLog(f"{name}: truncated MCAP (no closing magic; the file ends early)")
        f.seek(0)
        reader = make_reader(f)
        try:
            summary = reader.get_summary()
        except Exception as exc:  # the mcap library raises many types for broken files
            raise InvalidLog(
                f"{name}: corrupt MCAP summary ({type(exc).__name__}: {exc})"
            ) from None
        meta: dict[str, str] = {}
        if summary is not None and summary.metadata_indexes:
            try:
                for record in reader.iter_metadata():
                    if record.name == SCENE_INFO:
                        meta = dict(record.metadata)
                        break
            except Exception as exc:
                raise InvalidLog(
                    f"{name}: unreadable metadata ({type(exc).__name__}: {exc})"
                ) from None
    if summary is None or summary.statistics is None:
        raise InvalidLog(f"{name}: MCAP without a summary section; re-write it with a summary")
    counts = summary.statistics.channel_message_counts
    topics: dict[str, int] = {}
    kinds: dict[str, str] = {}
    for cid, channel in summary.channels.items():
        schema = summary.schemas.get(channel.schema_id)
        topics[channel.topic] = int(counts.get(cid, 0))
        kinds[channel.topic] = schema.name if schema is not None else ""
    have = {t: n for t, n in topics.items() if n > 0}
    if not any(kinds[t] in POINT_CLOUD_SCHEMAS for t in have):
        raise InvalidLog(
            f"{name}: no LiDAR point cloud topic with messages (schemas {sorted(POINT_CLOUD_SCHEMAS)}); "
            f"found {sorted(f'{t} [{kinds[t]}]' for t in topics)}"
        )
    if not any(kinds[t] in TRANSFORM_SCHEMAS for t in have):
        raise InvalidLog(f"{name}: no poses (no transform topic with messages, e.g. /tf)")
    return LogCheck(topics=topics, origin=_stated_origin(meta, name))
