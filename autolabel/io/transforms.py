"""The transform tree of a scene log: the ego poses (map -> base_link over time) and the
static frames (sensors, cameras) below base_link.

`load_transforms` reads every transform message once (Foxglove FrameTransform(s) or ROS 2
TFMessage); `TransformTree.frame_to_ego` walks a sensor frame up to base_link.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from autolabel.elements import Pose
from autolabel.io import schemas as sch
from autolabel.io.decode import Decoders, decoded, stamp_ns
from autolabel.io.errors import MissingTransformError, NoPosesError, reading
from autolabel.io.layout import LogLayout, int64_times
from autolabel.io.pose_track import PoseTrack

Transform = tuple[int, str, str, tuple[float, float, float], tuple[float, float, float, float]]


@dataclass(frozen=True, eq=False)
class TransformTree:
    """`track`: the ego poses; `edges`: child frame -> (parent frame, child -> parent pose),
    the first value of every other transform (calibrations are static)."""

    layout: LogLayout
    topics: tuple[str, ...]
    ego_frame: str
    track: PoseTrack
    edges: dict[str, tuple[str, Pose]]

    def frame_to_ego(self, frame: str) -> Pose:
        """frame -> base_link, walking up the (static) transform tree."""
        pose = Pose.identity()
        current = frame
        for _ in range(64):
            if current == self.ego_frame:
                return pose
            edge = self.edges.get(current)
            if edge is None:
                break
            parent, p = edge
            pose = p.compose(pose)
            current = parent
        raise MissingTransformError(
            self.layout.path,
            f"no transform {self.ego_frame} -> {frame} (static frames: {sorted(self.edges)})",
            topic=", ".join(self.topics),
        )


def load_transforms(
    layout: LogLayout,
    decoders: Decoders,
    channels: Sequence[sch.ChannelInfo],
    *,
    map_frame: str,
    ego_frame: str,
) -> TransformTree:
    """Every transform of `channels`: NoPosesError without a `map_frame` -> `ego_frame` one,
    CorruptLogError for a message or a pose that does not read."""
    times: list[int] = []
    xyz: list[tuple[float, float, float]] = []
    quat: list[tuple[float, float, float, float]] = []
    pairs: set[tuple[str, str]] = set()
    edges: dict[str, tuple[str, Pose]] = {}
    topics = tuple(ch.topic for ch in channels)
    where = ", ".join(topics)
    for ch in channels:
        decode = decoders(ch)
        # File order: the track is sorted afterwards, and the heap merge costs ~40% here.
        for _, log_time, data in layout.messages([ch], ordered=False):
            msg = decoded(layout, decode, data, ch.topic)
            with reading(layout.path, "bad transform message", topic=ch.topic):
                items = list(_transforms(msg, ch.message_encoding, log_time))
            for t, parent, child, trans, q in items:
                pairs.add((parent, child))
                if parent == map_frame and child == ego_frame:
                    times.append(t)
                    xyz.append(trans)
                    quat.append(q)
                elif child not in edges:
                    with reading(
                        layout.path,
                        f"bad transform {parent} -> {child}",
                        topic=ch.topic,
                        catch=ValueError,
                        with_class=False,
                    ):
                        edges[child] = (parent, Pose.from_quaternion(trans, *q, timestamp_ns=t))
    if not times:
        seen = ", ".join(f"{p} -> {c}" for p, c in sorted(pairs)[:12]) or "none"
        raise NoPosesError(
            layout.path, f"no {map_frame} -> {ego_frame} transforms (seen: {seen})", topic=where
        )
    with reading(layout.path, "bad ego pose", topic=where, catch=ValueError, with_class=False):
        track_times = int64_times(layout.path, times, where)
        track = PoseTrack.from_samples(track_times, np.array(xyz), np.array(quat))
    return TransformTree(
        layout=layout, topics=topics, ego_frame=ego_frame, track=track, edges=edges
    )


def _transforms(msg: Any, encoding: str, log_time: int) -> Iterator[Transform]:
    """(t_ns, parent, child, (x, y, z), (w, x, y, z)) of every transform in a message."""
    if encoding == "cdr":  # tf2_msgs/msg/TFMessage
        for tr in msg.transforms:
            t = stamp_ns(tr.header.stamp.sec, tr.header.stamp.nanosec)
            a, r = tr.transform.translation, tr.transform.rotation
            yield (
                t if t > 0 else log_time,
                tr.header.frame_id.lstrip("/"),
                tr.child_frame_id.lstrip("/"),
                (a.x, a.y, a.z),
                (r.w, r.x, r.y, r.z),
            )
        return
    # FrameTransforms (a list) or one FrameTransform
    items = msg.transforms if hasattr(msg, "transforms") else [msg]
    for tr in items:
        t = stamp_ns(tr.timestamp.seconds, tr.timestamp.nanos)
        a, r = tr.translation, tr.rotation
        yield (
            t if t > 0 else log_time,
            tr.parent_frame_id.lstrip("/"),
            tr.child_frame_id.lstrip("/"),
            (a.x, a.y, a.z),
            (r.w, r.x, r.y, r.z),
        )
