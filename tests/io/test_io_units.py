"""Units under the reader: packed layouts, pose interpolation, FrameTransforms, bounded memory."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from mcap_protobuf.writer import Writer as ProtobufWriter
from mcap_samples import T0_NS, synthetic_scene, write_foxglove

from autolabel.elements import Pose
from autolabel.io import (
    CorruptLogError,
    NoPosesError,
    PointCloudFormatError,
    SceneLogReader,
)
from autolabel.io.errors import reading
from autolabel.io.pointcloud import (
    FOXGLOVE_TYPES,
    MISSING_RING,
    ROS2_TYPES,
    packed_dtype,
    to_point_array,
)
from autolabel.io.pose_track import PoseTrack
from autolabel.scene import POINT_DTYPE


def test_generic_layout_float64_no_ring_with_transform_and_nan():
    dt = packed_dtype(
        [("z", 0, 8), ("x", 8, 8), ("y", 16, 8), ("intensity", 24, 1)],
        stride=32,
        type_names=FOXGLOVE_TYPES,
    )
    packed = np.zeros(4, dtype=dt)
    packed["x"] = [1.0, 2.0, np.nan, 4.0]
    packed["y"] = [0.5, 0.0, 0.0, 1.0]
    packed["z"] = [0.0, 1.0, 0.0, -1.0]
    packed["intensity"] = [10, 20, 30, 255]
    rot = Pose.from_xy_yaw(0, 0, np.pi / 2).rotation
    out, dropped = to_point_array(packed, rot, np.array([10.0, 0.0, 1.0]))
    assert dropped == 1 and out.dtype == POINT_DTYPE
    keep = [0, 1, 3]
    want = np.stack([packed["x"][keep], packed["y"][keep], packed["z"][keep]], 1) @ rot.T + [
        10.0,
        0.0,
        1.0,
    ]
    np.testing.assert_allclose(np.stack([out["x"], out["y"], out["z"]], 1), want, atol=1e-5)
    np.testing.assert_array_equal(out["intensity"], [10, 20, 255])  # uint8 in Foxglove's numbering
    assert np.all(out["ring"] == MISSING_RING)


def test_type_numberings_differ_between_foxglove_and_ros2():
    assert packed_dtype([("a", 0, 1)], stride=4, type_names=FOXGLOVE_TYPES)["a"] == np.dtype("u1")
    assert packed_dtype([("a", 0, 1)], stride=4, type_names=ROS2_TYPES)["a"] == np.dtype("i1")
    assert packed_dtype([("a", 0, 7)], stride=4, type_names=ROS2_TYPES, big_endian=True)[
        "a"
    ] == np.dtype(">f4")
    with pytest.raises(ValueError, match="runs past"):
        packed_dtype([("x", 2, 7)], stride=4, type_names=FOXGLOVE_TYPES)
    with pytest.raises(ValueError, match="unknown numeric type"):
        packed_dtype([("x", 0, 9)], stride=4, type_names=FOXGLOVE_TYPES)


def test_slerp_takes_the_short_way_across_pi():
    a = Pose.from_xy_yaw(0, 0, 3.0, timestamp_ns=0)
    b = Pose.from_xy_yaw(2, 0, -3.0, timestamp_ns=100)  # 0.283 rad apart through +-pi
    track = PoseTrack.from_samples(
        np.array([0, 100]),
        np.array([a.translation, b.translation]),
        np.array([a.quaternion(), b.quaternion()]),
    )
    mid = track.at(50)
    assert abs(abs(mid.yaw_rad) - np.pi) < 1e-9
    np.testing.assert_allclose(mid.translation, [1, 0, 0])
    q1 = track.at(25)
    assert q1.yaw_rad == pytest.approx(3.0 + (2 * np.pi - 6.0) / 4, abs=1e-9)


def test_pose_track_sorts_and_dedups():
    t = np.array([30, 10, 20, 10])
    xyz = np.array([[3.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [9.0, 0, 0]])
    q = np.tile([1.0, 0, 0, 0], (4, 1))
    track = PoseTrack.from_samples(t, xyz, q)
    assert track.times_ns.tolist() == [10, 20, 30]
    assert track.translations[:, 0].tolist() == [1.0, 2.0, 3.0]  # first of equal times kept
    with pytest.raises(ValueError, match="zero quaternion"):
        PoseTrack.from_samples(np.array([0]), np.zeros((1, 3)), np.zeros((1, 4)))


def test_frame_transforms_plural_and_slash_frames(tmp_path):
    """foxglove.FrameTransforms with several transforms per message; '/map' style ids."""
    path = tmp_path / "plural.mcap"
    with open(path, "wb") as f, ProtobufWriter(f) as w:
        for i in range(3):
            t = T0_NS + i * 100_000_000
            msg = FrameTransforms()
            for parent, child, x in (("/map", "/base_link", float(i)), ("base_link", "lidar", 1.5)):
                tr = msg.transforms.add(parent_frame_id=parent, child_frame_id=child)
                tr.timestamp.FromNanoseconds(t)
                tr.translation.x = x
                tr.rotation.w = 1.0
            w.write_message("/tf", msg, log_time=t, publish_time=t)
            cloud = PointCloud(
                frame_id="lidar",
                point_stride=20,
                data=np.ones(20, np.float32).tobytes(),
                fields=[
                    PackedElementField(name=n, offset=4 * k, type=7)
                    for k, n in enumerate(POINT_DTYPE.names)
                ],
            )
            cloud.timestamp.FromNanoseconds(t)
            w.write_message("/velodyne_points", cloud, log_time=t, publish_time=t)
    with SceneLogReader(path) as r:
        assert [p.translation[0] for p in r.poses()] == [0.0, 1.0, 2.0]
        sweeps = list(r.iter_sweeps())
        assert len(sweeps) == 3 and np.allclose(
            sweeps[0].points["x"], 2.5
        )  # 1 + the 1.5 m calibration


def _peak_reading(path) -> int:
    with SceneLogReader(path) as r:
        r.poses()
        tracemalloc.start()
        try:
            for _ in r.iter_sweeps():
                pass
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()


def test_streaming_memory_does_not_grow_with_log_length(tmp_path):
    short = write_foxglove(tmp_path / "short.mcap", synthetic_scene(n_sweeps=4, n_points=20_000))
    long = write_foxglove(tmp_path / "long.mcap", synthetic_scene(n_sweeps=40, n_points=20_000))
    sweep_bytes = 20_000 * 20
    peak_short, peak_long = _peak_reading(short), _peak_reading(long)
    assert peak_long < peak_short + sweep_bytes  # 10x the sweeps, not 10x the memory
    assert peak_long < 8 * sweep_bytes


def test_map_frame_cloud_is_moved_into_base_link(tmp_path):
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform

    path = tmp_path / "mapframe.mcap"
    ego = Pose.from_xy_yaw(100.0, 50.0, np.pi / 2, timestamp_ns=T0_NS)
    with open(path, "wb") as f, ProtobufWriter(f) as w:
        tf = FrameTransform(parent_frame_id="map", child_frame_id="base_link")
        tf.timestamp.FromNanoseconds(T0_NS)
        tf.translation.x, tf.translation.y = 100.0, 50.0
        qw, qx, qy, qz = ego.quaternion()
        tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z = qw, qx, qy, qz
        w.write_message("/tf", tf, log_time=T0_NS, publish_time=T0_NS)
        pts = np.zeros(1, POINT_DTYPE)
        pts["x"], pts["y"] = 100.0, 60.0  # 10 m north of the car, which faces north: 10 m ahead
        cloud = PointCloud(
            frame_id="map",
            point_stride=20,
            data=pts.tobytes(),
            fields=[
                PackedElementField(name=n, offset=4 * k, type=7)
                for k, n in enumerate(POINT_DTYPE.names)
            ],
        )
        cloud.timestamp.FromNanoseconds(T0_NS)
        w.write_message("/lidar_top", cloud, log_time=T0_NS, publish_time=T0_NS)
    with SceneLogReader(path) as r:
        (sweep,) = list(r.iter_sweeps())
        np.testing.assert_allclose(
            [sweep.points["x"][0], sweep.points["y"][0]], [10.0, 0.0], atol=1e-4
        )


def test_reading_names_the_file_topic_and_what_failed() -> None:
    """The one error wrapper of the reader: a parser's exception becomes the given
    SceneLogError naming the file, the topic and what was being read; ours pass through."""
    with (
        pytest.raises(CorruptLogError) as err,
        reading("a.mcap", "bad transform message", topic="/tf"),
    ):
        raise KeyError("x")
    assert str(err.value) == "a.mcap topic /tf: bad transform message: KeyError: 'x'"
    assert err.value.__cause__ is None and err.value.topic == "/tf"

    with (
        pytest.raises(PointCloudFormatError, match=r"^a.mcap: bad point cloud: too short; see"),
        reading(
            "a.mcap", "bad point cloud", error=PointCloudFormatError, with_class=False, hint="see"
        ),
    ):
        raise ValueError("too short")

    own = NoPosesError("a.mcap", "no poses")
    with pytest.raises(NoPosesError) as passed, reading("a.mcap", "anything"):
        raise own
    assert passed.value is own

    with pytest.raises(TypeError), reading("a.mcap", "only ValueError", catch=ValueError):
        raise TypeError("not caught")
