"""Read scene logs from MCAP: the Foxglove nuScenes layout and ROS 2 recordings.

`SceneLogReader` picks topics by schema (autolabel/io/schemas.py; `*_topic` arguments override),
streams LiDAR sweeps into base_link as POINT_DTYPE arrays and camera images (decoded with
OpenCV), and gives the ego poses, the camera calibrations, the scene info and the embedded GT
map. Memory is bounded for a log of any length: sweeps and images are decoded one at a time;
what is kept is O(poses) (a few dozen bytes per pose) plus the transform tree.

Every problem with the file surfaces as a `SceneLogError` subclass naming the file, the topic
and the problem (autolabel/io/errors.py), never as a parser's own exception.

The reader is a facade: `layout` finds the topics, `decode` turns messages into our types,
`transforms` holds the pose track and the static frames.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from pathlib import Path
from types import TracebackType

import numpy as np

from autolabel.elements import GeoOrigin, Pose, VectorMap
from autolabel.geodesy import to_wgs84
from autolabel.io import schemas as sch
from autolabel.io.decode import (
    Decoders,
    decode_calibration,
    decode_cloud,
    decode_gt_map,
    decode_image,
    decoded,
)
from autolabel.io.errors import (
    CorruptLogError,
    MissingCalibrationError,
    MissingTransformError,
    NoPointCloudError,
    reading,
)
from autolabel.io.layout import LogLayout
from autolabel.io.mcap_writer import GT_TOPIC, SCENE_INFO
from autolabel.io.pointcloud import to_point_array
from autolabel.io.pose_track import PoseTrack
from autolabel.io.transforms import TransformTree, load_transforms
from autolabel.scene import CameraCalibration, CameraImage, LidarSweep, SceneInfo

log = logging.getLogger(__name__)

_INFO_KEYS = ("name", "location", "origin_lat_deg", "origin_lon_deg", "origin_alt_m")


class SceneLogReader:
    """A scene log opened for reading. Use as a context manager.

    Topic overrides: `lidar_topic` (one point-cloud topic), `tf_topics` (one or several
    transform topics, e.g. ("/tf", "/tf_static")), `gps_topic`, `gt_topic`, `image_topics`
    (the camera image topics to use; default every CompressedImage topic). `map_frame` /
    `ego_frame` name the pose transform (parent -> child). `require_lidar=False` opens a log
    without a point-cloud topic (a camera-only log): `has_lidar` is then False, `iter_sweeps`
    and `sensor_to_ego` raise NoPointCloudError and `keyframe_times` / `duration_ns` use the
    image times. `validate_crcs` checks chunk CRCs,
    which turns silent corruption inside a chunk into a CorruptLogError. `pose_tolerance_ns`:
    how far outside the pose time range `pose_at` holds the end pose.

    The constructor checks the file and the topics (CorruptLogError, NoPointCloudError unless
    `require_lidar=False`, NoPosesError, UnknownSchemaError, MissingTopicError); the
    transforms are read on first use.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        lidar_topic: str | None = None,
        tf_topics: str | Sequence[str] | None = None,
        gps_topic: str | None = None,
        gt_topic: str | None = None,
        image_topics: Sequence[str] | None = None,
        require_lidar: bool = True,
        map_frame: str = "map",
        ego_frame: str = "base_link",
        validate_crcs: bool = True,
        pose_tolerance_ns: int = 100_000_000,
    ) -> None:
        self.path = Path(path)
        self.map_frame = map_frame
        self.ego_frame = ego_frame
        self.pose_tolerance_ns = int(pose_tolerance_ns)
        self.nonfinite_dropped = 0  # points dropped for NaN/inf coordinates or intensity so far
        self._tree: TransformTree | None = None
        self._sensor_frame: str | None = None
        self._lidar_times: np.ndarray | None = None
        self._image_times: np.ndarray | None = None
        self._info: SceneInfo | None = None
        self._cameras: dict[str, CameraCalibration] | None = None
        self._camera_of: dict[str, str] = {}  # image topic -> camera name
        self._file = open(self.path, "rb")  # noqa: SIM115 - closed in close()
        try:
            layout = LogLayout.open(self.path, self._file, validate_crcs=validate_crcs)
            self._layout = layout
            self._decoders = Decoders(layout)
            self._lidar_ch = layout.choose_lidar(lidar_topic, required=require_lidar)
            self._tf = layout.choose_tf(tf_topics)
            self._gps = layout.choose_optional(sch.LOCATION, gps_topic)
            self._gt = layout.choose_optional(sch.GEOJSON, gt_topic, default_topic=GT_TOPIC)
            self._images = layout.choose_images(image_topics)
        except BaseException:
            self._file.close()
            raise

    # -- context manager ------------------------------------------------------------------
    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> SceneLogReader:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- topics -----------------------------------------------------------------------------
    @property
    def has_lidar(self) -> bool:
        """False only for a log opened with `require_lidar=False` that has no point clouds."""
        return self._lidar_ch is not None

    @property
    def _lidar(self) -> sch.ChannelInfo:
        if self._lidar_ch is None:
            raise self._layout.no_point_cloud()
        return self._lidar_ch

    @property
    def lidar_topic(self) -> str | None:
        return self._lidar_ch.topic if self._lidar_ch is not None else None

    @property
    def tf_topics(self) -> tuple[str, ...]:
        return tuple(ch.topic for ch in self._tf)

    @property
    def gt_topic(self) -> str | None:
        return self._gt.topic if self._gt else None

    @property
    def topics(self) -> dict[str, str]:
        """topic -> schema name, for every channel in the file."""
        return {ch.topic: ch.schema_name for ch in self._layout.channels.values()}

    # -- scene info -------------------------------------------------------------------------
    @property
    def info(self) -> SceneInfo:
        """The `scene-info` metadata; without it, the file name and (from the first GPS fix and
        the pose at its time, assuming an east/north map frame) an approximate origin."""
        if self._info is None:
            self._info = self._read_info()
        return self._info

    # -- poses ------------------------------------------------------------------------------
    def poses(self) -> list[Pose]:
        """Ego poses base_link -> map, sorted by time (one per distinct timestamp)."""
        return self._pose_track().poses()

    def pose_times_ns(self) -> np.ndarray:
        """[N] int64 timestamps of `poses()`."""
        return self._pose_track().times_ns.copy()

    def pose_at(self, t_ns: int) -> Pose:
        """The ego pose at `t_ns`, interpolated. Up to `pose_tolerance_ns` (default one 10 Hz
        sweep) outside the pose time range the end pose is held; further out, ValueError."""
        return self._pose_track().at(int(t_ns), tolerance_ns=self.pose_tolerance_ns)

    @property
    def sensor_to_ego(self) -> Pose:
        """LiDAR frame -> base_link (the calibration), composed along the transform tree."""
        return self._frame_to_ego(self._first_sensor_frame())

    # -- sweeps -----------------------------------------------------------------------------
    def iter_sweeps(
        self, *, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[LidarSweep]:
        """Stream the sweeps in time order, points as POINT_DTYPE in base_link.

        `start_ns` inclusive, `end_ns` exclusive. Points with a non-finite coordinate or
        intensity are dropped and counted in `nonfinite_dropped`.
        """
        lidar = self._lidar
        topic = lidar.topic
        decode = self._decoders(lidar)
        to_ego: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        warned = False
        for _, log_time, data in self._layout.messages([lidar], start_ns, end_ns):
            t, frame, packed, cloud_pose = decode_cloud(self._layout, lidar, decode, data, log_time)
            if frame == self.map_frame:
                # Points already in the map frame (some recorders do this): bring them back.
                try:
                    rt = self.pose_at(t).inverse()
                except ValueError as exc:
                    raise MissingTransformError(
                        self.path, f"map-frame cloud without an ego pose: {exc}", topic=topic
                    ) from None
                rot, trans = rt.rotation, rt.translation
            else:
                if frame not in to_ego:
                    p = self._frame_to_ego(frame)
                    to_ego[frame] = (p.rotation, p.translation)
                rot, trans = to_ego[frame]
            if cloud_pose is not None:
                rot, trans = rot @ cloud_pose.rotation, rot @ cloud_pose.translation + trans
            points, dropped = to_point_array(packed, rot, trans)
            if dropped:
                self.nonfinite_dropped += dropped
                if not warned:
                    log.warning(
                        "%s topic %s: dropping points with NaN/inf values", self.path, topic
                    )
                    warned = True
            yield LidarSweep(timestamp_ns=t, points=points, frame_id=self.ego_frame)

    def sweep_times_ns(self) -> np.ndarray:
        """[N] int64 log times of the LiDAR messages, sorted, read from the MCAP message index
        (no point cloud is decoded). In our layout log time = sweep time; a ROS 2 recording
        logs at receipt, so there they trail the clouds' header stamps (which `iter_sweeps`
        reports) by the driver latency."""
        if self._lidar_ch is None:
            return np.zeros(0, np.int64)
        if self._lidar_times is None:
            self._lidar_times = self._layout.log_times(self._lidar_ch)
        return self._lidar_times.copy()

    def image_times_ns(self) -> np.ndarray:
        """[N] int64 distinct log times of the camera images (one per rig capture when the
        cameras are triggered together), sorted, from the message index."""
        if self._image_times is None:
            parts = [self._layout.log_times(ch) for ch in self._images]
            self._image_times = np.unique(np.concatenate(parts)) if parts else np.zeros(0, np.int64)
        return self._image_times.copy()

    @property
    def duration_ns(self) -> int:
        """Time from the first to the last sweep (image, in a log without LiDAR)."""
        t = self.sweep_times_ns() if self.has_lidar else self.image_times_ns()
        return int(t[-1] - t[0]) if len(t) else 0

    def keyframe_times(self, hz: float = 2.0) -> list[int]:
        """Sweep times spaced by ~1/hz s (nuScenes keyframes are 2 Hz over 10-20 Hz sweeps),
        restricted to the pose time range so every keyframe has a pose. In a log without
        LiDAR, image capture times instead."""
        if not hz > 0:
            raise ValueError(f"hz must be positive, got {hz}")
        times = self.sweep_times_ns() if self.has_lidar else self.image_times_ns()
        track = self._pose_track()
        times = times[(times >= track.times_ns[0]) & (times <= track.times_ns[-1])]
        if len(times) == 0:
            return []
        period = 1e9 / hz
        # Half a sweep interval of slack so 10 Hz sweeps with jitter still give exact 2 Hz.
        slack = float(np.median(np.diff(times))) / 2 if len(times) > 1 else 0.0
        out = [int(times[0])]
        for t in times[1:]:
            if t - out[-1] >= period - slack:
                out.append(int(t))
        return out

    # -- cameras ----------------------------------------------------------------------------
    @property
    def image_topics(self) -> tuple[str, ...]:
        """The camera image topics read (empty for a log without cameras)."""
        return tuple(ch.topic for ch in self._images)

    @property
    def cameras(self) -> dict[str, CameraCalibration]:
        """Camera name (its calibration's frame id) -> calibration, with `camera_to_ego`
        from the transform tree. Read on first use: a LiDAR-only read never touches the camera
        topics. MissingCalibrationError for an image topic without a calibration,
        MissingTransformError for a camera frame without a path to base_link."""
        if self._cameras is None:
            self._cameras = self._read_cameras()
        return dict(self._cameras)

    def iter_images(
        self,
        *,
        start_ns: int | None = None,
        end_ns: int | None = None,
        cameras: Sequence[str] | None = None,
        decode: bool = True,
    ) -> Iterator[CameraImage]:
        """Stream the camera images in log-time order (`start_ns` inclusive, `end_ns`
        exclusive), of all cameras or the named ones. `frame_id` is the camera name (a key of
        `cameras`); with `decode`, `pixels` holds the BGR uint8 [H, W, 3] image, checked
        against the calibration's size (ImageDecodeError for a corrupt, truncated or
        wrong-size image)."""
        cams = self.cameras
        names = {ch.topic: self._camera_of[ch.topic] for ch in self._images}
        wanted = set(cams if cameras is None else cameras)
        unknown = wanted - set(cams)
        if unknown:
            raise ValueError(f"unknown cameras {sorted(unknown)} (cameras: {sorted(cams)})")
        chans = [ch for ch in self._images if names[ch.topic] in wanted]
        if not chans:
            return
        by_topic = {ch.topic: ch for ch in chans}
        with reading(self.path, "unreadable record", topic=", ".join(by_topic)):
            for topic, log_time, data in self._layout.messages(chans, start_ns, end_ns):
                ch = by_topic[topic]
                msg = decoded(self._layout, self._decoders(ch), data, topic)
                yield decode_image(
                    self._layout, ch, cams[names[topic]], msg, log_time, pixels=decode
                )

    # -- GT map -----------------------------------------------------------------------------
    def gt_map(self) -> VectorMap | None:
        """The embedded GT vector map (map frame), or None when the log has none."""
        if self._gt is None:
            return None
        decode = self._decoders(self._gt)
        for _, _, data in self._layout.messages([self._gt]):
            vm = decode_gt_map(self._layout, self._gt, decode, data)
            if vm.origin is None and self.info.origin is not None:
                vm = VectorMap(vm.elements, frame=vm.frame, origin=self.info.origin)
            return vm
        return None

    # == internals ===========================================================================
    def _read_cameras(self) -> dict[str, CameraCalibration]:
        infos = self._layout.matching(sch.CAMERA_CALIBRATION)
        pairs = sch.pair_calibrations(self._images, infos)
        out: dict[str, CameraCalibration] = {}
        for img in self._images:
            info = pairs[img.topic]
            if info is None:
                have = ", ".join(sorted(ch.topic for ch in infos)) or "none"
                raise MissingCalibrationError(
                    self.path,
                    f"no camera calibration topic for this image topic (calibration topics: {have})",
                    topic=img.topic,
                )
            cal = self._read_calibration(info, default_frame=img.topic.strip("/").split("/")[0])
            if cal.frame_id in out:
                raise CorruptLogError(
                    self.path,
                    f"two image topics share camera frame {cal.frame_id!r}",
                    topic=img.topic,
                )
            out[cal.frame_id] = cal
            self._camera_of[img.topic] = cal.frame_id
        return out

    def _read_calibration(self, ch: sch.ChannelInfo, *, default_frame: str) -> CameraCalibration:
        decode = self._decoders(ch)
        for _, _, data in self._layout.messages([ch]):
            msg = decoded(self._layout, decode, data, ch.topic)
            return decode_calibration(
                self._layout, ch, msg, default_frame=default_frame, frame_to_ego=self._frame_to_ego
            )
        raise MissingCalibrationError(
            self.path, "camera calibration topic has no messages", topic=ch.topic
        )

    def _first_sensor_frame(self) -> str:
        if self._sensor_frame is None:
            lidar = self._lidar
            decode = self._decoders(lidar)
            for _, log_time, data in self._layout.messages([lidar]):
                self._sensor_frame = decode_cloud(self._layout, lidar, decode, data, log_time)[1]
                break
            else:
                raise NoPointCloudError(
                    self.path, "point cloud topic has no messages", topic=lidar.topic
                )
        return self._sensor_frame

    def _transforms(self) -> TransformTree:
        if self._tree is None:
            self._tree = load_transforms(
                self._layout,
                self._decoders,
                self._tf,
                map_frame=self.map_frame,
                ego_frame=self.ego_frame,
            )
        return self._tree

    def _pose_track(self) -> PoseTrack:
        return self._transforms().track

    def _frame_to_ego(self, frame: str) -> Pose:
        """frame -> base_link, walking up the (static) transform tree."""
        return self._transforms().frame_to_ego(frame)

    def _read_info(self) -> SceneInfo:
        meta = self._layout.metadata(SCENE_INFO)
        origin = None
        if "origin_lat_deg" in meta and "origin_lon_deg" in meta:
            with reading(self.path, "bad scene-info origin", catch=ValueError, with_class=False):
                origin = GeoOrigin(
                    float(meta["origin_lat_deg"]),
                    float(meta["origin_lon_deg"]),
                    float(meta.get("origin_alt_m", 0.0)),
                )
        elif self._gps is not None:
            origin = self._origin_from_gps()
        extra = {k: v for k, v in meta.items() if k not in _INFO_KEYS}
        return SceneInfo(
            name=meta.get("name") or self.path.stem,
            origin=origin,
            location=meta.get("location", ""),
            extra=extra,
        )

    def _origin_from_gps(self) -> GeoOrigin | None:
        assert self._gps is not None
        decode = self._decoders(self._gps)
        for _, log_time, data in self._layout.messages([self._gps]):
            msg = decoded(self._layout, decode, data, self._gps.topic)
            track = self._pose_track()
            try:
                lat, lon, alt = float(msg.latitude), float(msg.longitude), float(msg.altitude)
                fix = GeoOrigin(lat, lon, alt)
                t = min(max(int(log_time), int(track.times_ns[0])), int(track.times_ns[-1]))
                ego = track.at(t).translation
                lon0, lat0 = to_wgs84(-ego[None, :2], origin=fix)
                return GeoOrigin(float(lat0[0]), float(lon0[0]), alt - float(ego[2]))
            except (AttributeError, TypeError, ValueError):
                return None  # a fix without a usable position: no origin rather than a wrong one
        return None
