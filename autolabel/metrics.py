"""Evaluation metrics: Chamfer AP as MapTR / StreamMapNet compute it, and mask IoU per class.

Chamfer AP (REFERENCE.md section 2), per class and threshold t over the whole evaluation set:
1. every polyline is resampled to N points evenly spaced by arc length (MapTR N=100);
   ped_crossing polygons are resampled as closed rings (first point = last point);
2. CD(pred, gt) = 0.5 * (mean_pred min_gt |p - g| + mean_gt min_pred |g - p|), metres;
   MapTR first discards pairs whose 2 m buffers (flat caps, mitre joins) do not intersect;
3. predictions in descending score order each take their nearest GT (argmin CD) in their own
   frame: TP if CD <= t and that GT is still free, else FP - no fallback to the second nearest;
4. VOC all-point AP of the cumulative precision/recall curve; class AP = mean over thresholds,
   mAP = mean over classes. A class without GT has AP 0 (MapTR divides recall by max(n_gt, eps)).

Vertex order: by default a ring is sampled from the vertex its file starts at, in the file's
direction, as MapTR's evaluator does, so the figures compare with published ones. With
`canonical_order=True` each element's vertex order is made canonical first (open polylines start
at their lexicographically smaller end; rings start at their lexicographically smallest vertex
and run counter-clockwise): the samples then no longer move with the writer's start vertex (by
up to half a spacing), and AP is exactly invariant to reversing a polyline or rotating a
polygon's start vertex. The project's own benches and training reports use the canonical order.

Speed (no Python loop over point pairs or element pairs): all elements of a class are resampled
in one vectorised pass; pairs whose bounding boxes lie farther apart than the largest threshold
are skipped, which is exact because CD >= the minimum point distance >= the box gap, so such a
pair can never be a TP nor change which GT is nearest among those within the threshold; the
buffer test runs as vectorised shapely calls; CD runs on chunks of pairs by broadcasting.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from autolabel.elements import MapElement, Pose, VectorMap, clip_to_patch
from autolabel.grid import CLASSES, NUM_CLASSES, POLYGON_CLASSES, BevGrid

DEFAULT_THRESHOLD_SETS: tuple[tuple[float, ...], ...] = ((0.5, 1.0, 1.5), (0.2, 0.5, 1.0))
DEFAULT_NUM_POINTS = 100  # MapTR; StreamMapNet uses 200
MAPTR_BUFFER_M = 2.0  # MapTR's custom_polyline_score(linewidth=2.)
# Point pairs per broadcast chunk: small enough to stay in a core's L2 cache (~1.6 MB float64).
_CACHE_POINTS = 200_000
# The buffer shortcut tries every 4th point: plenty for a sufficient test (a miss costs a GEOS call).
_BUFFER_TEST_EVERY = 4


# ----------------------------------------------------------------------------- resampling


def ordered_vertices(
    points_m: Sequence[np.ndarray], closed: np.ndarray, *, canonical_order: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate elements, rings with their closing vertex, in the file's vertex order or,
    with `canonical_order`, the canonical one (see the module docstring).

    points_m: E arrays [n_e, 2]; closed: [E] bool. Returns (vertices [V, 2], counts [E]) where
    element e occupies counts[e] consecutive rows (n_e + 1 for rings, n_e for polylines).
    """
    closed = np.asarray(closed, dtype=bool)
    n = np.array([len(p) for p in points_m], dtype=np.int64)
    if len(n) == 0:
        return np.zeros((0, 2)), n
    flat = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in points_m])
    starts = np.concatenate([[0], np.cumsum(n)[:-1]])
    if canonical_order:
        k, d = _canonical_start_and_direction(flat, n, starts, closed)
    else:  # MapTR: as written, rings closed on their first vertex
        k, d = np.zeros(len(n), np.int64), np.ones(len(n), np.int64)
    out_n = n + closed
    out_starts = np.concatenate([[0], np.cumsum(out_n)[:-1]])
    e2 = np.repeat(np.arange(len(n)), out_n)
    j2 = np.arange(int(out_n.sum())) - out_starts[e2]
    idx = starts[e2] + np.mod(k[e2] + d[e2] * j2, n[e2])
    return flat[idx], out_n


def _canonical_start_and_direction(
    flat: np.ndarray, n: np.ndarray, starts: np.ndarray, closed: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per element: the index of its canonical first vertex and the step (+1 or -1)."""
    elem = np.repeat(np.arange(len(n)), n)
    local = np.arange(len(flat)) - starts[elem]
    # rings: start at the lexicographically smallest vertex, counter-clockwise
    order = np.lexsort((flat[:, 1], flat[:, 0], elem))
    k_min = order[starts] - starts
    nxt = starts[elem] + (local + 1) % n[elem]
    cross = flat[:, 0] * flat[nxt, 1] - flat[nxt, 0] * flat[:, 1]
    area2 = np.bincount(elem, weights=cross, minlength=len(n))
    # polylines: start at the lexicographically smaller end
    first, last = flat[starts], flat[starts + n - 1]
    rev = (first[:, 0] > last[:, 0]) | ((first[:, 0] == last[:, 0]) & (first[:, 1] > last[:, 1]))
    k = np.where(closed, k_min, np.where(rev, n - 1, 0))
    d = np.where(closed, np.where(area2 < 0, -1, 1), np.where(rev, -1, 1))
    return k, d


def resample_polylines(
    points_m: Sequence[np.ndarray],
    closed: np.ndarray,
    *,
    num_points: int = DEFAULT_NUM_POINTS,
    canonical_order: bool = False,
) -> np.ndarray:
    """Resample E polylines to `num_points` points evenly spaced by arc length.

    points_m: E arrays [n_e, 2] metres; closed: [E] bool (rings are closed first, so their first
    and last samples coincide, as MapTR samples a closed LineString). Returns [E, num_points, 2].
    Vertex order: as given (MapTR), or canonical first with `canonical_order` (module docstring).
    """
    if num_points < 2:
        raise ValueError(f"num_points must be >= 2, got {num_points}")
    verts, counts = ordered_vertices(points_m, closed, canonical_order=canonical_order)
    num = len(counts)
    if num == 0:
        return np.zeros((0, num_points, 2))
    if np.any(counts < 2):
        raise ValueError("every polyline needs at least 2 vertices")
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    ends = starts + counts - 1
    seg = np.empty(len(verts))
    seg[1:] = np.hypot(*(verts[1:] - verts[:-1]).T)
    # One global arc-length axis for all elements, with a 1 m step between elements so that no
    # element's end shares an arc position with the next one's start (np.interp needs that).
    seg[starts] = 1.0
    cum = np.cumsum(seg)
    length = cum[ends] - cum[starts]
    frac = np.linspace(0.0, 1.0, num_points)
    target = cum[starts, None] + frac[None, :] * length[:, None]  # [E, N]
    target[:, -1] = cum[ends]  # land exactly on the last vertex
    flat = target.ravel()
    out = np.empty((num, num_points, 2))
    out[..., 0] = np.interp(flat, cum, verts[:, 0]).reshape(num, num_points)
    out[..., 1] = np.interp(flat, cum, verts[:, 1]).reshape(num, num_points)
    return out


def resample_elements(
    elements: Sequence[MapElement],
    *,
    num_points: int = DEFAULT_NUM_POINTS,
    canonical_order: bool = False,
) -> np.ndarray:
    """MapElements -> [E, num_points, 2]; crossings as closed rings."""
    closed = np.array([e.class_id in POLYGON_CLASSES for e in elements], dtype=bool)
    return resample_polylines(
        [e.points for e in elements],
        closed,
        num_points=num_points,
        canonical_order=canonical_order,
    )


# ----------------------------------------------------------------------------- Chamfer distance


def paired_chamfer(a_m: np.ndarray, b_m: np.ndarray) -> np.ndarray:
    """Chamfer distance of K pairs: a_m [K, N, 2], b_m [K, M, 2] -> [K] metres."""
    return _paired_chamfer(a_m, b_m)[0]


def _paired_chamfer(
    a_m: np.ndarray, b_m: np.ndarray, *, nearest_every: int = 0
) -> tuple[np.ndarray, np.ndarray | None]:
    """CD [K] and, with `nearest_every` = s > 0, the index of the nearest b-point of every s-th
    a-point [K, ceil(N / s)]."""
    a_m = np.asarray(a_m, dtype=np.float64)
    b_m = np.asarray(b_m, dtype=np.float64)
    if a_m.ndim != 3 or b_m.ndim != 3 or len(a_m) != len(b_m):
        raise ValueError(f"expected [K, N, 2] and [K, M, 2], got {a_m.shape} and {b_m.shape}")
    num, n, m = len(a_m), a_m.shape[1], b_m.shape[1]
    out = np.empty(num)
    chunk = max(1, _CACHE_POINTS // max(1, n * m))
    ax, ay = np.ascontiguousarray(a_m[..., 0]), np.ascontiguousarray(a_m[..., 1])
    bx, by = np.ascontiguousarray(b_m[..., 0]), np.ascontiguousarray(b_m[..., 1])
    buf_d2 = np.empty((chunk, n, m))
    buf_dy = np.empty((chunk, n, m))
    near = np.empty((num, len(range(0, n, nearest_every))), np.int64) if nearest_every else None
    for s in range(0, num, chunk):
        k = min(chunk, num - s)
        d2, dy = buf_d2[:k], buf_dy[:k]
        # in-place into cache-sized buffers: this loop is the evaluator's hot spot
        np.subtract(ax[s : s + k, :, None], bx[s : s + k, None, :], out=d2)
        np.multiply(d2, d2, out=d2)
        np.subtract(ay[s : s + k, :, None], by[s : s + k, None, :], out=dy)
        np.multiply(dy, dy, out=dy)
        d2 += dy  # [k, N, M] squared distances
        a_to_b = np.sqrt(d2.min(axis=2)).mean(axis=1)
        b_to_a = np.sqrt(d2.min(axis=1)).mean(axis=1)
        out[s : s + k] = 0.5 * (a_to_b + b_to_a)
        if near is not None:
            near[s : s + k] = d2[:, ::nearest_every].argmin(axis=2)
    return out, near


def chamfer_distance(a_m: np.ndarray, b_m: np.ndarray) -> float:
    """Chamfer distance between two point sets a_m [N, 2] and b_m [M, 2], metres."""
    return float(paired_chamfer(np.asarray(a_m)[None], np.asarray(b_m)[None])[0])


def chamfer_matrix(pred_m: np.ndarray, gt_m: np.ndarray) -> np.ndarray:
    """All-pairs Chamfer distance: pred_m [P, N, 2], gt_m [G, M, 2] -> [P, G] metres."""
    p_idx, g_idx = np.divmod(np.arange(len(pred_m) * len(gt_m)), max(1, len(gt_m)))
    return paired_chamfer(pred_m[p_idx], gt_m[g_idx]).reshape(len(pred_m), len(gt_m))


def buffers_intersect(
    a_m: np.ndarray, b_m: np.ndarray, *, buffer_m: float = MAPTR_BUFFER_M
) -> np.ndarray:
    """MapTR's pre-filter for K pairs: do the flat-capped, mitre-joined buffers intersect?

    a_m [K, N, 2], b_m [K, M, 2] resampled polylines -> [K] bool.
    """
    return shapely.intersects(_buffers(a_m, buffer_m), _buffers(b_m, buffer_m))


def _buffers(lines_m: np.ndarray, buffer_m: float) -> np.ndarray:
    """MapTR's buffers of resampled lines [E, N, 2] -> [E] shapely polygons (~70 us each)."""
    lines = shapely.linestrings(np.asarray(lines_m, dtype=np.float64))
    return shapely.buffer(lines, buffer_m, cap_style="flat", join_style="mitre")


# ----------------------------------------------------------------------------- AP


def average_precision(tp_sorted: np.ndarray, num_gt: int) -> float:
    """VOC all-point AP. tp_sorted [P] bool: TP flags of predictions in descending score order."""
    tp = np.cumsum(tp_sorted, dtype=np.float64)
    if len(tp) and tp[-1] > num_gt:
        raise ValueError(f"{int(tp[-1])} true positives but only {num_gt} GT")
    fp = np.arange(1, len(tp) + 1, dtype=np.float64) - tp
    eps = np.finfo(np.float32).eps  # as MapTR/mmdet: recall = tp / max(num_gt, eps)
    recall = tp / max(num_gt, eps)
    precision = tp / np.maximum(tp + fp, eps)
    mrec = np.concatenate(([0.0], recall, [1.0]))
    mpre = np.concatenate(([0.0], precision, [0.0]))
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]  # non-increasing from the right
    i = np.flatnonzero(mrec[1:] != mrec[:-1])
    return float(np.sum((mrec[i + 1] - mrec[i]) * mpre[i + 1]))


def greedy_tp(
    scores: np.ndarray, nearest_gt: np.ndarray, nearest_cd_m: np.ndarray, threshold_m: float
) -> np.ndarray:
    """TP flags in descending score order (stable for ties).

    scores, nearest_gt (global GT index, -1 = none), nearest_cd_m: [P]. A prediction is a TP when
    its nearest GT is within the threshold and no higher-scored prediction took it (step 3: the
    nearest GT or nothing - a prediction never falls back to its second-nearest GT).
    """
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    ok = np.flatnonzero((nearest_gt[order] >= 0) & (nearest_cd_m[order] <= threshold_m))
    # A GT is taken only by a TP, so the first within-threshold claimant of each GT wins.
    _, first = np.unique(nearest_gt[order][ok], return_index=True)
    tp = np.zeros(len(order), dtype=bool)
    tp[ok[first]] = True
    return tp


def nearest_gt(
    pred_m: np.ndarray,
    pred_frame: np.ndarray,
    gt_m: np.ndarray,
    gt_frame: np.ndarray,
    *,
    max_threshold_m: float,
    buffer_prefilter: bool = True,
    buffer_m: float = MAPTR_BUFFER_M,
) -> tuple[np.ndarray, np.ndarray]:
    """The nearest GT of every prediction within its frame, as far as AP can tell.

    pred_m [P, N, 2], pred_frame [P] int; gt_m [G, M, 2], gt_frame [G] int. Returns
    (nearest_gt [P] int, -1 = none, nearest_cd_m [P], inf = none). Pairs farther apart than
    `max_threshold_m` (box gap) are never scored: they cannot be TPs at any threshold used.
    Ties in CD go to the lower GT index, as argmax over MapTR's score matrix does.
    """
    num_pred = len(pred_m)
    best_gt = np.full(num_pred, -1, dtype=np.int64)
    best_cd = np.full(num_pred, np.inf)
    if num_pred == 0 or len(gt_m) == 0:
        return best_gt, best_cd
    p_idx, g_idx = _same_frame_pairs(pred_frame, gt_frame)
    lo_p, hi_p = pred_m.min(axis=1), pred_m.max(axis=1)
    lo_g, hi_g = gt_m.min(axis=1), gt_m.max(axis=1)
    gap = np.maximum(0.0, np.maximum(lo_g[g_idx] - hi_p[p_idx], lo_p[p_idx] - hi_g[g_idx]))
    keep = np.hypot(gap[:, 0], gap[:, 1]) <= max_threshold_m + 1e-9
    p_idx, g_idx = p_idx[keep], g_idx[keep]
    keep = _chamfer_lower_bound(pred_m, p_idx, gt_m, g_idx) <= max_threshold_m + 1e-9
    p_idx, g_idx = p_idx[keep], g_idx[keep]
    cd, near = _paired_chamfer(
        pred_m[p_idx], gt_m[g_idx], nearest_every=_BUFFER_TEST_EVERY if buffer_prefilter else 0
    )
    # Pairs with CD above every threshold cannot be TPs, and dropping them never changes which
    # GT is nearest among those within a threshold: the buffer test is needed only for the rest.
    keep = cd <= max_threshold_m
    p_idx, g_idx, cd = p_idx[keep], g_idx[keep], cd[keep]
    if buffer_prefilter and len(p_idx):
        assert near is not None
        hit = _points_in_flat_buffer(
            pred_m[p_idx][:, ::_BUFFER_TEST_EVERY], gt_m[g_idx], near[keep], buffer_m
        )
        unsure = np.flatnonzero(~hit)
        if len(unsure):
            pu, gu = p_idx[unsure], g_idx[unsure]
            hit[unsure] = shapely.intersects(
                _buffers(pred_m[pu], buffer_m), _buffers(gt_m[gu], buffer_m)
            )
        p_idx, g_idx, cd = p_idx[hit], g_idx[hit], cd[hit]
    if len(p_idx) == 0:
        return best_gt, best_cd
    # ties go to the lower GT index; CDs equal to 1e-9 m are ties (two identical GT elements
    # get CDs a rounding apart when their pairs are summed in different chunk positions)
    order = np.lexsort((g_idx, np.round(cd, 9), p_idx))
    first = order[np.flatnonzero(np.r_[True, p_idx[order][1:] != p_idx[order][:-1]])]
    best_gt[p_idx[first]] = g_idx[first]
    best_cd[p_idx[first]] = cd[first]
    return best_gt, best_cd


def _chunk_boxes(lines_m: np.ndarray, chunks: int) -> tuple[np.ndarray, np.ndarray]:
    """Boxes of consecutive runs of points: lines_m [E, N, 2] -> (lo, hi) [E, chunks, 2]."""
    num, n = lines_m.shape[:2]
    size = -(-n // chunks)
    pad = size * chunks - n
    if pad:  # repeat the last point: the boxes still cover exactly the line's points
        lines_m = np.concatenate([lines_m, np.repeat(lines_m[:, -1:], pad, axis=1)], axis=1)
    runs = lines_m.reshape(num, chunks, size, 2)
    return runs.min(axis=2), runs.max(axis=2)


def _chamfer_lower_bound(
    pred_m: np.ndarray, p_idx: np.ndarray, gt_m: np.ndarray, g_idx: np.ndarray, chunks: int = 10
) -> np.ndarray:
    """A lower bound of CD for K pairs, ~50x cheaper than CD: run box to run box. [K] metres.

    Split each resampled line into `chunks` runs of consecutive points. Every point of a run lies
    in the run's box, so its distance to the other point set is at least the smallest distance
    from its box to the other set's run boxes; averaging those bounds each half of CD below.
    """
    out = np.empty(len(p_idx))
    lo_p, hi_p = _chunk_boxes(pred_m, chunks)
    lo_g, hi_g = _chunk_boxes(gt_m, chunks)
    step = max(1, _CACHE_POINTS // (chunks * chunks))
    for s in range(0, len(p_idx), step):
        pi, gi = p_idx[s : s + step], g_idx[s : s + step]
        d2 = np.zeros((len(pi), chunks, chunks))
        for ax in (0, 1):
            gap = np.maximum(
                lo_g[gi, None, :, ax] - hi_p[pi, :, None, ax],
                lo_p[pi, :, None, ax] - hi_g[gi, None, :, ax],
            )
            np.maximum(gap, 0.0, out=gap)
            d2 += gap * gap  # [k, pred runs, gt runs]
        dist = np.sqrt(d2)
        out[s : s + step] = 0.5 * (dist.min(axis=2).mean(axis=1) + dist.min(axis=1).mean(axis=1))
    return out


def _points_in_flat_buffer(
    a_m: np.ndarray, b_m: np.ndarray, near: np.ndarray, buffer_m: float
) -> np.ndarray:
    """Sufficient test that K pairs' buffers intersect: a point of a lies in b's buffer.

    a_m [K, n, 2], b_m [K, M, 2], near [K, n] index of each a-point's nearest b-point. A point of
    a (inside a's own buffer) whose foot on one of the two b-segments around its nearest b-point
    falls inside that segment, within `buffer_m`, lies in that segment's rectangle, which every
    buffer of b contains whatever its caps and joins. False means "not shown": ask GEOS.
    """
    m = b_m.shape[1]
    rows = np.arange(len(a_m))[:, None]
    hit = np.zeros(len(a_m), dtype=bool)
    for lo in (near - 1, near):
        lo = np.clip(lo, 0, m - 2)
        p0, p1 = b_m[rows, lo], b_m[rows, lo + 1]  # [K, N, 2]
        seg = p1 - p0
        rel = a_m - p0
        len2 = (seg * seg).sum(axis=-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (rel * seg).sum(axis=-1) / len2
            perp = np.abs(rel[..., 0] * seg[..., 1] - rel[..., 1] * seg[..., 0]) / np.sqrt(len2)
        inside = (len2 > 0) & (t >= 0) & (t <= 1) & (perp <= buffer_m * (1 - 1e-9))
        hit |= inside.any(axis=1)
    return hit


def _same_frame_pairs(
    pred_frame: np.ndarray, gt_frame: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """All (pred, gt) index pairs that share a frame, vectorised. Returns ([K], [K])."""
    g_order = np.argsort(gt_frame, kind="stable")
    g_sorted = gt_frame[g_order]
    lo = np.searchsorted(g_sorted, pred_frame, side="left")
    hi = np.searchsorted(g_sorted, pred_frame, side="right")
    count = hi - lo
    p_idx = np.repeat(np.arange(len(pred_frame)), count)
    offset = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    g_idx = g_order[np.repeat(lo, count) + offset]
    return p_idx, g_idx


@dataclass(frozen=True)
class ChamferAP:
    """Chamfer AP per class and threshold. `ap[class_name][threshold_m]`."""

    ap: dict[str, dict[float, float]]
    threshold_sets: tuple[tuple[float, ...], ...]
    num_gt: dict[str, int]
    num_pred: dict[str, int]
    num_points: int
    buffer_prefilter: bool
    canonical_order: bool

    def class_ap(self, thresholds: Sequence[float]) -> dict[str, float]:
        """Class AP = mean over `thresholds` (each must have been evaluated)."""
        return {c: float(np.mean([self.ap[c][float(t)] for t in thresholds])) for c in self.ap}

    def mean_ap(self, thresholds: Sequence[float], *, classes_with_gt: bool = False) -> float:
        """mAP = mean over classes of the class AP: MapTR's reported figure, in which a class
        without GT scores AP 0 and counts. With `classes_with_gt` only the classes holding GT
        count (mmdet's per-threshold rule; 0.0 when none does): the figure for a subset, such
        as one log, that lacks a class."""
        per = self.class_ap(thresholds)
        if classes_with_gt:
            held = [v for c, v in per.items() if self.num_gt[c] > 0]
            return float(np.mean(held)) if held else 0.0
        return float(np.mean(list(per.values())))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ap[class][str(t)], class_ap[set][class], mAP[set], counts, options."""

        def key(ts: Sequence[float]) -> str:
            return ",".join(str(float(t)) for t in ts)

        return {
            "ap": {c: {str(t): v for t, v in per.items()} for c, per in self.ap.items()},
            "class_ap": {key(ts): self.class_ap(ts) for ts in self.threshold_sets},
            "mAP": {key(ts): self.mean_ap(ts) for ts in self.threshold_sets},
            "mAP_classes_with_gt": {
                key(ts): self.mean_ap(ts, classes_with_gt=True) for ts in self.threshold_sets
            },
            "counts": {"gt": dict(self.num_gt), "pred": dict(self.num_pred)},
            "options": {
                "num_points": self.num_points,
                "buffer_prefilter": self.buffer_prefilter,
                "canonical_order": self.canonical_order,
            },
        }


# the footnote of a table whose rows come from ap_row_cells, when one of them is marked
AP_ROW_LEGEND = (
    "(-: no GT of the class on those frames; *: mAP over the classes with GT, "
    "where MapTR's rule counts such a class as AP 0)"
)


def ap_row_cells(result: Mapping[str, Any], sets: Sequence[str]) -> tuple[list[str], str]:
    """Table cells of a `ChamferAP.to_dict()` result: the mAP per threshold set and the class
    APs of the first set ("divider / crossing / boundary"). A class without GT shows "-", and
    the mAP beside it then counts only the classes with GT, marked "*"."""
    missing = {c for c, n in result["counts"]["gt"].items() if n == 0}
    key = "mAP_classes_with_gt" if missing and len(missing) < len(result["counts"]["gt"]) else "mAP"
    mark = "*" if key != "mAP" else " "
    maps = [f"{result[key][s]:.3f}{mark}" for s in sets]
    cls = " / ".join(
        "  -  " if c in missing else f"{v:.3f}" for c, v in result["class_ap"][sets[0]].items()
    )
    return maps, cls


def chamfer_ap(
    pred: Mapping[str, Sequence[MapElement]],
    gt: Mapping[str, Sequence[MapElement]],
    *,
    threshold_sets: Sequence[Sequence[float]] = DEFAULT_THRESHOLD_SETS,
    num_points: int = DEFAULT_NUM_POINTS,
    buffer_prefilter: bool = True,
    buffer_m: float = MAPTR_BUFFER_M,
    canonical_order: bool = False,
) -> ChamferAP:
    """Chamfer AP of predictions (MapElement.score) against GT, both keyed by sample token.

    A sample missing from `pred` has no predictions; one missing from `gt` has no GT (its
    predictions are all false positives). Vertex order: as written, as MapTR samples it, or
    canonical with `canonical_order` (see the module docstring).
    """
    sets = tuple(tuple(float(t) for t in ts) for ts in threshold_sets)
    if not sets or any(not ts for ts in sets):
        raise ValueError(
            f"threshold_sets must be non-empty sets of thresholds, got {threshold_sets!r}"
        )
    for t in (t for ts in sets for t in ts):
        if not (t > 0 and np.isfinite(t)):
            raise ValueError(f"thresholds must be positive metres, got {t!r}")
    thresholds = sorted({t for ts in sets for t in ts})
    tokens = {tok: i for i, tok in enumerate(sorted(set(gt) | set(pred)))}
    ap: dict[str, dict[float, float]] = {}
    num_gt: dict[str, int] = {}
    num_pred: dict[str, int] = {}
    for cls, name in enumerate(CLASSES):
        p_els, p_frame = _of_class(pred, tokens, cls)
        g_els, g_frame = _of_class(gt, tokens, cls)
        pred_m = resample_elements(p_els, num_points=num_points, canonical_order=canonical_order)
        gt_m = resample_elements(g_els, num_points=num_points, canonical_order=canonical_order)
        best_gt, best_cd = nearest_gt(
            pred_m,
            p_frame,
            gt_m,
            g_frame,
            max_threshold_m=thresholds[-1],
            buffer_prefilter=buffer_prefilter,
            buffer_m=buffer_m,
        )
        scores = np.array([e.score for e in p_els], dtype=np.float64)
        ap[name] = {
            t: average_precision(greedy_tp(scores, best_gt, best_cd, t), len(g_els))
            for t in thresholds
        }
        num_gt[name], num_pred[name] = len(g_els), len(p_els)
    return ChamferAP(
        ap=ap,
        threshold_sets=sets,
        num_gt=num_gt,
        num_pred=num_pred,
        num_points=num_points,
        buffer_prefilter=buffer_prefilter,
        canonical_order=canonical_order,
    )


def match_flags(
    pred: Mapping[str, Sequence[MapElement]],
    gt: Mapping[str, Sequence[MapElement]],
    *,
    threshold_m: float = 1.0,
    num_points: int = DEFAULT_NUM_POINTS,
    buffer_prefilter: bool = True,
    canonical_order: bool = False,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Which predictions are right and which GT elements they find, under the matching AP
    uses at one threshold (step 3: by descending score, each prediction takes its nearest GT
    of its class in its sample if within `threshold_m` and still free).

    Returns (per pred sample: bool [len(pred[token])], TP flags in the sample's element order;
    per gt sample: bool [len(gt[token])], the GT elements a TP took)."""
    tokens = {tok: i for i, tok in enumerate(sorted(set(gt) | set(pred)))}
    right = {t: np.zeros(len(els), bool) for t, els in pred.items()}
    found = {t: np.zeros(len(els), bool) for t, els in gt.items()}
    for cls in range(len(CLASSES)):
        p_idx = [(t, i) for t in sorted(pred) for i, e in enumerate(pred[t]) if e.class_id == cls]
        g_idx = [(t, i) for t in sorted(gt) for i, e in enumerate(gt[t]) if e.class_id == cls]
        if not p_idx or not g_idx:
            continue
        p_els = [pred[t][i] for t, i in p_idx]
        g_els = [gt[t][i] for t, i in g_idx]
        best, cd = nearest_gt(
            resample_elements(p_els, num_points=num_points, canonical_order=canonical_order),
            np.array([tokens[t] for t, _ in p_idx]),
            resample_elements(g_els, num_points=num_points, canonical_order=canonical_order),
            np.array([tokens[t] for t, _ in g_idx]),
            max_threshold_m=threshold_m,
            buffer_prefilter=buffer_prefilter,
        )
        scores = np.array([e.score for e in p_els], dtype=np.float64)
        order = np.argsort(-scores, kind="stable")
        tp = np.zeros(len(p_els), bool)
        tp[order] = greedy_tp(scores, best, cd, threshold_m)
        for k in np.flatnonzero(tp):
            t, i = p_idx[k]
            right[t][i] = True
            gt_t, gt_i = g_idx[int(best[k])]
            found[gt_t][gt_i] = True
    return right, found


def _of_class(
    samples: Mapping[str, Sequence[MapElement]], tokens: Mapping[str, int], cls: int
) -> tuple[list[MapElement], np.ndarray]:
    els: list[MapElement] = []
    frames: list[int] = []
    for tok in sorted(samples):  # a fixed order, so tied scores rank the same on every run
        for e in samples[tok]:
            if e.class_id == cls:
                els.append(e)
                frames.append(tokens[tok])
    return els, np.array(frames, dtype=np.int64)


# ----------------------------------------------------------------------------- mask IoU


def mask_intersection_union(
    pred_masks: np.ndarray, gt_masks: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-class pixel counts of one sample: pred_masks, gt_masks [C, H, W] bool -> ([C], [C])."""
    pred_masks = np.asarray(pred_masks, dtype=bool)
    gt_masks = np.asarray(gt_masks, dtype=bool)
    if pred_masks.shape != gt_masks.shape or pred_masks.ndim != 3:
        raise ValueError(
            f"expected two [C, H, W] masks, got {pred_masks.shape} and {gt_masks.shape}"
        )
    inter = (pred_masks & gt_masks).sum(axis=(1, 2), dtype=np.int64)
    union = (pred_masks | gt_masks).sum(axis=(1, 2), dtype=np.int64)
    return inter, union


def class_mask_iou(pairs: Iterable[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Dataset-level IoU per class: sum intersections and unions over all samples, then divide.

    pairs: (pred [C, H, W] bool, gt [C, H, W] bool) per sample. Returns [C]; NaN for a class
    that is empty in every prediction and every GT (IoU undefined).
    """
    inter_sum: np.ndarray | None = None
    union_sum: np.ndarray | None = None
    for pred_masks, gt_masks in pairs:
        inter, union = mask_intersection_union(pred_masks, gt_masks)
        inter_sum = inter if inter_sum is None else inter_sum + inter
        union_sum = union if union_sum is None else union_sum + union
    if inter_sum is None or union_sum is None:
        raise ValueError("class_mask_iou needs at least one (pred, gt) pair")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union_sum > 0, inter_sum / np.maximum(union_sum, 1), np.nan)


# ----------------------------------------------------------------------------- scene evaluation
# Protocol 2 (DESIGN.md): a fused scene map against the GT map, on the keyframes' ego patches.


def evaluate_scene(
    scene_map: VectorMap, gt_map: VectorMap, poses: Mapping[str, Pose], grid: BevGrid
) -> dict[str, Any]:
    """Protocol 2: the fused map against the GT map on ego patches along the trajectory, with
    the per-frame AP code, plus the duplicate rate (fused elements whose nearest GT, within
    1.0 m, was already matched by a higher-scored element)."""
    pred, gt = scene_patches(scene_map, gt_map, poses, grid)
    result = chamfer_ap(pred, gt, canonical_order=True).to_dict()
    result["duplicate_rate"] = duplicate_rate(pred, gt)
    return result


def scene_patches(
    scene_map: VectorMap, gt_map: VectorMap, poses: Mapping[str, Pose], grid: BevGrid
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
    pred: Mapping[str, Sequence[MapElement]],
    gt: Mapping[str, Sequence[MapElement]],
    *,
    threshold_m: float = 1.0,
) -> float:
    """Share of predictions whose nearest GT (CD <= threshold) a higher-scored one already took."""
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
