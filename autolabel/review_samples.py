"""Reviewed scenes -> training samples, in the cache format of `autolabel datagen`.

A completed review (`schemas.review_export.ReviewExport`, what `GET /scenes/{id}/review-export`
gives) names a stored log and its reviewed map in the map frame. Every keyframe's model input
is built from the log as labeling builds it (`SceneLogReader.keyframe_times` at
`LabelConfig.keyframe_hz`, `model_input.stream_keyframe_inputs` with `LabelConfig`'s grid and
LiDAR window), and its GT masks are Algorithm 1 (`raster.rasterize_instances`) on the reviewed
map clipped to the keyframe's ego patch, as datagen rasterizes a simulated world's map:
accepted, edited and added elements are GT, rejected ones are not.

A reviewed map is not a simulated world's: its curbs are pieces. A reviewer draws a curb up to
where the drive saw it (the edge of the observed area, often a little short of a keyframe's
patch border), and accepted labels leave small gaps between two pieces of one curb. Algorithm 1
splits a patch into road and off-road regions along the curb lines, so one such gap joins the
off-road region to the road and the region is dropped with it: measured on an `unmarked` drive
(experiments/review_samples_vs_datagen.py), the GT cut to the observed area as the simulated
reviewer adds it kept a boundary IoU of 0.68 against datagen's masks of the same keyframes
(31 keyframes; 0.0 on the worst). So before rasterizing, `close_boundary_ends` joins each curb
end that stops within SNAP_M of another curb or of the patch border to it.

A reviewer only vouches for what the drive showed: the cells of a patch that no keyframe of the
drive observed (the BEV inputs' `observed` / `cam_observed` channels, pooled in the map frame)
form the sample's ignore mask, which the losses and the matching leave out
(autolabel/model/criterion.py).

A cache directory holds one shard per scene version (`<scene>-v<n>-c<completion>.npz`),
`channels.json` as datagen writes it, and `scenes.json` (dataset.SCENES_FILE): the scene
versions the samples come from, which `autolabel train` records.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import shapely
import shapely.ops
from pydantic import ValidationError
from shapely.ops import substring

from autolabel.datagen import claim_channels
from autolabel.dataset import SCENES_FILE, TrainSample, save_shard
from autolabel.elements import MapElement, Pose, VectorMap, clip_to_patch
from autolabel.geojson_export import geometry_to_points
from autolabel.grid import BOUNDARY, BevGrid
from autolabel.io.mcap_reader import SceneLogReader
from autolabel.model_input import (
    INPUT_CHANNELS,
    InputKind,
    build_projector,
    choose_input,
    log_sweeps,
    stream_keyframe_inputs,
)
from autolabel.pipeline import LabelConfig
from autolabel.raster import BoundaryMode, rasterize_instances
from schemas.review_export import ReviewExport

OBSERVED_CHANNELS = ("observed", "cam_observed")
# a reviewed curb end this close to another curb or to the patch border is joined to it: 5 BEV
# cells, above the simulated reviewer's 0.5 m cut inside the observed area and the gaps its
# accepted pieces leave (bench/review_loop.py), below a lane (3 m), so no road is closed off
SNAP_M = 1.5


@dataclass(frozen=True, eq=False)
class ReviewedScene:
    """One completed review: where its log is and its GT map (map frame)."""

    scene_version: str  # "scene-<id>:v<version>:c<completion>" (ReviewExport.scene_version)
    log_path: Path
    gt_map: VectorMap  # accepted, edited and added elements
    rejected: int  # how many elements the reviewer rejected (not GT)

    def record(self, samples: int) -> dict[str, Any]:
        """What scenes.json says of it."""
        return {
            "scene_version": self.scene_version,
            "log": str(self.log_path),
            "gt_elements": len(self.gt_map),
            "rejected": self.rejected,
            "samples": samples,
        }


def load_export(path: Path) -> ReviewExport:
    """A review-export file; ValueError naming the file and the problem."""
    try:
        return ReviewExport.model_validate_json(Path(path).read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"review export {path} is not readable: {exc}") from None
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise ValueError(f"review export {path} is not one: {where}: {first['msg']}") from None


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def reviewed_scene(
    export: ReviewExport, *, log_path: Path | None = None, base_dir: Path | None = None
) -> ReviewedScene:
    """The scene of an export. The log is `log_path` when given, else the export's path
    (relative ones against `base_dir`); it must be the reviewed log (same sha256).
    FileNotFoundError for a missing log, ValueError for another log or a bad geometry."""
    path = Path(log_path) if log_path is not None else Path(export.log.path)
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    name = export.scene_version()
    if not path.is_file():
        raise FileNotFoundError(f"{name}: log {path} not found (pass its path with the export)")
    if _sha256(path) != export.log.sha256:
        raise ValueError(
            f"{name}: {path} is not the reviewed log (sha256 differs from {export.log.sha256})"
        )
    elements = []
    for e in export.elements:
        try:
            pts = geometry_to_points(e.geometry, class_id=e.class_id, origin=None, crs="local")
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name}: element {e.id} has a bad geometry: {exc}") from None
        elements.append(MapElement(e.class_id, pts, 1.0, e.element_key))
    return ReviewedScene(
        scene_version=name,
        log_path=path,
        gt_map=VectorMap(tuple(elements), frame="map"),
        rejected=len(export.rejected),
    )


class ObservedArea:
    """The map-frame cells any keyframe of a drive observed, at the BEV grid's resolution.

    Each keyframe marks the cells under its observed BEV cells; the union is closed by one
    cell (a rotated patch's cell centres skip some map cells). `seen_from(pose)` samples it at
    a keyframe's cell centres."""

    def __init__(self, poses: Sequence[Pose], grid: BevGrid) -> None:
        self.grid = grid
        reach = math.hypot(
            max(abs(grid.x_min_m), abs(grid.x_max_m)), max(abs(grid.y_min_m), abs(grid.y_max_m))
        )
        xy = np.array([p.translation[:2] for p in poses], dtype=np.float64).reshape(-1, 2)
        self.origin = xy.min(axis=0) - reach - grid.resolution_m
        size = np.ceil(
            (xy.max(axis=0) + reach + grid.resolution_m - self.origin) / grid.resolution_m
        )
        self.seen = np.zeros(tuple(int(v) + 1 for v in size), dtype=np.uint8)
        rows, cols = np.mgrid[0 : grid.rows, 0 : grid.cols]
        uv = np.stack([cols.ravel() + 0.5, rows.ravel() + 0.5], axis=1)
        self._centres = grid.to_m(uv)  # ego metres of each cell centre, row-major
        self._closed = False

    def _cells(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        idx = np.floor((pose.apply(self._centres) - self.origin) / self.grid.resolution_m)
        ix = np.clip(idx[:, 0].astype(np.int64), 0, self.seen.shape[0] - 1)
        iy = np.clip(idx[:, 1].astype(np.int64), 0, self.seen.shape[1] - 1)
        return ix, iy

    def add(self, pose: Pose, observed: np.ndarray) -> None:
        """Mark a keyframe's observed cells (bool [H, W] on the grid)."""
        ix, iy = self._cells(pose)
        keep = np.asarray(observed, dtype=bool).ravel()
        self.seen[ix[keep], iy[keep]] = 1
        self._closed = False

    def seen_from(self, pose: Pose) -> np.ndarray:
        """bool [H, W]: the keyframe's cells that some keyframe observed."""
        if not self._closed:
            self.seen = cv2.dilate(self.seen, np.ones((3, 3), np.uint8))
            self._closed = True
        ix, iy = self._cells(pose)
        return self.seen[ix, iy].astype(bool).reshape(self.grid.shape)


def close_boundary_ends(gt: VectorMap, grid: BevGrid, *, snap_m: float = SNAP_M) -> VectorMap:
    """An ego-frame map whose boundary lines' dangling ends are joined to what they nearly
    reach: an end off the patch border whose nearest point on another boundary line, on its
    own line (beyond 2 x snap_m along it: a ring left open) or on the patch border lies within
    `snap_m` gets that point appended. Other elements are unchanged."""
    border = shapely.box(*grid.bounds_m).exterior
    out = list(gt)
    lines = {
        i: shapely.LineString(e.points)
        for i, e in enumerate(out)
        if e.class_id == BOUNDARY and not e.is_polygon
    }
    for i, line in lines.items():
        pts = np.asarray(out[i].points, dtype=np.float64)
        ends: list[np.ndarray | None] = []
        for at_start in (True, False):
            end = shapely.Point(pts[0] if at_start else pts[-1])
            if border.distance(end) <= 1e-6:
                ends.append(None)
                continue
            length = line.length
            rest = (
                substring(line, 2 * snap_m, length)
                if at_start
                else substring(line, 0.0, length - 2 * snap_m)
            )
            targets = [border] + [g for j, g in lines.items() if j != i]
            if length > 4 * snap_m and not rest.is_empty:
                targets.append(rest)
            best, best_d = None, snap_m
            for target in targets:
                d = target.distance(end)
                if 1e-9 < d <= best_d:
                    best, best_d = shapely.ops.nearest_points(end, target)[1], d
            ends.append(None if best is None else np.array(best.coords[0][:2]))
        if ends[0] is None and ends[1] is None:
            continue
        if ends[0] is not None:
            pts = np.vstack([ends[0], pts])
        if ends[1] is not None:
            pts = np.vstack([pts, ends[1]])
        out[i] = replace(out[i], points=pts)
    return VectorMap(tuple(out), frame=gt.frame, origin=gt.origin)


def observed_cells(bev: np.ndarray, kind: InputKind) -> np.ndarray:
    """bool [H, W]: the cells a keyframe's input observed (any of its observed channels)."""
    names = INPUT_CHANNELS[kind]
    idx = [names.index(n) for n in OBSERVED_CHANNELS if n in names]
    return (bev[idx] > 0).any(axis=0)


def reviewed_samples(
    scene: ReviewedScene,
    *,
    kind: InputKind = "lidar",
    config: LabelConfig | None = None,
    boundary_mode: str = "polygon",
) -> list[TrainSample]:
    """A TrainSample per keyframe of the scene's log: the input labeling builds, GT masks from
    the reviewed map, and the ignore mask of what no keyframe observed. ValueError for a log
    that lacks what `kind` needs or has no keyframes."""
    config = config or LabelConfig()
    grid = config.grid
    where = f"{scene.scene_version} ({scene.log_path})"
    with SceneLogReader(scene.log_path, require_lidar=False) as reader:
        kind = choose_input(
            kind,
            model_kind=None,
            has_lidar=reader.has_lidar,
            has_cameras=bool(reader.image_topics),
            where=where,
        )
        keyframes = [(t, reader.pose_at(t)) for t in reader.keyframe_times(hz=config.keyframe_hz)]
        if not keyframes:
            raise ValueError(f"{where}: no keyframes (no LiDAR sweeps or images with poses)")
        projector = None if kind == "lidar" else build_projector(kind, grid, reader.cameras)
        stream = stream_keyframe_inputs(
            kind,
            keyframes,
            grid=grid,
            sweeps=log_sweeps(reader) if kind != "camera" else None,
            images=reader.iter_images() if projector is not None else None,
            pose_at=reader.pose_at,
            bev_cfg=config.bev,
            projector=projector,
        )
        inputs = [(t_ns, pose, bev) for _, t_ns, pose, bev in stream]
    area = ObservedArea([pose for _, pose, _ in inputs], grid)
    for _, pose, bev in inputs:
        area.add(pose, observed_cells(bev, kind))
    mode = BoundaryMode(boundary_mode)
    samples = []
    for t_ns, pose, bev in inputs:
        gt = clip_to_patch(scene.gt_map, pose, grid)
        inst = rasterize_instances(close_boundary_ends(gt, grid), grid, boundary_mode=mode)
        samples.append(
            TrainSample(
                token=f"{scene.scene_version}/{t_ns}",
                bev=bev,
                masks=inst.masks,
                class_ids=inst.class_ids,
                elements=tuple(gt),
                ignore=~area.seen_from(pose),
            )
        )
    return samples


def _shard_name(scene_version: str) -> str:
    return scene_version.replace(":", "-") + ".npz"


def build_review_cache(
    scenes: Sequence[ReviewedScene],
    out_dir: Path,
    *,
    kind: InputKind = "lidar",
    config: LabelConfig | None = None,
) -> Path:
    """Write one shard per scene into `out_dir` (a scene whose shard exists is kept: resume),
    with channels.json (ValueError when the directory holds another input) and scenes.json.
    Returns `out_dir`."""
    config = config or LabelConfig()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    claim_channels(out_dir, INPUT_CHANNELS[kind], config.bev)
    names = [s.scene_version for s in scenes]
    if len(set(names)) != len(names):
        raise ValueError(f"a scene version is listed twice: {sorted(names)}")
    # scenes.json must list every shard training will read
    others = sorted(
        p.name for p in out_dir.glob("*.npz") if p.name not in {_shard_name(n) for n in names}
    )
    if others:
        raise ValueError(
            f"{out_dir} holds samples of other scene versions ({', '.join(others)}): "
            "use another directory or list their exports too"
        )
    records = []
    for scene in scenes:
        path = out_dir / _shard_name(scene.scene_version)
        if path.exists():
            with np.load(path, allow_pickle=False) as z:
                n = len(z["tokens"])
        else:
            samples = reviewed_samples(scene, kind=kind, config=config)
            save_shard(path, samples)
            n = len(samples)
        records.append(scene.record(n))
    (out_dir / SCENES_FILE).write_text(json.dumps({"scenes": records}, indent=2) + "\n")
    return out_dir
