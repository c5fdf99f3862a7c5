"""Scene-log messages decoded into our types: point clouds, camera images and calibrations,
the GT map. Foxglove protobuf and ROS 2 CDR messages alike.

`Decoders` builds each channel's decoder once from its schema; `decoded` runs one. The
`decode_*` functions read the fields of a decoded message; a message that lacks them or
holds bad values raises the matching SceneLogError (`errors.reading`), never the
parser's own exception.
"""

from __future__ import annotations

import contextlib
import io
import json
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from autolabel.elements import Pose, VectorMap
from autolabel.io import schemas as sch
from autolabel.io.errors import (
    ImageDecodeError,
    PointCloudFormatError,
    UnknownSchemaError,
    reading,
)
from autolabel.io.gt_geojson import vector_map_from_feature_collection
from autolabel.io.layout import LogLayout
from autolabel.io.pointcloud import FOXGLOVE_TYPES, ROS2_TYPES, missing_fields, packed_dtype
from autolabel.scene import CameraCalibration, CameraImage

Decoder = Callable[[bytes], Any]


class Decoders:
    """The message decoder of each channel of `layout`, built on first use."""

    def __init__(self, layout: LogLayout) -> None:
        self._layout = layout
        self._by_channel: dict[int, Decoder] = {}

    def __call__(self, ch: sch.ChannelInfo) -> Decoder:
        """CorruptLogError when the channel's schema does not parse, UnknownSchemaError when
        no decoder reads it."""
        dec = self._by_channel.get(ch.channel_id)
        if dec is not None:
            return dec
        summary = self._layout.summary
        schema: Schema | None = summary.schemas.get(summary.channels[ch.channel_id].schema_id)
        path = self._layout.path
        with reading(path, f"schema {ch.schema_name!r} does not parse", topic=ch.topic):
            factory = (
                ProtobufDecoderFactory()
                if ch.message_encoding == "protobuf"
                else Ros2DecoderFactory()
            )
            # mcap_ros2's schema parser prints its complaints to stderr: keep them out of our logs.
            with contextlib.redirect_stderr(io.StringIO()):
                dec = factory.decoder_for(ch.message_encoding, schema)
        if dec is None:
            raise UnknownSchemaError(
                path, f"no decoder for schema {ch.schema_name!r}", topic=ch.topic
            )
        self._by_channel[ch.channel_id] = dec
        return dec


def decoded(layout: LogLayout, decode: Decoder, data: bytes, topic: str) -> Any:
    """One message decoded (CorruptLogError when it does not decode)."""
    with reading(layout.path, "message does not decode", topic=topic):
        return decode(data)


def stamp_ns(sec: int, nsec: int) -> int:
    return int(sec) * 1_000_000_000 + int(nsec)


# -- point clouds ---------------------------------------------------------------------------
def decode_cloud(
    layout: LogLayout, ch: sch.ChannelInfo, decode: Decoder, data: bytes, log_time: int
) -> tuple[int, str, np.ndarray, Pose | None]:
    """(timestamp, frame_id, packed structured points, the cloud's own pose or None) of one
    point-cloud message; the log time stands in for a missing stamp. PointCloudFormatError
    for a cloud whose fields or data do not fit its layout."""
    msg = decoded(layout, decode, data, ch.topic)
    with reading(
        layout.path,
        "bad point cloud",
        topic=ch.topic,
        error=PointCloudFormatError,
        with_class=False,
    ):
        if ch.message_encoding == "protobuf":
            t = msg.timestamp.seconds * 1_000_000_000 + msg.timestamp.nanos
            stride = int(msg.point_stride)
            fields = [(f.name, int(f.offset), int(f.type)) for f in msg.fields]
            dtype = packed_dtype(fields, stride=stride, type_names=FOXGLOVE_TYPES)
            buf = msg.data
            if len(buf) % stride:
                raise ValueError(f"data length {len(buf)} is not a multiple of the stride {stride}")
            _require_fields(layout, dtype, ch.topic)
            packed = np.frombuffer(buf, dtype=dtype)
            cloud_pose = _foxglove_pose(msg.pose) if msg.HasField("pose") else None
        else:
            t = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            fields = [(f.name, int(f.offset), int(f.datatype)) for f in msg.fields]
            dtype = packed_dtype(
                fields,
                stride=int(msg.point_step),
                type_names=ROS2_TYPES,
                big_endian=bool(msg.is_bigendian),
            )
            _require_fields(layout, dtype, ch.topic)
            packed = _ros2_points(
                bytes(msg.data), dtype, int(msg.height), int(msg.width), int(msg.row_step)
            )
            cloud_pose = None
        frame = str(msg.header.frame_id if ch.message_encoding == "cdr" else msg.frame_id)
    return (int(t) if t > 0 else int(log_time)), frame.lstrip("/"), packed, cloud_pose


def _require_fields(layout: LogLayout, dtype: np.dtype, topic: str) -> None:
    missing = missing_fields(dtype)
    if missing:
        raise PointCloudFormatError(
            layout.path,
            f"point cloud lacks fields {missing} (has {list(dtype.names or ())})",
            topic=topic,
        )


def _foxglove_pose(p: Any) -> Pose | None:
    o = p.orientation
    q = (o.w, o.x, o.y, o.z)
    t = (p.position.x, p.position.y, p.position.z)
    if q in ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)) and t == (0.0, 0.0, 0.0):
        return None  # identity (or unset): skip the extra transform
    return Pose.from_quaternion(t, *q)


def _ros2_points(
    data: bytes, dtype: np.dtype, height: int, width: int, row_step: int
) -> np.ndarray:
    n = height * width
    stride = dtype.itemsize
    if row_step == width * stride or height <= 1:
        if len(data) < n * stride:
            raise ValueError(
                f"data holds {len(data)} bytes, {n} points x {stride} need {n * stride}"
            )
        return np.frombuffer(data, dtype=dtype, count=n)
    if row_step < width * stride or len(data) < (height - 1) * row_step + width * stride:
        raise ValueError(
            f"row_step {row_step} and data length {len(data)} do not fit {height} x {width} points"
        )
    rows = np.ndarray((height, width), dtype=dtype, buffer=data, strides=(row_step, stride))
    return rows.reshape(-1)


# -- cameras --------------------------------------------------------------------------------
def decode_calibration(
    layout: LogLayout,
    ch: sch.ChannelInfo,
    msg: Any,
    *,
    default_frame: str,
    frame_to_ego: Callable[[str], Pose],
) -> CameraCalibration:
    """A camera_info / CameraCalibration message as a CameraCalibration, mounted by
    `frame_to_ego` (its frame, or `default_frame` when the message names none)."""
    with reading(layout.path, "bad camera calibration", topic=ch.topic):
        if ch.message_encoding == "cdr":  # sensor_msgs/msg/CameraInfo
            frame = str(msg.header.frame_id)
            k, d = list(msg.k), tuple(float(v) for v in msg.d)
        else:
            frame = str(msg.frame_id)
            k, d = list(msg.K), tuple(float(v) for v in msg.D)
        width, height, model = int(msg.width), int(msg.height), str(msg.distortion_model)
        kk = np.array(k, dtype=np.float64)
        if kk.shape != (9,) or not np.isfinite(kk).all():
            raise ValueError(f"K must hold 9 finite numbers, got {k}")
        kk = kk.reshape(3, 3)
        if not (kk[0, 0] > 0 and kk[1, 1] > 0) or width < 1 or height < 1:
            raise ValueError(
                f"fx {kk[0, 0]}, fy {kk[1, 1]}, size {width}x{height} must be positive"
            )
    frame = frame.lstrip("/") or default_frame
    return CameraCalibration(
        frame_id=frame,
        width=width,
        height=height,
        K=kk,
        camera_to_ego=frame_to_ego(frame),
        D=d,
        distortion_model=model,
    )


def decode_image(
    layout: LogLayout,
    ch: sch.ChannelInfo,
    cam: CameraCalibration,
    msg: Any,
    log_time: int,
    *,
    pixels: bool,
) -> CameraImage:
    """One CompressedImage message of camera `cam`; with `pixels`, decoded and checked
    against the calibration's size (ImageDecodeError for a corrupt, truncated, unknown or
    wrong-size image)."""
    with reading(layout.path, "bad image message", topic=ch.topic, error=ImageDecodeError):
        if ch.message_encoding == "cdr":
            t = stamp_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)
        else:
            t = stamp_ns(msg.timestamp.seconds, msg.timestamp.nanos)
        fmt_text, buf = str(msg.format), bytes(msg.data)
    fmt = image_format(fmt_text)
    if fmt is None:
        raise ImageDecodeError(
            layout.path,
            f"unsupported image format {fmt_text!r} (expected jpeg or png)",
            topic=ch.topic,
        )
    t = int(t) if t > 0 else int(log_time)
    img = _decode_pixels(layout, buf, fmt, cam, ch.topic, t) if pixels else None
    return CameraImage(timestamp_ns=t, frame_id=cam.frame_id, data=buf, format=fmt, pixels=img)


def _decode_pixels(
    layout: LogLayout, buf: bytes, fmt: str, cam: CameraCalibration, topic: str, t: int
) -> np.ndarray:
    where = f"image at {t} ns"
    if fmt == "jpeg" and not buf.rstrip(b"\x00").endswith(b"\xff\xd9"):
        # libjpeg decodes a truncated file into a half-grey image with only a warning
        raise ImageDecodeError(
            layout.path, f"{where}: truncated JPEG (no end-of-image marker)", topic=topic
        )
    img = cv2.imdecode(np.frombuffer(buf, np.uint8), cv2.IMREAD_COLOR) if buf else None
    if img is None:
        raise ImageDecodeError(
            layout.path, f"{where}: {len(buf)} bytes do not decode as {fmt}", topic=topic
        )
    if img.shape[:2] != (cam.height, cam.width):
        raise ImageDecodeError(
            layout.path,
            f"{where}: image is {img.shape[1]}x{img.shape[0]} but its calibration says "
            f"{cam.width}x{cam.height}",
            topic=topic,
        )
    return img


def image_format(text: str) -> str | None:
    """'jpeg' / 'png' from a CompressedImage format ("jpeg", "png", ROS 2's "rgb8; jpeg
    compressed bgr8"), None for anything else."""
    low = text.lower()
    if "jpeg" in low or "jpg" in low:
        return "jpeg"
    if "png" in low:
        return "png"
    return None


# -- GT map ---------------------------------------------------------------------------------
def decode_gt_map(
    layout: LogLayout, ch: sch.ChannelInfo, decode: Decoder, data: bytes
) -> VectorMap:
    """The GT vector map of a GeoJSON message (CorruptLogError when it is not one)."""
    with reading(layout.path, "bad ground-truth map", topic=ch.topic, with_class=False):
        text = decode(data).geojson
        return vector_map_from_feature_collection(json.loads(text))
