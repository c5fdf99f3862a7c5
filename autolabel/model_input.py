"""The model's input per keyframe: LiDAR BEV, camera BEV, or both, from one function.

Three input settings, each a fixed channel list:
  lidar   the 8 LiDAR channels of autolabel/bev.py (BEV_CHANNELS)
  camera  the 5 camera channels of autolabel/camera_bev.py (CAMERA_BEV_CHANNELS)
  fused   concat(lidar, camera): 13 channels, LiDAR first

`stream_keyframe_inputs` is the one path from sweeps and images to model input: training data
with cameras (autolabel/datagen.py, which reads back the simulated log) and labeling
(autolabel/pipeline.py) both call it, so a model sees at training time what it sees on a log.
The camera BEV is projected on flat ground (z = 0 in base_link) in every setting: a fused and
a camera-only model see the same camera channels, and a camera-only log needs no LiDAR ground.

Which setting a model takes: the `channels` its checkpoint meta records (training data from
`autolabel datagen` names them, see `cache_channels`), else its `in_channels` (8, 5, 13).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from autolabel.bev import BEV_CHANNELS, HEIGHT_SCALE_M, BevConfig, stream_keyframe_features
from autolabel.camera_bev import (
    CAMERA_BEV_CHANNELS,
    CameraBevConfig,
    CameraBevProjector,
    stream_camera_features,
)
from autolabel.elements import Pose
from autolabel.grid import BevGrid
from autolabel.scene import CameraCalibration, CameraImage

if TYPE_CHECKING:
    from autolabel.io.mcap_reader import SceneLogReader

InputKind = Literal["lidar", "camera", "fused"]
INPUT_KINDS: tuple[InputKind, ...] = ("lidar", "camera", "fused")
INPUT_CHANNELS: dict[InputKind, tuple[str, ...]] = {
    "lidar": BEV_CHANNELS,
    "camera": CAMERA_BEV_CHANNELS,
    "fused": BEV_CHANNELS + CAMERA_BEV_CHANNELS,
}


def input_kind_of_channels(channels: Sequence[str]) -> InputKind:
    """The setting whose channel list is exactly `channels`; ValueError otherwise."""
    for kind, names in INPUT_CHANNELS.items():
        if tuple(channels) == names:
            return kind
    raise ValueError(
        f"channels {list(channels)} are none of the input settings "
        f"({', '.join(f'{k}: {len(v)} channels' for k, v in INPUT_CHANNELS.items())})"
    )


def channel_indices(have: Sequence[str], kind: InputKind) -> list[int]:
    """Where the channels of setting `kind` sit in data with channels `have` (a fused cache
    holds the LiDAR and the camera settings too); ValueError names the missing ones."""
    if kind not in INPUT_CHANNELS:
        raise ValueError(f"input must be one of {INPUT_KINDS}, got {kind!r}")
    names = list(have)
    missing = [n for n in INPUT_CHANNELS[kind] if n not in names]
    if missing:
        raise ValueError(f"{kind} input needs channels {missing}; the data has {names}")
    return [names.index(n) for n in INPUT_CHANNELS[kind]]


def model_input_kind(in_channels: int, meta: Mapping[str, Any] | None = None) -> InputKind:
    """The setting a model was trained on: its checkpoint meta's `channels` when recorded
    (checked against `in_channels`), else the only setting with `in_channels` channels."""
    channels = (meta or {}).get("channels")
    if channels is not None:
        kind = input_kind_of_channels(channels)
        if len(INPUT_CHANNELS[kind]) != in_channels:
            raise ValueError(
                f"checkpoint meta names {len(channels)} channels ({kind}) but the model "
                f"takes {in_channels}"
            )
        return kind
    for kind, names in INPUT_CHANNELS.items():
        if len(names) == in_channels:
            return kind
    raise ValueError(
        f"a model with {in_channels} input channels fits no input setting "
        f"({', '.join(f'{k}: {len(v)}' for k, v in INPUT_CHANNELS.items())})"
    )


def choose_input(
    requested: str,
    *,
    model_kind: InputKind | None,
    has_lidar: bool,
    has_cameras: bool,
    where: str = "the log",
) -> InputKind:
    """The input to build: `requested` ("auto" or a setting) checked against the model's
    setting (None: no model, e.g. oracle labels) and what the log has. ValueError names what
    is missing or mismatched."""
    if requested != "auto" and requested not in INPUT_KINDS:
        raise ValueError(f"input must be auto or one of {INPUT_KINDS}, got {requested!r}")
    if requested == "auto":
        if model_kind is not None:
            kind: InputKind = model_kind
        elif has_lidar:
            kind = "lidar"
        elif has_cameras:
            kind = "camera"
        else:
            raise ValueError(f"{where} has neither LiDAR sweeps nor camera images")
    else:
        kind = requested  # type: ignore[assignment]
        if model_kind is not None and kind != model_kind:
            raise ValueError(
                f"input {kind!r} ({len(INPUT_CHANNELS[kind])} channels) does not fit the model, "
                f"which was trained on {model_kind!r} ({len(INPUT_CHANNELS[model_kind])} channels)"
            )
    missing = [
        what
        for what, need, have in (
            ("LiDAR sweeps", kind in ("lidar", "fused"), has_lidar),
            ("camera images", kind in ("camera", "fused"), has_cameras),
        )
        if need and not have
    ]
    if missing:
        raise ValueError(f"{where} has no {' and no '.join(missing)}, which {kind} input needs")
    return kind


def log_sweeps(reader: SceneLogReader) -> Iterator[tuple[int, Pose, np.ndarray]]:
    """A log's sweeps as the input streams take them: (timestamp_ns, ego pose, points in
    base_link)."""
    for sw in reader.iter_sweeps():
        yield sw.timestamp_ns, reader.pose_at(sw.timestamp_ns), sw.points


def build_projector(
    kind: InputKind,
    grid: BevGrid,
    cameras: Mapping[str, CameraCalibration],
    cfg: CameraBevConfig | None = None,
) -> CameraBevProjector | None:
    """The camera projector a setting needs (None for LiDAR-only input)."""
    return CameraBevProjector(grid, cameras, cfg) if kind != "lidar" else None


def stream_keyframe_inputs(
    kind: InputKind,
    keyframes: Sequence[tuple[int, Pose]],
    *,
    grid: BevGrid,
    sweeps: Iterable[tuple[int, Pose, np.ndarray]] | None = None,
    images: Iterable[CameraImage] | None = None,
    pose_at: Any = None,
    bev_cfg: BevConfig | None = None,
    projector: CameraBevProjector | None = None,
    occlusion: bool = False,
) -> Iterator[tuple[int, int, Pose, np.ndarray]]:
    """(keyframe index, timestamp_ns, ego pose, input [C, H, W] float32) per keyframe, in
    time order, C = len(INPUT_CHANNELS[kind]).

    `sweeps`: (timestamp_ns, ego pose, points in that ego frame) in time order (lidar, fused);
    `images`: decoded images in time order, `pose_at(t_ns)` the ego pose at an image's time and
    `projector` the cameras (camera, fused). Both streams are consumed lazily side by side, so
    memory stays bounded by the two windows, not the log. With `occlusion` (fused only), each
    keyframe's camera samples hidden behind what its LiDAR BEV shows standing on the road
    (`lidar_obstacles`) are dropped.
    """
    need_lidar, need_cam = kind in ("lidar", "fused"), kind in ("camera", "fused")
    if need_lidar and sweeps is None:
        raise ValueError(f"{kind} input needs sweeps")
    if need_cam and (images is None or projector is None or pose_at is None):
        raise ValueError(f"{kind} input needs images, pose_at and a camera projector")
    lidar = (
        stream_keyframe_features(sweeps, keyframes, grid, bev_cfg)  # type: ignore[arg-type]
        if need_lidar
        else None
    )
    if occlusion and kind != "fused":
        raise ValueError(f"camera occlusion needs the LiDAR of fused input, not {kind} input")
    lidar_of: dict[int, np.ndarray] = {}  # keyframe -> its LiDAR BEV, set before its camera BEV
    cam = (
        stream_camera_features(
            images,  # type: ignore[arg-type]
            keyframes,
            pose_at,
            projector,  # type: ignore[arg-type]
            obstacles=(lambda i: lidar_obstacles(lidar_of.pop(i))) if occlusion else None,
        )
        if need_cam
        else None
    )
    if cam is None:
        assert lidar is not None
        yield from lidar
        return
    if lidar is None:
        yield from cam
        return
    # both streams emit every keyframe once, in the same (time) order; the camera stream
    # computes keyframe i when asked for it, after the LiDAR stream gave keyframe i
    for i, t, pose, x_lidar in lidar:
        if occlusion:
            lidar_of[i] = x_lidar
        j, _, _, x_cam = next(cam)
        assert i == j, (i, j)
        yield i, t, pose, np.concatenate([x_lidar, x_cam])
    if next(cam, None) is not None:
        raise AssertionError("the camera stream has more keyframes than the LiDAR stream")


def lidar_obstacles(x_lidar: np.ndarray) -> np.ndarray:
    """What stands on each cell, from a LiDAR BEV [8, H, W]: the highest point above the road
    surface in metres where the cell was observed, else 0 (for the camera occlusion test)."""
    hmax = x_lidar[BEV_CHANNELS.index("height_max")] * HEIGHT_SCALE_M
    seen = x_lidar[BEV_CHANNELS.index("observed")] > 0
    return np.where(seen, hmax, 0.0).astype(np.float32)
