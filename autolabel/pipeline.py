"""Scene labeling: one scene log in, the labeled vector map of the whole drive out.

`label_scene` reads one log and, given an output folder, writes files there (map.geojson,
frames.json, gt_frames.json, summary.json, recording.rrd); it needs no database and no queue,
and the service's workers call it as is. It reads top to bottom:
1. keyframe inputs: the log's keyframes and the model input of each (LiDAR, camera or both:
   the setting the model was trained on, autolabel/model_input.py), streamed;
2. `label_keyframes`: the inputs in batches through the model (or, with `oracle`, the log's GT
   rasterized instead), then each keyframe's instances vectorized;
3. fusion: every keyframe's instances on one map-frame canvas, fused and vectorized
   (autolabel/fusion/);
4. outputs: the evaluation against the log's GT when it has one (autolabel/metrics.py), the
   summary and the files.
The Rerun recording, the stage timings and the progress report watch the run as observers
(autolabel/label_observers.py).
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, TypeVar

import numpy as np

from autolabel import __version__
from autolabel.bev import BevConfig
from autolabel.elements import GeoOrigin, MapElement, Pose, VectorMap, clip_to_patch
from autolabel.fusion import FusionConfig, MapCanvas, vectorize_scene
from autolabel.grid import BevGrid
from autolabel.io.mcap_reader import SceneLogReader
from autolabel.label_observers import (
    LabeledKeyframe,
    LabelObserver,
    Observers,
    Progress,
    ProgressReport,
    RerunRecording,
    SceneStart,
    Stage,
    StageTimings,
)
from autolabel.metrics import chamfer_ap, evaluate_scene
from autolabel.model_input import (
    INPUT_KINDS,
    InputKind,
    build_projector,
    choose_input,
    log_sweeps,
    model_input_kind,
    stream_keyframe_inputs,
)

if TYPE_CHECKING:
    from autolabel.camera_bev import CameraBevProjector
    from autolabel.model.checkpoint import LoadedModel
    from autolabel.tracing.vectorize import VectorizeOptions

log = logging.getLogger(__name__)
T = TypeVar("T")
ORACLE_VERSION = "oracle"


@dataclass(frozen=True)
class LabelConfig:
    """Everything that shapes a labeling run (recorded with each label version)."""

    grid: BevGrid = field(default_factory=BevGrid)
    bev: BevConfig = field(default_factory=BevConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    keyframe_hz: float = 2.0
    score_threshold: float = 0.5
    batch_size: int = 8
    # also predict each keyframe's y-mirror and merge the two (predict_instances(flip_tta=))
    flip_tta: bool = False
    backend: Literal["potrace", "opencv"] = "potrace"
    oracle: bool = False  # vectorize the rasterized GT instead of running the model
    # the model's input: "auto" = what the model was trained on (model_input.model_input_kind;
    # with oracle, LiDAR when the log has it, else camera), or force lidar / camera / fused
    input: Literal["auto", "lidar", "camera", "fused"] = "auto"
    write_recording: bool = True
    crs: Literal["wgs84", "local"] = "wgs84"  # map.geojson: RFC 7946 WGS84 or map-frame metres
    # scores become calibrated probabilities (autolabel/confidence) when the checkpoint has a
    # calibrator; False keeps the raw scores (what `autolabel calibrate` fits on)
    calibrated: bool = True
    # fused elements at or above their class's threshold for this precision (on the
    # calibration drives) are auto-accepted; None: none is
    auto_accept_precision: float | None = 0.98

    def __post_init__(self) -> None:
        if self.backend not in ("potrace", "opencv"):
            raise ValueError(f"backend must be 'potrace' or 'opencv', got {self.backend!r}")
        if self.crs not in ("wgs84", "local"):
            raise ValueError(f"crs must be 'wgs84' or 'local', got {self.crs!r}")
        if not self.keyframe_hz > 0:
            raise ValueError(f"keyframe_hz must be positive, got {self.keyframe_hz}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if self.input != "auto" and self.input not in INPUT_KINDS:
            raise ValueError(f"input must be auto or one of {INPUT_KINDS}, got {self.input!r}")
        p = self.auto_accept_precision
        if p is not None and not 0 < p <= 1:
            raise ValueError(f"auto_accept_precision must be in (0, 1] or None, got {p}")

    def to_dict(self) -> dict[str, Any]:
        from dataclasses import asdict

        return asdict(self)


@dataclass(frozen=True, eq=False)
class SceneResult:
    scene_id: str
    scene_map: VectorMap  # map frame, with the log's origin
    frames: dict[str, list[MapElement]]  # keyframe timestamp (str) -> ego-frame predictions
    gt_frames: dict[str, list[MapElement]] | None
    keyframe_poses: dict[str, Pose]
    summary: dict[str, Any]
    files: dict[str, Path]
    model_version: str


# masks bool [K, H, W], class ids, scores, and per instance what its query knows besides the
# score (TileInstances.query_attrs; None for oracle instances)
Instances = tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, str]] | None]


@dataclass(frozen=True, eq=False)
class ModelInstances:
    """The model's instances of a batch of keyframe inputs."""

    model: LoadedModel
    config: LabelConfig
    stage: Stage = "inference"

    def __call__(self, indices: Sequence[int], bevs: np.ndarray) -> list[Instances]:
        from autolabel.predict import predict_instances

        inst = predict_instances(
            self.model.model,
            bevs,
            score_threshold=self.config.score_threshold,
            batch_size=self.config.batch_size,
            flip_tta=self.config.flip_tta,
        )
        return [(t.masks, t.class_ids, t.scores, t.query_attrs()) for t in inst]


@dataclass(frozen=True, eq=False)
class OracleInstances:
    """The log's GT on each keyframe's patch, rasterized as the model's instances (score 1)."""

    gt_map: VectorMap
    keyframes: Sequence[tuple[int, Pose]]
    grid: BevGrid
    stage: Stage = "rasterize_gt"

    def __call__(self, indices: Sequence[int], bevs: np.ndarray) -> list[Instances]:
        from autolabel.raster import rasterize_instances

        out = []
        for i in indices:
            patch = clip_to_patch(self.gt_map, self.keyframes[i][1], self.grid)
            inst = rasterize_instances(patch, self.grid)
            out.append((inst.masks, inst.class_ids, np.ones(len(inst.class_ids)), None))
        return out


def label_keyframes(
    inputs: Iterable[tuple[int, np.ndarray]],
    keyframes: Sequence[tuple[int, Pose]],
    instances: ModelInstances | OracleInstances,
    *,
    config: LabelConfig,
    options: VectorizeOptions,
    watch: Observers,
) -> Iterator[LabeledKeyframe]:
    """Keyframe inputs (index into `keyframes`, model input [C, H, W]) -> labeled keyframes, in
    input order: `config.batch_size` inputs at a time go through `instances` together, then
    each keyframe's instances are vectorized (ego frame)."""
    from autolabel.confidence.features import with_bev_evidence
    from autolabel.tracing.vectorize import vectorize_instances

    for batch in _batches(inputs, config.batch_size):
        indices = [i for i, _ in batch]
        bevs = np.stack([b for _, b in batch])
        with watch.stage(instances.stage):
            predicted = instances(indices, bevs)
        for i, bev, (masks, class_ids, scores, attrs) in zip(indices, bevs, predicted, strict=True):
            with watch.stage("vectorize"):
                elements = vectorize_instances(
                    masks,
                    class_ids,
                    scores,
                    config.grid,
                    backend=config.backend,
                    score_threshold=config.score_threshold,
                    options=options,
                    instance_attrs=attrs,
                )
            with watch.stage("confidence"):
                elements = with_bev_evidence(elements, bev, config.grid)  # confidence features
            t_ns, pose = keyframes[i]
            yield LabeledKeyframe(i, t_ns, pose, bev, masks, class_ids, scores, elements)


def _batches(items: Iterable[T], size: int) -> Iterator[list[T]]:
    batch: list[T] = []
    for item in items:
        batch.append(item)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch


@dataclass(frozen=True, eq=False)
class _SceneInputs:
    """What a log gives the run before its sweeps and images stream."""

    kind: InputKind
    scene_id: str
    origin: GeoOrigin | None
    gt_map: VectorMap | None
    keyframes: list[tuple[int, Pose]]
    projector: CameraBevProjector | None  # None for LiDAR-only input


def _scene_inputs(
    reader: SceneLogReader,
    log_path: Path,
    model: LoadedModel | None,
    config: LabelConfig,
    scene_id: str | None,
) -> _SceneInputs:
    model_kind = None if model is None else model_input_kind(model.config.in_channels, model.meta)
    kind = choose_input(
        config.input,
        model_kind=model_kind,
        has_lidar=reader.has_lidar,
        has_cameras=bool(reader.image_topics),
        where=str(log_path),
    )
    scene_id = scene_id or reader.info.name or log_path.stem
    gt_map = reader.gt_map()
    if config.oracle and gt_map is None:
        raise ValueError(f"{log_path}: --oracle needs a log with a ground-truth map")
    keyframes = [(t, reader.pose_at(t)) for t in reader.keyframe_times(hz=config.keyframe_hz)]
    # a LiDAR-only run never touches the camera topics
    projector = None if kind == "lidar" else build_projector(kind, config.grid, reader.cameras)
    if not keyframes:
        raise ValueError(
            f"{log_path}: no keyframes (the log has no LiDAR sweeps or images with poses)"
        )
    return _SceneInputs(
        kind=kind,
        scene_id=scene_id,
        origin=reader.info.origin,
        gt_map=gt_map,
        keyframes=keyframes,
        projector=projector,
    )


def _keyframe_inputs(
    reader: SceneLogReader, scene: _SceneInputs, config: LabelConfig, watch: Observers
) -> Iterator[tuple[int, np.ndarray]]:
    """(keyframe index, model input [C, H, W]) per keyframe, streamed from the log."""
    sweeps = (
        watch.sweeps(watch.timed("decode", log_sweeps(reader))) if scene.kind != "camera" else None
    )
    images = watch.timed("decode", reader.iter_images()) if scene.projector is not None else None
    stream = stream_keyframe_inputs(
        scene.kind,
        scene.keyframes,
        grid=config.grid,
        sweeps=sweeps,
        images=images,
        pose_at=reader.pose_at,
        bev_cfg=config.bev,
        projector=scene.projector,
    )
    return ((i, bev) for i, _, _, bev in watch.timed("bev", stream))


def label_scene(
    log_path: Path,
    *,
    model: LoadedModel | None,
    config: LabelConfig,
    out_dir: Path | None,
    scene_id: str | None = None,
    progress: Progress | None = None,
    grpc_url: str | None = None,
    version: int | str = 1,
    observers: Sequence[LabelObserver] = (),
) -> SceneResult:
    """Label one scene log. With `config.oracle` no model is needed (the log's GT is used).

    Writes into `out_dir` (when given): map.geojson, frames.json, gt_frames.json (logs with
    GT), summary.json and recording.rrd (with `config.write_recording`, which also streams the
    recording to `grpc_url` when given). `observers` watch the run besides the recording, the
    stage timings and `progress` (autolabel/label_observers.py). Raises
    autolabel.io.errors.SceneLogError subclasses for bad logs, ValueError for bad arguments
    and for a log that lacks what the model's input needs (a camera model on a LiDAR-only log).
    A log without LiDAR (cameras only) is read when the input is camera (or for oracle labels).
    """
    t_start = time.perf_counter()
    log_path = Path(log_path)
    if model is None and not config.oracle:
        raise ValueError("label_scene needs a model unless config.oracle is set")
    if config.oracle:
        model = None
    grid = config.grid
    timings = StageTimings()
    recording = _recording(config, out_dir, grpc_url, version)
    watch = Observers(
        [
            timings,
            *([recording] if recording is not None else []),
            *([ProgressReport(progress)] if progress is not None else []),
            *observers,
        ]
    )
    from autolabel.tracing.vectorize import options_for_boundary_mode

    # a model trained on polyline boundary masks (the ablation) has its boundaries traced as lines
    vec_options = options_for_boundary_mode(
        None if model is None else model.meta.get("boundary_mode")
    )
    with SceneLogReader(log_path, require_lidar=False) as reader:
        with watch.stage("decode"):
            scene = _scene_inputs(reader, log_path, model, config, scene_id)
        gt_map = scene.gt_map
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
        watch.started(SceneStart(scene.scene_id, scene.keyframes, gt_map, grid))

        instances: ModelInstances | OracleInstances
        if model is not None:
            instances = ModelInstances(model, config)
        else:
            assert gt_map is not None
            instances = OracleInstances(gt_map, scene.keyframes, grid)
        labeled = label_keyframes(
            _keyframe_inputs(reader, scene, config, watch),
            scene.keyframes,
            instances,
            config=config,
            options=vec_options,
            watch=watch,
        )
        canvas = MapCanvas(scene.keyframes[0][1].translation[:2], config.fusion)
        frames: dict[str, list[MapElement]] = {}
        gt_frames: dict[str, list[MapElement]] | None = {} if gt_map is not None else None
        poses: dict[str, Pose] = {}
        for kf in labeled:
            frames[kf.token], poses[kf.token] = kf.elements, kf.pose
            if gt_frames is not None:
                assert gt_map is not None
                gt_frames[kf.token] = list(clip_to_patch(gt_map, kf.pose, grid))
            with watch.stage("fusion"):
                canvas.add_frame(kf.masks, kf.class_ids, kf.scores, kf.pose, grid)
            watch.keyframe(kf)
        with watch.stage("fusion"):
            fused = vectorize_scene(
                canvas, scene_id=scene.scene_id, backend=config.backend, options=vec_options
            )
            raw_map = VectorMap(tuple(fused), frame="map", origin=scene.origin)
        with watch.stage("confidence"):
            conf = _with_confidence(frames, raw_map, poses, model, config)
        scene_map = conf.scene_map
        watch.fused(scene_map)

        model_version = ORACLE_VERSION if model is None else model.version
        summary: dict[str, Any] = {
            "scene_id": scene.scene_id,
            "log": str(log_path),
            "autolabel_version": __version__,
            "model_version": model_version,
            "input": scene.kind,
            "lidar_window_s": config.bev.window_s,
            "lidar_drop_moving": config.bev.drop_moving,
            "keyframes": len(scene.keyframes),
            "duration_s": reader.duration_ns / 1e9,
            "counts": scene_map.counts(),
            "frame_counts": {
                "elements": sum(len(v) for v in frames.values()),
            },
            "nonfinite_points_dropped": reader.nonfinite_dropped,
            "confidence": conf.confidence,
            "auto_accept": conf.auto_accept,
        }
    if gt_map is not None:
        assert gt_frames is not None
        with watch.stage("evaluate"):
            # the AP of the model's raw scores, comparable with every earlier run
            summary["per_frame"] = chamfer_ap(frames, gt_frames, canonical_order=True).to_dict()
            summary["scene"] = evaluate_scene(raw_map, gt_map, poses, grid)
    frames = conf.frames

    files: dict[str, Path] = {}
    if recording is not None and recording.path is not None:
        files["recording"] = recording.path
    if out_dir is not None:
        with watch.stage("write"):
            files.update(
                _write_outputs(
                    out_dir, scene_map, frames, gt_frames, scene.scene_id, model_version, config.crs
                )
            )
    summary["timings_s"] = {k: round(v, 4) for k, v in timings.seconds.items()}
    summary["total_s"] = round(time.perf_counter() - t_start, 4)
    if out_dir is not None:
        files["summary"] = out_dir / "summary.json"
        files["summary"].write_text(json.dumps(summary, indent=2))
    watch.finished()
    return SceneResult(
        scene_id=scene.scene_id,
        scene_map=scene_map,
        frames=frames,
        gt_frames=gt_frames,
        keyframe_poses=poses,
        summary=summary,
        files=files,
        model_version=model_version,
    )


def _with_confidence(
    frames: dict[str, list[MapElement]],
    scene_map: VectorMap,
    poses: dict[str, Pose],
    model: LoadedModel | None,
    config: LabelConfig,
) -> Any:
    """The labels with calibrated confidence and review states (autolabel/confidence)."""
    from autolabel.confidence import assign_confidence, calibrator_for

    if config.calibrated:
        calibrator, source = calibrator_for(model)
    else:
        calibrator, source = None, "calibration off (LabelConfig.calibrated)"
    return assign_confidence(
        frames,
        scene_map,
        poses,
        config.grid,
        calibrator=calibrator,
        source=source,
        precision_target=config.auto_accept_precision,
    )


def _recording(
    config: LabelConfig, out_dir: Path | None, grpc_url: str | None, version: int | str
) -> RerunRecording | None:
    """The Rerun recording the run writes (to out_dir/recording.rrd) or streams, if any."""
    if not config.write_recording or (out_dir is None and grpc_url is None):
        return None
    return RerunRecording(
        version=version,
        path=out_dir / "recording.rrd" if out_dir is not None else None,
        grpc_url=grpc_url,
        lidar_window_s=config.bev.window_s,
    )


def _write_outputs(
    out_dir: Path,
    scene_map: VectorMap,
    frames: dict[str, list[MapElement]],
    gt_frames: dict[str, list[MapElement]] | None,
    scene_id: str,
    model_version: str,
    crs: Literal["wgs84", "local"],
) -> dict[str, Path]:
    from autolabel.geojson_export import vector_map_to_geojson
    from autolabel.maptr_format import write_results

    files: dict[str, Path] = {}
    props = [{"scene_id": scene_id, "model_version": model_version} for _ in scene_map]
    if crs == "wgs84" and scene_map.origin is None:
        log.warning("%s has no geodetic origin: writing map.geojson in local metres", scene_id)
        crs = "local"
    gj = vector_map_to_geojson(
        scene_map,
        crs=crs,
        properties=props,
        collection_properties={"scene_id": scene_id, "model_version": model_version},
    )
    files["geojson"] = out_dir / "map.geojson"
    files["geojson"].write_text(json.dumps(gj))
    files["frames"] = out_dir / "frames.json"
    write_results(files["frames"], frames, with_scores=True)
    if gt_frames is not None:
        files["gt_frames"] = out_dir / "gt_frames.json"
        write_results(files["gt_frames"], gt_frames, with_scores=False)
    return files
