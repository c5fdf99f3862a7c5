"""Scene labeling: one scene log in, the labeled vector map of the whole drive out.

`label_scene` is a pure function of its inputs (no database, no queue): it streams the log,
builds the input of every keyframe (LiDAR, camera or both: the setting the model was trained
on, autolabel/model_input.py), runs the model in batches (or, with `oracle`, rasterizes
the log's GT instead), vectorizes each keyframe, fuses all keyframes in the map frame, evaluates
against the GT when the log has one, and writes the outputs. The service's workers call it as is.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from autolabel import __version__
from autolabel.bev import BevConfig
from autolabel.elements import MapElement, Pose, VectorMap, clip_to_patch
from autolabel.fusion import FusionConfig, MapCanvas, drop_uncovered_runs
from autolabel.grid import BOUNDARY, NUM_CLASSES, BevGrid
from autolabel.io.mcap_reader import SceneLogReader
from autolabel.model_input import (
    INPUT_KINDS,
    build_projector,
    choose_input,
    log_sweeps,
    model_input_kind,
    stream_keyframe_inputs,
)

if TYPE_CHECKING:
    from autolabel.model.checkpoint import LoadedModel
    from autolabel.tracing.vectorize import VectorizeOptions

log = logging.getLogger(__name__)
Progress = Callable[[float, str], None]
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


class _Timer:
    """Wall-clock seconds per stage, summed."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    def add(self, stage: str, dt: float) -> None:
        self.seconds[stage] = self.seconds.get(stage, 0.0) + dt

    def wrap(self, stage: str, it: Iterator[Any]) -> Iterator[Any]:
        """Time an iterator's own work (the time spent producing each item)."""
        while True:
            t0 = time.perf_counter()
            try:
                item = next(it)
            except StopIteration:
                self.add(stage, time.perf_counter() - t0)
                return
            self.add(stage, time.perf_counter() - t0)
            yield item


def _oracle_instances(
    gt_map: VectorMap, pose: Pose, grid: BevGrid
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from autolabel.raster import rasterize_instances

    inst = rasterize_instances(clip_to_patch(gt_map, pose, grid), grid)
    return inst.masks, inst.class_ids, np.ones(len(inst.class_ids))


def _vectorize_fused(
    canvas: MapCanvas, cfg: LabelConfig, scene_id: str, options: VectorizeOptions
) -> list[MapElement]:
    """Vectorize the fused instances (map-frame metres): dividers and crossings each on a crop
    around it, all boundary regions together (junction splits and de-duplication look across
    them); then cut boundaries where they run along uncovered cells."""
    from autolabel.tracing.vectorize import vectorize_instances

    fused = canvas.fuse()
    options = replace(options, divider_min_branch_m=canvas.cfg.divider_branch_m)
    groups = [[k] for k, inst in enumerate(fused.instances) if inst.class_id != BOUNDARY]
    boundaries = [k for k, inst in enumerate(fused.instances) if inst.class_id == BOUNDARY]
    if boundaries:
        groups.append(boundaries)
    out: list[MapElement] = []
    for idx in groups:
        masks, grid = fused.stacked(idx)
        els = vectorize_instances(
            masks,
            np.array([fused.instances[k].class_id for k in idx]),
            np.array([fused.instances[k].score for k in idx]),
            grid,
            backend=cfg.backend,
            score_threshold=0.0,
            options=options,
        )
        for el in els:
            for piece in drop_uncovered_runs(
                el, fused.uncovered, fused.grid, margin_px=cfg.fusion.uncovered_margin_px
            ):
                out.append(_with_attrs(piece, frames_seen=str(fused.frames_seen(piece))))
    return [_with_attrs(el, element_id=f"{scene_id}/{i:05d}") for i, el in enumerate(out)]


def _with_attrs(el: MapElement, *, element_id: str | None = None, **attrs: str) -> MapElement:
    return replace(el, element_id=element_id or el.element_id, attrs={**el.attrs, **attrs})


def evaluate_scene(
    scene_map: VectorMap, gt_map: VectorMap, poses: dict[str, Pose], grid: BevGrid
) -> dict[str, Any]:
    """Protocol 2: the fused map against the GT map on ego patches along the trajectory, with
    the per-frame AP code, plus the duplicate rate (fused elements whose nearest GT, within
    1.0 m, was already matched by a higher-scored element)."""
    from autolabel.metrics import chamfer_ap

    pred, gt = scene_patches(scene_map, gt_map, poses, grid)
    result = chamfer_ap(pred, gt, canonical_order=True).to_dict()
    result["duplicate_rate"] = duplicate_rate(pred, gt)
    return result


def scene_patches(
    scene_map: VectorMap, gt_map: VectorMap, poses: dict[str, Pose], grid: BevGrid
) -> tuple[dict[str, list[MapElement]], dict[str, list[MapElement]]]:
    """Protocol 2's frames: the fused map and the GT map cut to each keyframe's ego patch
    (token -> elements), ready for the per-frame AP code (several scenes pool by token)."""
    pred = {t: _patch_elements(scene_map, p, grid) for t, p in poses.items()}
    gt = {t: _patch_elements(gt_map, p, grid) for t, p in poses.items()}
    return pred, gt


def _patch_elements(
    vmap: VectorMap, pose: Pose, grid: BevGrid, *, min_width_m: float = 0.5
) -> list[MapElement]:
    """A map clipped to a patch, without the slivers clipping leaves at the patch edge (a fused
    crossing 10 cm longer than its GT would otherwise score a false positive in the next patch).
    Applied to prediction and GT alike."""
    import shapely

    out = []
    for e in clip_to_patch(vmap, pose, grid):
        if e.is_polygon:
            rect = np.asarray(shapely.minimum_rotated_rectangle(e.geometry()).exterior.coords)
            sides = np.hypot(*np.diff(rect[:3], axis=0).T)
            if sides.min() < min_width_m:
                continue
        out.append(e)
    return out


def duplicate_rate(
    pred: dict[str, list[MapElement]], gt: dict[str, list[MapElement]], *, threshold_m: float = 1.0
) -> float:
    """Share of predictions whose nearest GT (CD <= threshold) a higher-scored one already took."""
    from autolabel.metrics import greedy_tp, nearest_gt, resample_elements

    tokens = {t: i for i, t in enumerate(sorted(set(pred) | set(gt)))}
    dup = total = 0
    for c in range(NUM_CLASSES):
        p_els = [(tokens[t], e) for t, els in pred.items() for e in els if e.class_id == c]
        g_els = [(tokens[t], e) for t, els in gt.items() for e in els if e.class_id == c]
        total += len(p_els)
        if not p_els or not g_els:
            continue
        best, cd = nearest_gt(
            resample_elements([e for _, e in p_els], canonical_order=True),
            np.array([f for f, _ in p_els]),
            resample_elements([e for _, e in g_els], canonical_order=True),
            np.array([f for f, _ in g_els]),
            max_threshold_m=threshold_m,
        )
        scores = np.array([e.score for _, e in p_els])
        tp = greedy_tp(scores, best, cd, threshold_m)
        order = np.argsort(-scores, kind="stable")
        close = (best[order] >= 0) & (cd[order] <= threshold_m)
        dup += int((close & ~tp).sum())
    return dup / total if total else 0.0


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
) -> SceneResult:
    """Label one scene log. With `config.oracle` no model is needed (the log's GT is used).

    Writes into `out_dir` (when given): map.geojson, frames.json, gt_frames.json (logs with
    GT), summary.json and recording.rrd. Raises autolabel.io.errors.SceneLogError subclasses
    for bad logs, ValueError for bad arguments and for a log that lacks what the model's input
    needs (a camera model on a LiDAR-only log). A log without LiDAR (cameras only) is read
    when the input is camera (or for oracle labels).
    """
    t_start = time.perf_counter()
    timer = _Timer()
    grid = config.grid
    log_path = Path(log_path)
    if model is None and not config.oracle:
        raise ValueError("label_scene needs a model unless config.oracle is set")
    model_kind = None
    if not config.oracle:
        assert model is not None
        model_kind = model_input_kind(model.config.in_channels, model.meta)
    from autolabel.tracing.vectorize import options_for_boundary_mode

    # a model trained on polyline boundary masks (the ablation) has its boundaries traced as lines
    vec_options = options_for_boundary_mode(
        None if config.oracle else model.meta.get("boundary_mode")
    )
    with SceneLogReader(log_path, require_lidar=False) as reader:
        kind = choose_input(
            config.input,
            model_kind=model_kind,
            has_lidar=reader.has_lidar,
            has_cameras=bool(reader.image_topics),
            where=str(log_path),
        )
        info = reader.info
        scene_id = scene_id or info.name or log_path.stem
        t0 = time.perf_counter()
        gt_map = reader.gt_map()
        if config.oracle and gt_map is None:
            raise ValueError(f"{log_path}: --oracle needs a log with a ground-truth map")
        key_times = reader.keyframe_times(hz=config.keyframe_hz)
        keyframes = [(t, reader.pose_at(t)) for t in key_times]
        # a LiDAR-only run never touches the camera topics
        projector = None if kind == "lidar" else build_projector(kind, grid, reader.cameras)
        timer.add("decode", time.perf_counter() - t0)
        if not keyframes:
            raise ValueError(
                f"{log_path}: no keyframes (the log has no LiDAR sweeps or images with poses)"
            )
        first_xy = keyframes[0][1].translation[:2]
        canvas = MapCanvas(first_xy, config.fusion)
        rec = None
        files: dict[str, Path] = {}
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
        if config.write_recording and (out_dir is not None or grpc_url is not None):
            from autolabel import rerun_log

            path = out_dir / "recording.rrd" if out_dir is not None else None
            rec = rerun_log.open_recording(scene_id, version, path=path, grpc_url=grpc_url)
            rerun_log.log_trajectory(rec, [p for _, p in keyframes])
            if gt_map is not None:
                rerun_log.log_gt_map(rec, gt_map)
            if path is not None:
                files["recording"] = path

        frames: dict[str, list[MapElement]] = {}
        gt_frames: dict[str, list[MapElement]] | None = {} if gt_map is not None else None
        poses_by_token: dict[str, Pose] = {}
        pending: list[tuple[int, np.ndarray]] = []
        done = 0

        def flush() -> None:
            nonlocal done
            if not pending:
                return
            idx = [i for i, _ in pending]
            bevs = np.stack([b for _, b in pending])
            pending.clear()
            t1 = time.perf_counter()
            if config.oracle:
                assert gt_map is not None
                tiles = [_oracle_instances(gt_map, keyframes[i][1], grid) for i in idx]
            else:
                from autolabel.predict import predict_instances

                assert model is not None
                inst = predict_instances(
                    model.model,
                    bevs,
                    score_threshold=config.score_threshold,
                    batch_size=config.batch_size,
                    flip_tta=config.flip_tta,
                )
                tiles = [(t.masks, t.class_ids, t.scores) for t in inst]
            timer.add(
                "inference" if not config.oracle else "rasterize_gt", time.perf_counter() - t1
            )
            from autolabel.tracing.vectorize import vectorize_instances

            for i, bev, (masks, class_ids, scores) in zip(idx, bevs, tiles, strict=True):
                t_ns, pose = keyframes[i]
                token = str(t_ns)
                t2 = time.perf_counter()
                els = vectorize_instances(
                    masks,
                    class_ids,
                    scores,
                    grid,
                    backend=config.backend,
                    score_threshold=config.score_threshold,
                    options=vec_options,
                )
                timer.add("vectorize", time.perf_counter() - t2)
                frames[token] = els
                poses_by_token[token] = pose
                if gt_frames is not None:
                    assert gt_map is not None
                    gt_frames[token] = list(clip_to_patch(gt_map, pose, grid))
                t3 = time.perf_counter()
                canvas.add_frame(masks, class_ids, scores, pose, grid)
                timer.add("fusion", time.perf_counter() - t3)
                if rec is not None:
                    from autolabel import rerun_log

                    t4 = time.perf_counter()
                    rerun_log.log_keyframe(
                        rec,
                        i,
                        t_ns,
                        pose,
                        grid,
                        bev=bev,
                        masks=masks,
                        class_ids=class_ids,
                        scores=scores,
                        elements=els,
                        points_ego=lidar_tap.take(i) if lidar_tap is not None else None,
                    )
                    timer.add("recording", time.perf_counter() - t4)
                done += 1
                if progress is not None:
                    progress(0.95 * done / len(keyframes), f"keyframe {done}/{len(keyframes)}")

        decode_before_stream = timer.seconds.get("decode", 0.0)  # header, poses, GT
        sweep_iter: Iterator[tuple[int, Pose, np.ndarray]] | None = None
        lidar_tap = None
        if kind != "camera":
            sweep_iter = timer.wrap("decode", log_sweeps(reader))
            if rec is not None:  # the recording shows each keyframe's accumulated LiDAR, thinned
                from autolabel.keyframe_lidar import KeyframeLidarTap

                lidar_tap = KeyframeLidarTap(keyframes, window_s=config.bev.window_s)
                sweep_iter = lidar_tap.wrap(sweep_iter)
        images = timer.wrap("decode", reader.iter_images()) if projector is not None else None
        stream = stream_keyframe_inputs(
            kind,
            keyframes,
            grid=grid,
            sweeps=sweep_iter,
            images=images,
            pose_at=reader.pose_at,
            bev_cfg=config.bev,
            projector=projector,
        )
        for i, _, _, bev in timer.wrap("bev", stream):
            pending.append((i, bev))
            if len(pending) >= config.batch_size:
                flush()
        flush()
        # the BEV stage's wrapped time includes the sweep / image decoding it pulled: count
        # each once
        sweep_decode = timer.seconds.get("decode", 0.0) - decode_before_stream
        timer.seconds["bev"] = timer.seconds.get("bev", 0.0) - sweep_decode

        t5 = time.perf_counter()
        fused = _vectorize_fused(canvas, config, scene_id, vec_options)
        scene_map = VectorMap(tuple(fused), frame="map", origin=info.origin)
        timer.add("fusion", time.perf_counter() - t5)
        if rec is not None:
            from autolabel import rerun_log

            rerun_log.log_scene_map(rec, scene_map)
            rerun_log.close_recording(rec)
            del rec

        model_version = ORACLE_VERSION if config.oracle else (model.version if model else "none")
        summary: dict[str, Any] = {
            "scene_id": scene_id,
            "log": str(log_path),
            "autolabel_version": __version__,
            "model_version": model_version,
            "input": kind,
            "lidar_window_s": config.bev.window_s,
            "lidar_drop_moving": config.bev.drop_moving,
            "keyframes": len(keyframes),
            "duration_s": reader.duration_ns / 1e9,
            "counts": scene_map.counts(),
            "frame_counts": {
                "elements": sum(len(v) for v in frames.values()),
            },
            "nonfinite_points_dropped": reader.nonfinite_dropped,
        }
        if gt_map is not None:
            from autolabel.metrics import chamfer_ap

            t6 = time.perf_counter()
            assert gt_frames is not None
            summary["per_frame"] = chamfer_ap(frames, gt_frames, canonical_order=True).to_dict()
            summary["scene"] = evaluate_scene(scene_map, gt_map, poses_by_token, grid)
            timer.add("evaluate", time.perf_counter() - t6)

    if out_dir is not None:
        t7 = time.perf_counter()
        files.update(
            _write_outputs(
                out_dir, scene_map, frames, gt_frames, scene_id, model_version, config.crs
            )
        )
        timer.add("write", time.perf_counter() - t7)
    summary["timings_s"] = {k: round(v, 4) for k, v in timer.seconds.items()}
    summary["total_s"] = round(time.perf_counter() - t_start, 4)
    if out_dir is not None:
        path = out_dir / "summary.json"
        path.write_text(json.dumps(summary, indent=2))
        files["summary"] = path
    if progress is not None:
        progress(1.0, "done")
    return SceneResult(
        scene_id=scene_id,
        scene_map=scene_map,
        frames=frames,
        gt_frames=gt_frames,
        keyframe_poses=poses_by_token,
        summary=summary,
        files=files,
        model_version=model_version,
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
