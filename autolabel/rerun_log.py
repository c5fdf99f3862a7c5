"""Review recordings in Rerun: one RecordingStream per scene label version, never the global one.

Entities (a reviewer toggles them in the viewer):
  bev/input                 Image: the keyframe's BEV input (R intensity, G height, B density)
  bev/masks                 SegmentationImage: predicted instances by class (0 = nothing)
  bev/vectors               LineStrips2D over the BEV, by class, labelled "class score"
  world/lidar               Points3D: the keyframe's accumulated LiDAR (downsampled), map frame
  world/ego                 Transform3D of the ego (world/ego/car: a car-sized box);
                            world/trajectory the whole drive
  world/map/<class>         LineStrips3D: the fused scene map, coloured by review state
  world/gt/<class>          LineStrips3D: the GT map, only when the log carries one
  top/...                   the same in 2D, top-down in the map frame (x east, y north: logged
                            as (x, -y), since a 2D view's y runs down): top/lidar (each
                            keyframe's LiDAR, thinned, dark), top/trajectory, top/gt/<class>,
                            top/map/<class>, drawn in that order (draw_order) so the map lies on
                            top; the blueprint opens on it, framed on the scene
Timelines: `frame` (keyframe index) and `sensor_time` (the keyframe's timestamp).

Review states (world/map, top/map): pending keeps the class colour, auto_accepted (the
calibrated confidence reached its class's threshold, autolabel/confidence) is light green,
accepted green, edited pink, added (drawn by a reviewer) cyan, rejected violet, thin and
translucent. Every state's colour is saturated (chroma >= 80), so none reads as the grey LiDAR,
and none is the GT's yellow. Each strip's label reads "<element id> <state> <confidence>" and is
hidden until hovered or selected (show_labels off): at scene scale the labels hid the map.
`relog_review` copies a written recording and re-logs the scene map with the current review
states (same recording id), which is what the server serves after reviews.
"""

from __future__ import annotations

import logging
import os
import socket
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from autolabel.elements import MapElement, Pose, VectorMap
from autolabel.grid import CLASSES, BevGrid

log = logging.getLogger(__name__)

APPLICATION_ID = "autolabel"
CLASS_COLORS: tuple[tuple[int, int, int], ...] = ((255, 120, 0), (30, 110, 255), (230, 30, 60))
REVIEW_COLORS: dict[str, tuple[int, int, int, int]] = {
    "auto_accepted": (150, 255, 150, 255),
    "accepted": (40, 220, 90, 255),
    "edited": (255, 60, 220, 255),
    "added": (0, 230, 230, 255),  # drawn by a reviewer
    "rejected": (120, 40, 200, 150),
}
GT_COLOR = (255, 235, 0, 190)
# the top-down view's layers, bottom to top
_DRAW_LIDAR, _DRAW_TRAJECTORY, _DRAW_GT, _DRAW_MAP = 0.0, 1.0, 2.0, 3.0
# LiDAR points in the top-down view per keyframe: enough to see the road, few enough that the
# recording grows by ~40 kB a keyframe
TOP_MAX_POINTS = 5_000


def recording_id(scene_id: str, version: int | str) -> str:
    return f"{scene_id}:v{version}"


def open_recording(
    scene_id: str,
    version: int | str,
    *,
    path: Path | None = None,
    grpc_url: str | None = None,
    bounds_m: tuple[float, float, float, float] | None = None,
) -> rr.RecordingStream:
    """A recording for one label version, written to `path` and/or streamed to a gRPC hub;
    `bounds_m` (map-frame min_x, min_y, max_x, max_y: `scene_bounds`) frames the top-down view.

    The live stream is best effort: a hub that does not accept a connection is skipped with a
    warning (the file is what the service keeps), and `close_recording` never fails on it.
    """
    return _open(recording_id(scene_id, version), path=path, grpc_url=grpc_url, bounds_m=bounds_m)


def _open(
    rec_id: str,
    *,
    path: Path | None,
    grpc_url: str | None,
    bounds_m: tuple[float, float, float, float] | None = None,
) -> rr.RecordingStream:
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=rec_id)
    sinks: list = []
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(path)))
    if grpc_url is not None:
        if hub_reachable(grpc_url):
            sinks.append(rr.GrpcSink(grpc_url))
        else:
            log.warning(
                "Rerun hub %s is not reachable: recording %s goes to the file only",
                grpc_url,
                rec_id,
            )
    if not sinks:
        if path is None and grpc_url is None:
            raise ValueError("a recording needs a path or a gRPC url")
        # only an unreachable hub was asked for: log into nothing rather than fail the job
        sinks.append(rr.FileSink(os.devnull))
    rec.set_sinks(*sinks)
    rec.send_blueprint(build_blueprint(bounds_m))
    rec.log(
        "/",
        rr.AnnotationContext(
            [rr.AnnotationInfo(id=0, label="background", color=(0, 0, 0, 0))]
            + [
                rr.AnnotationInfo(id=i + 1, label=name, color=CLASS_COLORS[i])
                for i, name in enumerate(CLASSES)
            ]
        ),
        static=True,
    )
    # the ego as a car-sized box (ego frame: x forward), moved by world/ego's per-frame pose
    rec.log(
        "world/ego/car",
        rr.Boxes3D(
            centers=[(1.4, 0.0, 0.75)], half_sizes=[(2.4, 1.0, 0.75)], colors=[(255, 255, 255, 90)]
        ),
        static=True,
    )
    return rec


def hub_reachable(grpc_url: str, *, timeout_s: float = 1.0) -> bool:
    """Whether the gRPC hub of `grpc_url` (rerun+http://host:port/proxy) accepts a TCP connection."""
    parts = urlsplit(grpc_url)
    if not parts.scheme.startswith("rerun") or parts.hostname is None:
        raise ValueError(f"not a Rerun gRPC url (rerun+http://host:port/proxy): {grpc_url!r}")
    try:
        with socket.create_connection((parts.hostname, parts.port or 9876), timeout=timeout_s):
            return True
    except OSError:
        return False


def close_recording(rec: rr.RecordingStream, *, timeout_s: float = 10.0) -> None:
    """Flush every sink. A hub that went away mid-run makes the SDK raise on flush although the
    file sink was written in full; that must not fail a labeling job, so it is only logged."""
    try:
        rec.flush(timeout_sec=timeout_s)
    except RuntimeError as exc:
        log.warning("Rerun live stream not flushed (the .rrd file is complete): %s", exc)


def scene_bounds(
    poses: Sequence[Pose], grid: BevGrid, *, margin_m: float = 5.0
) -> tuple[float, float, float, float] | None:
    """Map-frame (min_x, min_y, max_x, max_y) of what the drive saw: the trajectory grown by
    the patch's half-width (the reach across the road) and a margin."""
    if not poses:
        return None
    xy = np.array([p.translation[:2] for p in poses])
    reach = max(abs(grid.y_min_m), abs(grid.y_max_m)) + margin_m
    lo, hi = xy.min(axis=0) - reach, xy.max(axis=0) + reach
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def _map_bounds(
    vmap: VectorMap, *, margin_m: float = 10.0
) -> tuple[float, float, float, float] | None:
    if not len(vmap):
        return None
    pts = np.concatenate([e.points for e in vmap])
    lo, hi = pts.min(axis=0) - margin_m, pts.max(axis=0) + margin_m
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def _top(xy: np.ndarray) -> np.ndarray:
    """Map-frame (x, y) -> the top-down view's coordinates (x, -y): north up on screen."""
    xy = np.asarray(xy, np.float64)[:, :2]
    return np.column_stack([xy[:, 0], -xy[:, 1]])


def build_blueprint(bounds_m: tuple[float, float, float, float] | None = None) -> rrb.Blueprint:
    """The top-down map (framed on `bounds_m`, map metres) as the main view, the keyframe's BEV
    and the 3D scene beside it."""
    top = {}
    if bounds_m is not None:
        x0, y0, x1, y1 = bounds_m
        top["visual_bounds"] = rrb.VisualBounds2D(x_range=[x0, x1], y_range=[-y1, -y0])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="top", name="Map (top-down, map frame)", **top),
            rrb.Vertical(
                rrb.Spatial2DView(origin="bev", name="BEV (per keyframe)"),
                rrb.Spatial3DView(origin="world", name="Scene (3D)"),
            ),
            column_shares=[2, 1],
        ),
        rrb.TimePanel(state="expanded", timeline="frame"),
        collapse_panels=False,
    )


def bev_image(bev: np.ndarray) -> np.ndarray:
    """BEV [C, H, W] -> uint8 RGB [H, W, 3] for a human: intensity, height, density (camera-only
    input: grey)."""
    from autolabel.bev import BEV_CHANNELS  # lazily: the server re-logs maps without numba

    if bev.shape[0] < len(BEV_CHANNELS):
        # camera-only input (autolabel.camera_bev.CAMERA_BEV_CHANNELS): the ground's brightness
        from autolabel.camera_bev import CAMERA_BEV_CHANNELS

        grey = bev[CAMERA_BEV_CHANNELS.index("cam_grey_mean")]
        return (np.stack([grey] * 3, axis=-1).clip(0, 1) * 255).astype(np.uint8)
    ch = {name: i for i, name in enumerate(BEV_CHANNELS)}  # fused input: LiDAR channels first
    r = bev[ch["intensity_max"]]
    g = np.clip(bev[ch["height_max"]] / 2.0 + 0.25, 0.0, 1.0) * bev[ch["observed"]]
    b = bev[ch["density"]]
    return (np.stack([r, g, b], axis=-1).clip(0, 1) * 255).astype(np.uint8)


def segmentation(
    masks: np.ndarray, class_ids: np.ndarray, scores: np.ndarray, shape: tuple[int, int]
) -> np.ndarray:
    """Instance masks [K, H, W] -> uint8 [H, W] of class id + 1, the best-scoring instance on top."""
    seg = np.zeros(shape, np.uint8)
    for k in np.argsort(scores):  # ascending, so higher scores overwrite
        seg[masks[k]] = class_ids[k] + 1
    return seg


def _set_frame(rec: rr.RecordingStream, index: int, timestamp_ns: int) -> None:
    rec.set_time("frame", sequence=index)
    rec.set_time("sensor_time", timestamp=np.datetime64(int(timestamp_ns), "ns"))


def log_keyframe(
    rec: rr.RecordingStream,
    index: int,
    timestamp_ns: int,
    ego_pose: Pose,
    grid: BevGrid,
    *,
    bev: np.ndarray,
    masks: np.ndarray,
    class_ids: np.ndarray,
    scores: np.ndarray,
    elements: Sequence[MapElement],
    points_ego: np.ndarray | None = None,
    max_points: int = 20_000,
) -> None:
    """One keyframe: BEV input, predicted masks, per-frame vectors (ego frame), LiDAR, ego pose."""
    _set_frame(rec, index, timestamp_ns)
    rec.log("bev/input", rr.Image(bev_image(bev)))
    rec.log(
        "bev/masks",
        rr.SegmentationImage(segmentation(masks, class_ids, scores, grid.shape), opacity=0.5),
    )
    if elements:
        rec.log(
            "bev/vectors",
            rr.LineStrips2D(
                [grid.to_px(e.closed_points()) for e in elements],
                class_ids=[e.class_id + 1 for e in elements],
                labels=[f"{e.class_name} {e.score:.2f}" for e in elements],
                show_labels=False,  # on hover / selection: at 30 per frame they hid the BEV
                # confidence shown twice: a confident vector is wider and more opaque
                colors=[confidence_color(e.class_id, e.score) for e in elements],
                radii=[0.3 + 0.7 * float(e.score) for e in elements],
            ),
        )
    else:
        rec.log("bev/vectors", rr.Clear(recursive=False))
    rec.log(
        "world/ego",
        rr.Transform3D(translation=ego_pose.translation, mat3x3=ego_pose.rotation),
    )
    if points_ego is not None and len(points_ego):
        step = -(-len(points_ego) // max_points)  # ceil: at most max_points
        pts = ego_pose.apply(np.asarray(points_ego[::step, :3], np.float64))
        inten = np.clip(points_ego[::step, 3] / 64.0, 0, 1)
        colors = (np.stack([inten, inten, inten], 1) * 200 + 55).astype(np.uint8)
        rec.log("world/lidar", rr.Points3D(pts, colors=colors, radii=_ui(1.0)))
        # the top-down view: dark grey, so that every review colour stands out on it
        k = -(-len(pts) // TOP_MAX_POINTS)
        dark = (np.stack([inten[::k]] * 3, 1) * 90 + 40).astype(np.uint8)
        rec.log(
            "top/lidar",
            rr.Points2D(_top(pts[::k]), colors=dark, radii=_ui(1.0), draw_order=_DRAW_LIDAR),
        )


def confidence_color(class_id: int, score: float) -> tuple[int, int, int, int]:
    """The class colour with alpha rising from 80 (score 0) to 255 (score 1)."""
    alpha = int(round(80 + 175 * float(np.clip(score, 0.0, 1.0))))
    return (*CLASS_COLORS[class_id], alpha)


def log_trajectory(rec: rr.RecordingStream, poses: Sequence[Pose]) -> None:
    if len(poses) >= 2:
        xyz = np.array([p.translation for p in poses])
        rec.log(
            "world/trajectory",
            rr.LineStrips3D([xyz], colors=[(255, 255, 255)], radii=_ui(1.5)),
            static=True,
        )
        rec.log(
            "top/trajectory",
            rr.LineStrips2D(
                [_top(xyz)],
                colors=[(255, 255, 255, 120)],
                radii=_ui(1.0),
                draw_order=_DRAW_TRAJECTORY,
            ),
            static=True,
        )


def _ui(points: float) -> float:
    """A radius in UI points: 3D lines and points keep their on-screen width at any zoom, so a
    reviewer sees a 100 m scene map and its review colours without zooming in."""
    return -abs(float(points))  # rerun: a negative radius is in UI points (Radius.ui_points)


def _strips_3d(elements: Sequence[MapElement], z_m: float) -> list[np.ndarray]:
    return [
        np.column_stack([e.closed_points(), np.full(len(e.closed_points()), z_m)]) for e in elements
    ]


def review_color(class_id: int, state: str) -> tuple[int, int, int, int]:
    """The colour of an element in a review state (pending: its class colour)."""
    return REVIEW_COLORS.get(state, (*CLASS_COLORS[class_id], 255))


def log_scene_map(
    rec: rr.RecordingStream,
    scene_map: VectorMap,
    review_states: Mapping[str, str] | None = None,
    *,
    z_m: float = 0.2,
) -> None:
    """The fused map, one entity per class, in 3D (lifted `z_m` over the ground, so the LiDAR
    does not hide it) and top-down; colour says the review state: `review_states` (element id
    -> state), else the element's own `attrs["review_state"]` (the pipeline's auto-accepts),
    else pending. Labels carry the confidence (the element's score) and are hidden by default."""
    states = review_states or {}
    for c, name in enumerate(CLASSES):
        els = scene_map.of_class(c)
        if not els:
            rec.log(f"world/map/{name}", rr.Clear(recursive=False), static=True)
            rec.log(f"top/map/{name}", rr.Clear(recursive=False), static=True)
            continue
        st = [states.get(e.element_id or "", e.attrs.get("review_state", "pending")) for e in els]
        colors = [review_color(c, s) for s in st]
        labels = [f"{e.element_id} {s} {e.score:.2f}" for e, s in zip(els, st, strict=True)]
        thin = [s == "rejected" for s in st]
        rec.log(
            f"world/map/{name}",
            rr.LineStrips3D(
                _strips_3d(els, z_m),
                colors=colors,
                labels=labels,
                show_labels=False,
                radii=[_ui(1.5) if t else _ui(3.0) for t in thin],
                class_ids=[c + 1] * len(els),
            ),
            static=True,
        )
        rec.log(
            f"top/map/{name}",
            rr.LineStrips2D(
                [_top(e.closed_points()) for e in els],
                colors=colors,
                labels=labels,
                show_labels=False,
                radii=[_ui(1.5) if t else _ui(3.0) for t in thin],
                class_ids=[c + 1] * len(els),
                draw_order=_DRAW_MAP,
            ),
            static=True,
        )


def log_gt_map(rec: rr.RecordingStream, gt: VectorMap, *, z_m: float = 0.1) -> None:
    """The GT map in 3D and top-down, thin and yellow (a colour no review state has)."""
    for c, name in enumerate(CLASSES):
        els = gt.of_class(c)
        if els:
            rec.log(
                f"world/gt/{name}",
                rr.LineStrips3D(_strips_3d(els, z_m), colors=[GT_COLOR] * len(els), radii=_ui(1.5)),
                static=True,
            )
            rec.log(
                f"top/gt/{name}",
                rr.LineStrips2D(
                    [_top(e.closed_points()) for e in els],
                    colors=[GT_COLOR] * len(els),
                    radii=_ui(1.0),
                    draw_order=_DRAW_GT,
                ),
                static=True,
            )


def relog_review(
    src: Path,
    dst: Path,
    scene_map: VectorMap,
    review_states: Mapping[str, str],
) -> Path:
    """Copy the recording at `src` to `dst` (same application and recording id, so a viewer
    treats it as the same recording) and re-log the scene map with `review_states`
    (element id -> pending/auto_accepted/accepted/rejected/edited). `scene_map` carries the reviewed
    geometry (an edit's points). The re-logged static map is newer, so it is what is shown.
    Written to a temporary name and renamed, so a reader never sees half a file."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(src))
    entries = reader.recordings()
    if len(entries) != 1:
        raise ValueError(f"{src}: expected one recording, found {len(entries)}")
    entry = entries[0]
    tmp = dst.with_name(f".{dst.name}.{uuid.uuid4().hex}.tmp")  # concurrent requests
    dst.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(entry.application_id, recording_id=entry.recording_id)
    rec.save(str(tmp))
    rec.send_chunks(reader.stream().to_chunks())
    # after the data: its `frame` timeline then exists
    rec.send_blueprint(build_blueprint(_map_bounds(scene_map)))
    log_scene_map(rec, scene_map, review_states)
    close_recording(rec)
    del rec
    os.replace(tmp, dst)
    return dst
