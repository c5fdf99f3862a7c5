"""What inference knows about an element, as numbers a calibrator reads (no GT).

Per-frame elements (ego frame, one keyframe): the model's score, the element's length, its
distance from the ego and from the patch edge, near-duplicates and crossings among the frame's
elements of its class, how well the fused scene map agrees with it (offline labeling sees
every stretch of road from many keyframes: a per-frame line the fused map also holds is likely
real), what its query knows besides the score (class and mask probability, mask area, the
pieces its mask was traced into), what the keyframe's BEV says (paint contrast and support,
the height step across it) and its layout (a higher-scored element of its class on it,
straightness, the nearest curb's distance and direction, the lane spacing). Fused elements
(map frame): the fused score, the keyframes that voted for it, its length, the share of the
keyframes whose patch it crosses that hold a per-frame element of its class on it, their
number and what those elements say (scores, query, BEV), near-duplicates and crossings among
the fused elements, its layout, and its distance from the trajectory.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np
import shapely

from autolabel.elements import MapElement, Pose, VectorMap, clip_to_patch
from autolabel.grid import BOUNDARY, NUM_CLASSES, BevGrid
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
    # what the query knows besides its score (autolabel.predict.TileInstances.query_attrs)
    "class_prob",
    "mask_prob",
    "log_mask_area",
    "log_pieces",
    "query_seen",
    # what the keyframe's BEV says (with_bev_evidence)
    "paint_support",
    "height_step",
    "height_seen",
    # geometry among the frame's elements
    "dominated_distance",
    "straightness",
    "boundary_distance",
    "boundary_parallel",
    "neighbour_distance",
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
    # the per-frame elements holding it (those of `agreement`): their raw scores' mean and
    # spread, mean class and mask probability, paint support and height step
    "frame_score_mean",
    "frame_score_spread",
    "frame_class_prob",
    "frame_mask_prob",
    "frame_paint_support",
    "frame_height_step",
    # geometry among the fused elements
    "dominated_distance",
    "straightness",
    "boundary_distance",
    "boundary_parallel",
    "neighbour_distance",
)
# attrs keys of what a keyframe's BEV says of a per-frame element (with_bev_evidence)
PAINT, PAINT_SUPPORT, HEIGHT_STEP = "paint_contrast", "paint_support", "height_step"
# the contrast is capped here (standard deviations of the band beside the line)
MAX_CONTRAST = 5.0
# boundary_distance and neighbour_distance are capped here: a lane (3-3.7 m) and a half
# beside it is "nothing near"
NEAR_M = 6.0


# The feature sets a class's calibrator chooses from (by leave-one-drive-out log loss on the
# calibration drives): none (the base rate), the score alone, with what fusion says, with the
# paint, with the geometry, with what the query and the BEV say, everything.
# The choice is per level and class because what carries over between worlds differs: on the
# calibration drives the model's divider scores rank its dividers barely within a drive, its
# curb scores almost perfectly.
_FRAME_FUSED = ("score", "score_sq", "fused_share", "fused_score", "fused_log_frames")
_QUERY = ("class_prob", "mask_prob", "log_mask_area", "log_pieces", "query_seen")
_EVIDENCE = ("paint_contrast", "paint_seen", "paint_support", "height_step", "height_seen")
_LAYOUT = (
    "dominated_distance",
    "straightness",
    "boundary_distance",
    "boundary_parallel",
    "neighbour_distance",
)
FRAME_SUBSETS: dict[str, tuple[str, ...]] = {
    # no feature: the class's share of right elements (where no feature carries over)
    "base rate": (),
    "score": ("score", "score_sq"),
    "score+fused": _FRAME_FUSED,
    "score+fused+paint": (*_FRAME_FUSED, "paint_contrast", "paint_seen"),
    "score+fused+geometry": (*_FRAME_FUSED, "log_length", "ego_distance", "edge_share"),
    "score+fused+query": (*_FRAME_FUSED, *_QUERY),
    "score+fused+dominated": (*_FRAME_FUSED, "dominated_distance"),
    "score+fused+query+dominated": (*_FRAME_FUSED, *_QUERY, "dominated_distance"),
    "score+fused+query+evidence": (*_FRAME_FUSED, *_QUERY, *_EVIDENCE),
    "score+fused+query+layout": (*_FRAME_FUSED, *_QUERY, *_LAYOUT),
    "score+fused+query+evidence+layout": (*_FRAME_FUSED, *_QUERY, *_EVIDENCE, *_LAYOUT),
    "all": FRAME_FEATURES,
}
# Features a class's model never reads, whatever the subset: a curb is a height step, not
# paint. On the calibration worlds a curb's line shows the paint of the edge line beside it, so
# the paint features rank their curbs; on the AV2 drive 3bffdcff the model traced a painted line
# 1.1-1.8 m from the curb as one (paint contrast 3.5, height step 0.12 m against 0.26 m for its
# right curbs), and the fused calibrator that read paint accepted it at 1.0 (94 % precise).
_PAINT = ("paint_contrast", "paint_seen", "paint_support", "frame_paint_support")
EXCLUDED: dict[str, tuple[str, ...]] = {"boundary": _PAINT}
_KEYFRAMES = ("score", "score_sq", "agreement", "log_frames")
_HOLDING = ("frame_score_mean", "frame_score_spread", "frame_class_prob", "frame_mask_prob")
FUSED_SUBSETS: dict[str, tuple[str, ...]] = {
    "base rate": (),
    "score": ("score", "score_sq"),
    "score+keyframes": _KEYFRAMES,
    "score+keyframes+paint": (*_KEYFRAMES, "paint_contrast", "paint_seen"),
    "score+keyframes+geometry": (*_KEYFRAMES, "log_length", "log_covering"),
    "score+keyframes+holding": (*_KEYFRAMES, *_HOLDING),
    "score+keyframes+dominated": (*_KEYFRAMES, "dominated_distance"),
    "score+keyframes+holding+dominated": (*_KEYFRAMES, *_HOLDING, "dominated_distance"),
    "score+keyframes+holding+evidence": (
        *_KEYFRAMES,
        *_HOLDING,
        "paint_contrast",
        "paint_seen",
        "frame_paint_support",
        "frame_height_step",
    ),
    "score+keyframes+holding+layout": (*_KEYFRAMES, *_HOLDING, *_LAYOUT),
    "all": FUSED_FEATURES,
}


def paint_contrast(element: MapElement, bev: np.ndarray, grid: BevGrid) -> float:
    """How much an ego-frame element's paint shows in the keyframe's BEV: the mean intensity
    over the observed cells of its 1-px line less the mean over the observed cells 0.6-1.2 m
    to either side, in units of that band's standard deviation (capped at MAX_CONTRAST); nan
    without LiDAR channels or with too few observed cells. A line the model finds where the
    LiDAR shows no paint was placed from the layout alone (an unpainted road's lane lines)."""
    return _paint_on_line(element, bev, grid)[0]


def paint_support(element: MapElement, bev: np.ndarray, grid: BevGrid) -> float:
    """The share of the observed cells of an element's 1-px line brighter than the band
    0.6-1.2 m beside it by at least one of the band's standard deviations: how much of its
    length the paint holds (a mean contrast is carried by a few bright cells as well); nan as
    paint_contrast."""
    return _paint_on_line(element, bev, grid)[1]


def _paint_on_line(element: MapElement, bev: np.ndarray, grid: BevGrid) -> tuple[float, float]:
    """(paint_contrast, paint_support) from one rasterisation of the line."""
    import cv2

    from autolabel.bev import BEV_CHANNELS
    from autolabel.raster import _line_mask

    if bev.shape[0] < len(BEV_CHANNELS):  # camera-only input: no intensity
        return float("nan"), float("nan")
    line = _line_mask(element.closed_points(), grid, 1, four_connected=False)
    observed = bev[BEV_CHANNELS.index("observed")] > 0.5
    intensity = bev[BEV_CHANNELS.index("intensity_mean")]
    dist = cv2.distanceTransform((~line).astype(np.uint8), cv2.DIST_L2, 3)
    band = (dist >= 2) & (dist <= 4) & observed
    on = line & observed
    if on.sum() < 3 or band.sum() < 3:
        return float("nan"), float("nan")
    sd = max(float(intensity[band].std()), 1e-6)
    base = float(intensity[band].mean())
    value = (float(intensity[on].mean()) - base) / sd
    support = float((intensity[on] >= base + sd).mean())
    return float(np.clip(value, -MAX_CONTRAST, MAX_CONTRAST)), support


# height_step: the bands either side of a line where the ground height is read, metres from it
STEP_BAND_M = (0.6, 0.9, 1.2)
STEP_SPACING_M = 0.5  # along the line
MAX_STEP_M = 0.5  # the step is capped here (a curb is 0.1-0.2 m)


def height_step(element: MapElement, bev: np.ndarray, grid: BevGrid) -> float:
    """The ground-height step across an ego-frame polyline in the keyframe's BEV, metres: at
    points every STEP_SPACING_M along it, the mean cell height (`height_mean`, observed cells)
    at STEP_BAND_M to its left less that to its right; the absolute median over the points
    that see both sides, capped at MAX_STEP_M. A curb is a step, a painted line is flat. nan for
    polygons, camera input or fewer than 3 points seeing both sides."""
    from autolabel.bev import BEV_CHANNELS, HEIGHT_SCALE_M
    from autolabel.maps.geometry import polyline_length_m

    if element.is_polygon or bev.shape[0] < len(BEV_CHANNELS):
        return float("nan")
    pts = np.asarray(element.points, np.float64)
    seg = np.diff(pts, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.r_[0.0, np.cumsum(seg_len)]
    total = polyline_length_m(pts)
    if total <= 0:
        return float("nan")
    at = np.arange(STEP_SPACING_M / 2, total, STEP_SPACING_M)
    k = np.clip(np.searchsorted(cum, at, side="right") - 1, 0, len(seg) - 1)
    frac = (at - cum[k]) / np.maximum(seg_len[k], 1e-9)
    where = pts[k] + seg[k] * frac[:, None]
    tangent = seg[k] / np.maximum(seg_len[k], 1e-9)[:, None]
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])  # to the left
    height = bev[BEV_CHANNELS.index("height_mean")]
    observed = bev[BEV_CHANNELS.index("observed")] > 0.5

    def side(sign: float) -> np.ndarray:
        vals = np.full((len(where), len(STEP_BAND_M)), np.nan)
        for b, off in enumerate(STEP_BAND_M):
            rows, cols, inside = grid.cell_of(where + sign * off * normal)
            ok = inside.copy()
            ok[inside] = observed[rows[inside], cols[inside]]
            vals[ok, b] = height[rows[ok], cols[ok]]
        with np.errstate(invalid="ignore"):
            return np.nanmean(vals, axis=1) if vals.size else np.zeros(0)

    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-nan rows: a side not seen
        step = side(1.0) - side(-1.0)
    step = step[np.isfinite(step)]
    if len(step) < 3:
        return float("nan")
    return float(min(abs(float(np.median(step))) * HEIGHT_SCALE_M, MAX_STEP_M))


def with_bev_evidence(
    elements: Sequence[MapElement], bev: np.ndarray, grid: BevGrid
) -> list[MapElement]:
    """The keyframe's elements with what the keyframe's BEV says of them, as attrs: PAINT
    (paint_contrast), PAINT_SUPPORT (paint_support), HEIGHT_STEP (height_step)."""
    out = []
    for e in elements:
        contrast, support = _paint_on_line(e, bev, grid)
        step = height_step(e, bev, grid)
        attrs = {
            PAINT: f"{contrast:.3f}",
            PAINT_SUPPORT: f"{support:.3f}",
            HEIGHT_STEP: f"{step:.4f}",
        }
        out.append(replace(e, attrs={**e.attrs, **attrs}))
    return out


def _paint(e: MapElement) -> tuple[float, float]:
    """(contrast or 0, 1 if the element has one): a nan contrast weighs nothing."""
    v = float(e.attrs.get(PAINT, "nan"))
    return (v, 1.0) if np.isfinite(v) else (0.0, 0.0)


def _attr(e: MapElement, key: str) -> float:
    """A float attr of an element; nan when absent or not finite."""
    v = float(e.attrs.get(key, "nan"))
    return v if np.isfinite(v) else float("nan")


def _query(e: MapElement) -> tuple[float, float, float, float, float]:
    """(class prob, mask prob, log mask area, log pieces, 1) from the query attrs; zeros when
    the element has none (oracle labels, an element of the fused canvas)."""
    from autolabel.tracing.vectorize import CLASS_PROB, MASK_AREA, MASK_PROB, PIECES

    c, m = _attr(e, CLASS_PROB), _attr(e, MASK_PROB)
    if not (np.isfinite(c) and np.isfinite(m)):
        return 0.0, 0.0, 0.0, 0.0, 0.0
    area, pieces = _attr(e, MASK_AREA), _attr(e, PIECES)
    return (
        c,
        m,
        float(np.log1p(area)) if np.isfinite(area) else 0.0,
        float(np.log(pieces)) if np.isfinite(pieces) and pieces >= 1 else 0.0,
        1.0,
    )


def _evidence(e: MapElement) -> tuple[float, float, float]:
    """(paint support or 0, height step or 0, 1 if the step was seen)."""
    support, step = _attr(e, PAINT_SUPPORT), _attr(e, HEIGHT_STEP)
    return (
        support if np.isfinite(support) else 0.0,
        step if np.isfinite(step) else 0.0,
        1.0 if np.isfinite(step) else 0.0,
    )


def straightness(e: MapElement) -> float:
    """A polyline's end-to-end distance over its length (1 straight, near 0 a hook or a loop);
    a polygon's area over that of its minimum rotated rectangle (1 a rectangle, as a painted
    crossing is)."""
    if e.is_polygon:
        poly = shapely.Polygon(e.points)
        rect = poly.minimum_rotated_rectangle
        return float(poly.area / rect.area) if rect.area > 0 else 0.0
    length = e.length_m()
    chord = float(np.hypot(*(e.points[-1] - e.points[0])))
    return chord / length if length > 0 else 0.0


def _lines(els: Sequence[MapElement]) -> list[shapely.Geometry]:
    return [shapely.LineString(e.closed_points()) for e in els]


def _mean_distance(points: np.ndarray, geom: shapely.Geometry | None) -> tuple[float, float]:
    """(mean distance of `points` [N, 2] to `geom`, capped at FAR_M; share within AGREE_M)."""
    if geom is None or geom.is_empty:
        return FAR_M, 0.0
    d = shapely.distance(shapely.points(points), geom)
    return float(np.minimum(d, FAR_M).mean()), float((d <= AGREE_M).mean())


def _capped_mean_distance(points: np.ndarray, geom: shapely.Geometry, cap: float) -> float:
    return float(np.minimum(shapely.distance(shapely.points(points), geom), cap).mean())


def _peers(
    lines: list[shapely.Geometry], samples: np.ndarray, scores: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per element of one class: the mean distance of its samples to the nearest OTHER element
    (capped at FAR_M: a near-duplicate is close), whether it crosses another, the mean distance
    to the nearest element of a higher score (capped at FAR_M: the matching gives a GT element
    to the higher-scored of two duplicates, the other is wrong) and to the nearest other element
    capped at NEAR_M (the lane spacing around it)."""
    n = len(lines)
    dup = np.full(n, FAR_M)
    cross = np.zeros(n)
    dominated = np.full(n, FAR_M)
    neighbour = np.full(n, NEAR_M)
    if n < 2:
        return dup, cross, dominated, neighbour
    tree = shapely.STRtree(lines)
    for i, line in enumerate(lines):
        near = [
            int(j) for j in tree.query(line, predicate="dwithin", distance=NEAR_M) if int(j) != i
        ]
        for j in near:
            far = _capped_mean_distance(samples[i], lines[j], NEAR_M)
            neighbour[i] = min(neighbour[i], far)
            d = min(far, FAR_M)
            dup[i] = min(dup[i], d)
            if scores[j] > scores[i]:
                dominated[i] = min(dominated[i], d)
            if shapely.crosses(line, lines[j]) or (
                line.is_closed and lines[j].is_closed and shapely.intersects(line, lines[j])
            ):
                cross[i] = 1.0
    return dup, cross, dominated, neighbour


def _to_boundaries(
    samples: np.ndarray,
    boundaries: list[shapely.Geometry],
    tree: shapely.STRtree | None,
    own: int = -1,
) -> tuple[float, float]:
    """(mean distance of an element's samples [P, 2] to the nearest boundary line, capped at
    NEAR_M; the mean |cos| of the angle between the element's direction and that boundary's at
    the samples (1 parallel; 0 with no boundary near)). `own`: the element's own index in
    `boundaries` (a boundary), never its nearest."""
    if tree is None or not boundaries:
        return NEAR_M, 0.0
    near = tree.query(shapely.MultiPoint(samples), predicate="dwithin", distance=NEAR_M)
    cand = [int(j) for j in near if int(j) != own]
    if not cand:
        return NEAR_M, 0.0
    dists = [_capped_mean_distance(samples, boundaries[j], NEAR_M) for j in cand]
    k = int(np.argmin(dists))
    if dists[k] >= NEAR_M:
        return NEAR_M, 0.0
    b = boundaries[cand[k]]
    mine = np.gradient(samples, axis=0)
    at = shapely.line_locate_point(b, shapely.points(samples))
    ahead = shapely.get_coordinates(shapely.line_interpolate_point(b, at + 0.5))
    behind = shapely.get_coordinates(shapely.line_interpolate_point(b, at - 0.5))
    theirs = ahead - behind
    norm = np.hypot(*mine.T) * np.hypot(*theirs.T)
    ok = norm > 1e-9
    cos = np.abs((mine * theirs).sum(axis=1)[ok] / norm[ok])
    return dists[k], float(cos.mean()) if len(cos) else 0.0


def _layout(
    els: Sequence[MapElement], samples: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per element (any class): duplicate distance, crosses, dominated distance, neighbour
    distance (within its class, _peers), straightness, boundary distance and parallel
    (_to_boundaries, against the other boundaries)."""
    n = len(els)
    dup, cross = np.full(n, FAR_M), np.zeros(n)
    dominated, neighbour = np.full(n, FAR_M), np.full(n, NEAR_M)
    lines = _lines(els)
    scores = np.array([e.score for e in els], np.float64)
    for c in range(NUM_CLASSES):
        idx = [i for i, e in enumerate(els) if e.class_id == c]
        if idx:
            dup[idx], cross[idx], dominated[idx], neighbour[idx] = _peers(
                [lines[i] for i in idx], samples[idx], scores[idx]
            )
    b_idx = [i for i, e in enumerate(els) if e.class_id == BOUNDARY]
    geoms = [lines[j] for j in b_idx]
    tree = shapely.STRtree(geoms) if geoms else None
    b_dist, b_par = np.full(n, NEAR_M), np.zeros(n)
    for i in range(n):
        own = b_idx.index(i) if els[i].class_id == BOUNDARY else -1
        b_dist[i], b_par[i] = _to_boundaries(samples[i], geoms, tree, own)
    straight = np.array([straightness(e) for e in els])
    return dup, cross, dominated, neighbour, straight, b_dist, b_par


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
    dup, cross, dominated, neighbour, straight, b_dist, b_par = _layout(elements, samples)
    for c in range(NUM_CLASSES):
        idx = [i for i, e in enumerate(elements) if e.class_id == c]
        if not idx:
            continue
        tree = shapely.STRtree(fused_lines[c]) if fused_lines[c] else None
        for i in idx:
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
                dup[i],
                cross[i],
                f_dist,
                f_share,
                f_score,
                np.log1p(f_frames),
                *_paint(e),
                *_query(e),
                *_evidence(e),
                dominated[i],
                straight[i],
                b_dist[i],
                b_par[i],
                neighbour[i],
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
    dup, cross, dominated, neighbour, straight, b_dist, b_par = _layout(els, samples)
    for i, e in enumerate(els):
        # keyframes whose patch the element may cross (its points within the patch's reach)
        d_ego = np.hypot(*(samples[i][None, :, :] - ego_xy[:, None, :]).transpose(2, 0, 1))
        near = np.flatnonzero(d_ego.min(axis=1) <= reach)
        covering = 0
        holding: list[MapElement] = []  # the per-frame element on it in each keyframe holding it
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
                holding.append(frame_els[t][e.class_id][j])
        paint = [v for v, ok in map(_paint, holding) if ok]
        query = np.array([_query(h) for h in holding]).reshape(-1, 5)
        query = query[query[:, 4] > 0]
        support = [v for h in holding if np.isfinite(v := _attr(h, PAINT_SUPPORT))]
        steps = [v for h in holding if np.isfinite(v := _attr(h, HEIGHT_STEP))]
        raw = np.array([h.score for h in holding])
        frames_seen = float(e.attrs.get("frames_seen", 0))
        out[i] = (
            e.score,
            e.score**2,
            np.log1p(frames_seen),
            np.log1p(e.length_m()),
            len(holding) / covering if covering else 0.0,
            np.log1p(covering),
            dup[i],
            cross[i],
            float(d_ego.min()) / 10.0 if len(d_ego) else FAR_M,
            float(np.mean(paint)) if paint else 0.0,
            1.0 if paint else 0.0,
            float(raw.mean()) if len(raw) else 0.0,
            float(raw.std()) if len(raw) else 0.0,
            float(query[:, 0].mean()) if len(query) else 0.0,
            float(query[:, 1].mean()) if len(query) else 0.0,
            float(np.mean(support)) if support else 0.0,
            float(np.mean(steps)) if steps else 0.0,
            dominated[i],
            straight[i],
            b_dist[i],
            b_par[i],
            neighbour[i],
        )
    return out
