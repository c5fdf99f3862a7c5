"""What inference knows about an element, as numbers a calibrator reads (no GT).

Per-frame elements (ego frame, one keyframe): the model's score, the element's length, its
distance from the ego and from the patch edge, near-duplicates and crossings among the frame's
elements of its class, and how well the fused scene map agrees with it (offline labeling sees
every stretch of road from many keyframes: a per-frame line the fused map also holds is likely
real). Fused elements (map frame): the fused score, the keyframes that voted for it, its length,
the share of the keyframes whose patch it crosses that hold a per-frame element of its class on
it, their number, near-duplicates and crossings among the fused elements, and its distance from
the trajectory.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np
import shapely

from autolabel.elements import MapElement, Pose, VectorMap, clip_to_patch
from autolabel.grid import NUM_CLASSES, BevGrid
from autolabel.metrics import resample_elements

# An element is "on" another when its resampled points lie within this of it on average: the
# Chamfer threshold the calibrator's target uses (a GT element within 1.0 m).
AGREE_M = 1.0
# Distances are capped here: farther is "nothing near", whatever the distance.
FAR_M = 3.0
_POINTS = 20  # resampled points per element for the distance features

FRAME_FEATURES: tuple[str, ...] = (
    "score",
    "score_sq",
    "log_length",
    "ego_distance",
    "edge_share",
    "duplicate_distance",
    "crosses_same_class",
    "fused_distance",
    "fused_share",
    "fused_score",
    "fused_log_frames",
    "paint_contrast",
    "paint_seen",
)
FUSED_FEATURES: tuple[str, ...] = (
    "score",
    "score_sq",
    "log_frames",
    "log_length",
    "agreement",
    "log_covering",
    "duplicate_distance",
    "crosses_same_class",
    "trajectory_distance",
    "paint_contrast",
    "paint_seen",
)
# attrs key of a per-frame element's paint contrast (with_paint_contrast)
PAINT = "paint_contrast"
# the contrast is capped here (standard deviations of the band beside the line)
MAX_CONTRAST = 5.0


# The feature sets a class's calibrator chooses from (by leave-one-drive-out log loss on the
# calibration drives): none (the base rate), the score alone, with what fusion says, with the
# paint, with the geometry, everything.
# The choice is per level and class because what carries over between worlds differs: on the
# calibration drives the model's divider scores rank its dividers barely within a drive, its
# curb scores almost perfectly.
FRAME_SUBSETS: dict[str, tuple[str, ...]] = {
    # no feature: the class's share of right elements (where no feature carries over)
    "base rate": (),
    "score": ("score", "score_sq"),
    "score+fused": ("score", "score_sq", "fused_share", "fused_score", "fused_log_frames"),
    "score+fused+paint": (
        "score",
        "score_sq",
        "fused_share",
        "fused_score",
        "fused_log_frames",
        "paint_contrast",
        "paint_seen",
    ),
    "score+fused+geometry": (
        "score",
        "score_sq",
        "fused_share",
        "fused_score",
        "fused_log_frames",
        "log_length",
        "ego_distance",
        "edge_share",
    ),
    "all": FRAME_FEATURES,
}
FUSED_SUBSETS: dict[str, tuple[str, ...]] = {
    "base rate": (),
    "score": ("score", "score_sq"),
    "score+keyframes": ("score", "score_sq", "agreement", "log_frames"),
    "score+keyframes+paint": (
        "score",
        "score_sq",
        "agreement",
        "log_frames",
        "paint_contrast",
        "paint_seen",
    ),
    "score+keyframes+geometry": (
        "score",
        "score_sq",
        "agreement",
        "log_frames",
        "log_length",
        "log_covering",
    ),
    "all": FUSED_FEATURES,
}


def paint_contrast(element: MapElement, bev: np.ndarray, grid: BevGrid) -> float:
    """How much an ego-frame element's paint shows in the keyframe's BEV: the mean intensity
    over the observed cells of its 1-px line less the mean over the observed cells 0.6-1.2 m
    to either side, in units of that band's standard deviation (capped at MAX_CONTRAST); nan
    without LiDAR channels or with too few observed cells. A line the model finds where the
    LiDAR shows no paint was placed from the layout alone (an unpainted road's lane lines)."""
    import cv2

    from autolabel.bev import BEV_CHANNELS
    from autolabel.raster import _line_mask

    if bev.shape[0] < len(BEV_CHANNELS):  # camera-only input: no intensity
        return float("nan")
    line = _line_mask(element.closed_points(), grid, 1, four_connected=False)
    observed = bev[BEV_CHANNELS.index("observed")] > 0.5
    intensity = bev[BEV_CHANNELS.index("intensity_mean")]
    dist = cv2.distanceTransform((~line).astype(np.uint8), cv2.DIST_L2, 3)
    band = (dist >= 2) & (dist <= 4) & observed
    on = line & observed
    if on.sum() < 3 or band.sum() < 3:
        return float("nan")
    sd = float(intensity[band].std())
    value = (float(intensity[on].mean()) - float(intensity[band].mean())) / max(sd, 1e-6)
    return float(np.clip(value, -MAX_CONTRAST, MAX_CONTRAST))


def with_paint_contrast(
    elements: Sequence[MapElement], bev: np.ndarray, grid: BevGrid
) -> list[MapElement]:
    """The keyframe's elements with `attrs[PAINT]` (paint_contrast on the keyframe's BEV)."""
    return [
        replace(e, attrs={**e.attrs, PAINT: f"{paint_contrast(e, bev, grid):.3f}"})
        for e in elements
    ]


def _paint(e: MapElement) -> tuple[float, float]:
    """(contrast or 0, 1 if the element has one): a nan contrast weighs nothing."""
    v = float(e.attrs.get(PAINT, "nan"))
    return (v, 1.0) if np.isfinite(v) else (0.0, 0.0)


def _lines(els: Sequence[MapElement]) -> list[shapely.Geometry]:
    return [shapely.LineString(e.closed_points()) for e in els]


def _mean_distance(points: np.ndarray, geom: shapely.Geometry | None) -> tuple[float, float]:
    """(mean distance of `points` [N, 2] to `geom`, capped at FAR_M; share within AGREE_M)."""
    if geom is None or geom.is_empty:
        return FAR_M, 0.0
    d = shapely.distance(shapely.points(points), geom)
    return float(np.minimum(d, FAR_M).mean()), float((d <= AGREE_M).mean())


def _peers(lines: list[shapely.Geometry], samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per element of one class: the mean distance of its samples to the nearest OTHER element
    (capped: a near-duplicate is close), and whether it crosses another."""
    n = len(lines)
    dup = np.full(n, FAR_M)
    cross = np.zeros(n)
    if n < 2:
        return dup, cross
    tree = shapely.STRtree(lines)
    for i, line in enumerate(lines):
        near = [int(j) for j in tree.query(line.buffer(FAR_M)) if int(j) != i]
        for j in near:
            dup[i] = min(dup[i], _mean_distance(samples[i], lines[j])[0])
            if shapely.crosses(line, lines[j]) or (
                line.is_closed and lines[j].is_closed and shapely.intersects(line, lines[j])
            ):
                cross[i] = 1.0
    return dup, cross


def frame_features(
    elements: Sequence[MapElement],
    pose: Pose,
    grid: BevGrid,
    scene_map: VectorMap,
) -> np.ndarray:
    """float64 [len(elements), len(FRAME_FEATURES)] for one keyframe's ego-frame elements;
    `scene_map` is the fused map (map frame, raw scores, `frames_seen` attrs)."""
    out = np.zeros((len(elements), len(FRAME_FEATURES)))
    if not elements:
        return out
    samples = resample_elements(list(elements), num_points=_POINTS)
    x0, y0, x1, y1 = grid.bounds_m
    fused_by_class = [scene_map.of_class(c) for c in range(NUM_CLASSES)]
    fused_lines = [_lines(f) for f in fused_by_class]
    for c in range(NUM_CLASSES):
        idx = [i for i, e in enumerate(elements) if e.class_id == c]
        if not idx:
            continue
        els = [elements[i] for i in idx]
        dup, cross = _peers(_lines(els), samples[idx])
        tree = shapely.STRtree(fused_lines[c]) if fused_lines[c] else None
        for k, i in enumerate(idx):
            e, pts = elements[i], samples[i]
            edge = np.minimum.reduce(
                [pts[:, 0] - x0, x1 - pts[:, 0], pts[:, 1] - y0, y1 - pts[:, 1]]
            )
            in_map = pose.apply(pts)
            f_dist, f_share, f_score, f_frames = FAR_M, 0.0, 0.0, 0.0
            if tree is not None:
                cand = [int(j) for j in tree.query(shapely.MultiPoint(in_map).buffer(FAR_M))]
                best = -1.0
                for j in cand:
                    dist, share = _mean_distance(in_map, fused_lines[c][j])
                    if share > best or (share == best and dist < f_dist):
                        best, f_dist, f_share = share, dist, share
                        f_score = fused_by_class[c][j].score
                        f_frames = float(fused_by_class[c][j].attrs.get("frames_seen", 0))
            out[i] = (
                e.score,
                e.score**2,
                np.log1p(e.length_m()),
                float(np.hypot(pts[:, 0], pts[:, 1]).min()) / 10.0,
                float((edge <= 1.5).mean()),
                dup[k],
                cross[k],
                f_dist,
                f_share,
                f_score,
                np.log1p(f_frames),
                *_paint(e),
            )
    return out


def fused_features(
    scene_map: VectorMap,
    frames: Mapping[str, Sequence[MapElement]],
    poses: Mapping[str, Pose],
    grid: BevGrid,
) -> np.ndarray:
    """float64 [len(scene_map), len(FUSED_FEATURES)] for the fused map (map frame, raw scores)
    against the keyframes' ego-frame elements (`frames`, `poses` by token)."""
    els = list(scene_map)
    out = np.zeros((len(els), len(FUSED_FEATURES)))
    if not els:
        return out
    samples = resample_elements(els, num_points=_POINTS)
    tokens = sorted(poses)
    # each keyframe's per-frame elements by class, with their lines in the ego frame
    frame_els = {
        t: [[e for e in frames.get(t, ()) if e.class_id == c] for c in range(NUM_CLASSES)]
        for t in tokens
    }
    frame_lines = {t: [_lines(by_c) for by_c in frame_els[t]] for t in tokens}
    ego_xy = np.array([poses[t].translation[:2] for t in tokens])
    reach = float(
        np.hypot(max(abs(grid.x_min_m), grid.x_max_m), max(abs(grid.y_min_m), grid.y_max_m))
    )
    lines = _lines(els)
    dup = np.full(len(els), FAR_M)
    cross = np.zeros(len(els))
    for c in range(NUM_CLASSES):
        idx = [i for i, e in enumerate(els) if e.class_id == c]
        if idx:
            dup[idx], cross[idx] = _peers([lines[i] for i in idx], samples[idx])
    for i, e in enumerate(els):
        # keyframes whose patch the element may cross (its points within the patch's reach)
        d_ego = np.hypot(*(samples[i][None, :, :] - ego_xy[:, None, :]).transpose(2, 0, 1))
        near = np.flatnonzero(d_ego.min(axis=1) <= reach)
        covering = agreeing = 0
        paint, seen = [], 0
        for k in near:
            t = tokens[k]
            pieces = list(clip_to_patch(VectorMap((e,), frame="map"), poses[t], grid))
            if not pieces:
                continue
            covering += 1
            piece_pts = np.concatenate(resample_elements(pieces, num_points=_POINTS))
            lines_c = frame_lines[t][e.class_id]
            if not lines_c:
                continue
            d = [_mean_distance(piece_pts, line)[0] for line in lines_c]
            j = int(np.argmin(d))
            if d[j] <= AGREE_M:
                agreeing += 1
                v, ok = _paint(frame_els[t][e.class_id][j])
                if ok:
                    paint.append(v)
                    seen += 1
        frames_seen = float(e.attrs.get("frames_seen", 0))
        out[i] = (
            e.score,
            e.score**2,
            np.log1p(frames_seen),
            np.log1p(e.length_m()),
            agreeing / covering if covering else 0.0,
            np.log1p(covering),
            dup[i],
            cross[i],
            float(d_ego.min()) / 10.0 if len(d_ego) else FAR_M,
            float(np.mean(paint)) if paint else 0.0,
            1.0 if seen else 0.0,
        )
    return out
