"""Instance masks -> vector map elements: the per-class rules of Algorithm 2 (paper, Sec. 3.2).

For every instance with score > `score_threshold`:
- ped_crossing: the traced outer polygon. Potrace with the default alphamax rounds the corners of
  rotated stripes (REFERENCE.md 7), so crossings are traced with a smaller alphamax (0.5); a
  minimum-area rectangle fit ("rectangle" / "auto") is available but measured worse: crossings
  cut by the patch edge are not rectangles (docs/ORACLE.md).
- divider: the centerline of the thin mask (RemoveLoop), by skeleton paths per fragment chained
  by nearest endpoints (autolabel/tracing/centerline.py).
- boundary: the outline of the off-road region minus its points on the image edges
  (RemoveImageEdges, autolabel/tracing/curb.py), moved back onto the drawn curb line.
Output: MapElement in ego-frame metres (via BevGrid), carrying the instance score.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Literal

import cv2
import numpy as np
import shapely
from shapely.geometry import Polygon

from autolabel.elements import MapElement
from autolabel.grid import BOUNDARY, DIVIDER, NUM_CLASSES, PED_CROSSING, BevGrid
from autolabel.maps.geometry import polyline_length_m
from autolabel.tracing.centerline import mask_centerline_px, mask_centerlines_px, simplify_polyline
from autolabel.tracing.curb import (
    curb_runs_px,
    neighbour_labels,
    offset_polyline,
    on_border,
    split_by_neighbour,
)
from autolabel.tracing.outline import BACKENDS, Backend, Outline, mask_outlines, ring_area_px
from autolabel.tracing.pinch import halfwidth_px, merge_pinched
from autolabel.tracing.simple import without_self_crossings

CrossingFit = Literal["trace", "rectangle", "auto"]
# "region": boundary masks are off-road regions (the paper's polygon formulation, Algorithm 1);
# "line": boundary masks are thin lines (the paper's polyline ablation), traced like dividers;
# "auto": regions, except masks no thicker than a drawn line (autolabel/raster.py turns a curb
# that bounds no domain, e.g. one ending inside the patch, into such a line instance).
BoundaryRule = Literal["region", "line", "auto"]

_PAD_PX = 3
# attrs key (vectorize_instances(instance_attrs=)): how many elements an element's instance was
# traced into (a divider mask that breaks into pieces is less likely one painted line)
PIECES = "pieces"
# attrs keys of what a query knows besides its score (autolabel.predict.TileInstances
# .query_attrs, handed to vectorize_instances(instance_attrs=)): the score's two factors and the
# binarised mask's area. The confidence features read them apart: a confident class with a
# vague mask and a vague class with a crisp mask have one product.
CLASS_PROB, MASK_PROB, MASK_AREA = "class_prob", "mask_prob", "mask_area_px"
# The OpenCV contour runs through edge-pixel centres, half a pixel inside the region.
_BACKEND_INSET_PX = {"potrace": 0.0, "opencv": 0.5}


@dataclass(frozen=True)
class VectorizeOptions:
    """Knobs of the per-class rules (defaults chosen by the oracle benchmark, docs/ORACLE.md).

    - alphamax: Potrace corner threshold for boundary outlines; crossing_alphamax for crossings.
    - crossing_fit: "trace" keeps the traced polygon, "rectangle" always fits the minimum-area
      rectangle, "auto" fits it when the trace fills >= rectangle_fill of the rectangle
      (oracle AP@{0.2,0.5,1.0} for crossings: trace 1.000, auto 0.957, rectangle 0.707).
    - boundary_offset_px: how far the region's outline lies from the drawn curb line's centre
      (half the rasterized line width); the curb polyline is moved that far away from the region.
    - crossing_offset_px: grow (+) or shrink (-) the crossing polygon, to undo a rasterizer
      that draws polygons fatter or thinner than their pixel-centre coverage. Algorithm 1 as
      autolabel/raster.py draws it (fill + a 1-px outline) makes crossings ~0.5 px fatter.
    - boundary_rule: "region" (Algorithm 1's polygon masks), "line" (the polyline ablation) or
      "auto": a mask whose largest distance to the background is <= line_max_halfwidth_px
      (a 2-px line: 1 px; a 3-px strip: 2 px) is a line.
    - split_at_junctions: split a region's curb where the region across it changes (a curb
      T-junction), using all the frame's boundary masks.
    - merge_pinched: re-join thin boundary regions the raster pinched into pieces (a narrow
      median; autolabel/tracing/pinch.py).
    - dedup_boundary_px: a curb traced from two regions (both sides of a curb that does not
      bound the ego road) is emitted once: a boundary polyline whose mean distance to an already
      emitted one is below this is dropped (0 disables).
    - boundary_nms_overlap (0 turns it off): a boundary instance sharing more than this share of the
      smaller mask with a higher-scored boundary instance is dropped before tracing (two
      queries painting one off-road region trace it twice, with pieces the dedup cannot match).
    - boundary_full_score_m: a boundary polyline shorter than this scores its instance's score
      x length / boundary_full_score_m (0 disables). A noisy predicted region traces into one
      long curb and many short pieces (islands and holes of the mask); ranking the pieces below
      the curbs lifts the model's boundary AP {0.5,1.0,1.5} on unseen procedural drives from
      0.621 to 0.742 and on the AV2 validation geometry from 0.140 to 0.207 (docs/ORACLE.md,
      "Scoring curb pieces by length").
    - divider_max_gap_m: a divider mask's fragments are chained into one polyline across gaps
      up to this long; farther apart, each piece is a divider of its own (with the instance's
      score): a predicted mask covering two lines would otherwise bridge them with one
      polyline that matches neither. polymap_v8's mAP {0.5,1.0,1.5} on the AV2 validation
      geometry 0.376 -> 0.392 (divider AP 0.241 -> 0.287), unseen urban drives 0.562 ->
      0.564, procedural 0.681 -> 0.683; the oracle is unchanged (docs/ORACLE.md, "Splitting
      divider masks").
    - divider_cut_at_crossings (off): also cut a divider mask where the frame's crossing masks
      cover it, and never chain its pieces across a crossing. Our simulated GT ends dividers
      at crossings, as paint does: on the unseen urban drives polymap_v8's divider AP goes
      0.152 -> 0.362 (mAP 0.564 -> 0.634). But 3 % of the AV2 GT dividers run on through a
      crossing, and there the oracle's divider AP {0.5,1.0,1.5} drops 0.991 -> 0.949 (all
      sources' mAP 0.971 -> 0.965), so it is off by default.
    - divider_min_branch_m (0: off): also split a divider mask's skeleton where it branches,
      each branch at least this long a divider of its own. Fusion melts dividers that cross or
      fork (Karlsruhe's junctions) into one mask, and the centerline rule would trace the
      network as one winding line; the fused map takes it from FusionConfig.divider_branch_m
      (off by default, docs/experiments/2026-12-20-curbs-between-off-road-regions.md).
    - centerline_smooth_passes, centerline_simplify_px: a divider's (and a line boundary's)
      skeleton path is smoothed with that many [1, 2, 1] / 4 passes, then simplified within
      that many pixels. A skeleton runs on pixel centres: a line at a slant is a staircase of
      1-px steps, and with 2 passes and 0.1 px it came out as 0.26 m steps every few metres.
      8 passes and 0.3 px (well under the 0.5 px a pixel centre lies from the line) leave no
      opposite turn pair within 1.5 m on synthetic slanted lines of width 1-3 px
      (tests/tracing/test_simple_lines.py) and on the fused dividers of two 15 s drives
      (docs/TRACING.md, "Smooth, simple lines").
    Every divider and curb polyline is finally made simple (tracing/simple.py: a loop where
    the line crosses itself is cut out at the crossing).
    """

    alphamax: float = 1.0
    crossing_alphamax: float = 0.5
    crossing_fit: CrossingFit = "trace"
    rectangle_fill: float = 0.9
    tolerance_px: float = 0.1
    epsilon_px: float = 1.0
    turdsize: int = 2
    crossing_offset_px: float = -0.5
    boundary_rule: BoundaryRule = "auto"
    line_max_halfwidth_px: float = 1.5
    boundary_offset_px: float = 0.5
    dedup_boundary_px: float = 2.5
    split_at_junctions: bool = True
    merge_pinched: bool = True
    boundary_nms_overlap: float = 0.5
    simplify_px: float = 0.1
    min_divider_fragment_px: int = 3
    boundary_full_score_m: float = 20.0
    divider_max_gap_m: float = 9.0
    divider_cut_at_crossings: bool = False
    divider_min_branch_m: float = 0.0
    centerline_smooth_passes: int = 8
    centerline_simplify_px: float = 0.3


def options_for_boundary_mode(boundary_mode: str | None) -> VectorizeOptions:
    """The vectorization for a model trained with boundary masks of `boundary_mode`
    ("polygon" / None: Algorithm 1's regions, the defaults; "polyline": thin lines, traced as
    dividers are)."""
    if boundary_mode in (None, "polygon"):
        return VectorizeOptions()
    if boundary_mode == "polyline":
        return VectorizeOptions(boundary_rule="line")
    raise ValueError(f"boundary_mode must be 'polygon' or 'polyline', got {boundary_mode!r}")


def _largest_outer(outlines: list[Outline]) -> list[Outline]:
    return sorted((o for o in outlines if o.sign > 0), key=lambda o: -o.area_px)


def crossing_polygon_px(
    mask: np.ndarray,
    *,
    backend: Backend = "potrace",
    options: VectorizeOptions = VectorizeOptions(),
) -> np.ndarray | None:
    """The crossing polygon of a bool [H, W] mask: ring [N, 2] (u, v) px, or None when empty.

    Fragments: the largest outer ring, or the convex hull of all outer rings of at least a tenth
    of its area (a crossing is convex; a broken prediction is still one crossing). The mask is
    traced with its edge pixels replicated outwards and the polygon clipped back to the image,
    so a crossing cut by the patch edge keeps that side on the edge (exactly, for both
    backends) while `crossing_offset_px` moves its other sides."""
    outer = _largest_outer(
        mask_outlines(
            np.pad(mask, _PAD_PX, mode="edge"),
            backend=backend,
            alphamax=options.crossing_alphamax,
            tolerance_px=options.tolerance_px,
            epsilon_px=options.epsilon_px,
            turdsize=options.turdsize,
        )
    )
    if not outer:
        return None
    big = [o for o in outer if o.area_px >= 0.1 * outer[0].area_px]
    if len(big) == 1:
        ring = big[0].ring
    else:
        ring = (
            cv2.convexHull(np.vstack([o.ring for o in big]).astype(np.float32))
            .reshape(-1, 2)
            .astype(np.float64)
        )
    ring = ring - _PAD_PX
    if options.crossing_fit != "trace":
        rect = cv2.boxPoints(cv2.minAreaRect(ring.astype(np.float32))).astype(np.float64)
        rect_area = abs(ring_area_px(rect))
        fill = abs(ring_area_px(ring)) / rect_area if rect_area > 0 else 0.0
        if options.crossing_fit == "rectangle" or fill >= options.rectangle_fill:
            ring = rect
    grow = _BACKEND_INSET_PX[backend] + options.crossing_offset_px
    if grow != 0:
        grown = shapely.buffer(Polygon(ring), grow, join_style="mitre")
        if isinstance(grown, Polygon) and not grown.is_empty:
            ring = np.asarray(grown.exterior.coords)[:-1]
    return _clip_to_image(ring, mask.shape)


def _clip_to_image(ring: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The part of a polygon inside the image (the largest piece); the ring itself if none."""
    h, w = shape
    clipped = shapely.intersection(shapely.make_valid(Polygon(ring)), shapely.box(0, 0, w, h))
    parts = [g for g in shapely.get_parts(clipped) if isinstance(g, Polygon) and g.area > 0]
    if not parts:
        return ring
    return np.asarray(max(parts, key=lambda g: g.area).exterior.coords)[:-1]


def is_line_mask(mask: np.ndarray, max_halfwidth_px: float) -> bool:
    """True when no pixel of a bool [H, W] mask is farther than `max_halfwidth_px` (centre to
    nearest background centre) from the background: a thin line, not a region."""
    return halfwidth_px(mask) <= max_halfwidth_px


def _region_side(run: np.ndarray, mask: np.ndarray) -> float:
    """+1 when the region lies on the left normal of the run (u right, v down), -1 on the right,
    by sampling the mask 0.75 px to the left of the run's points."""
    probe = offset_polyline(run, 0.75)
    h, w = mask.shape
    cols = np.clip(np.floor(probe[:, 0]).astype(np.int64), 0, w - 1)
    rows = np.clip(np.floor(probe[:, 1]).astype(np.int64), 0, h - 1)
    return 1.0 if mask[rows, cols].mean() >= 0.5 else -1.0


def boundary_polylines_px(
    mask: np.ndarray,
    *,
    backend: Backend = "potrace",
    options: VectorizeOptions = VectorizeOptions(),
    labels: np.ndarray | None = None,
    self_label: int = -1,
) -> list[np.ndarray]:
    """Curb polylines [N, 2] (u, v) px of a bool [H, W] off-road region mask (RemoveImageEdges):
    every outline of the region, outer rings and holes, minus its points on the image edges.

    With `labels` (int [H, W]: the boundary region each pixel belongs to, -1 none; this mask is
    `self_label`) a run is also split where the region across the curb changes (a T-junction of
    curbs, where map GT starts a new element).

    The mask is traced with its edge pixels replicated `_PAD_PX` px outwards: a tracer then
    sees the region continue past the image edge instead of turning along it, so Potrace does
    not round the region's corners at the edge into spurious curb pieces, and the outline
    crosses the edge cleanly where the curb meets it (the crossing is the restored end point)."""
    padded = np.pad(mask, _PAD_PX, mode="edge")
    outlines = mask_outlines(
        padded,
        backend=backend,
        alphamax=options.alphamax,
        tolerance_px=options.tolerance_px,
        epsilon_px=options.epsilon_px,
        turdsize=options.turdsize,
    )
    offset = options.boundary_offset_px + _BACKEND_INSET_PX[backend]
    out = []
    for o in outlines:
        runs = curb_runs_px(o.ring - _PAD_PX, mask.shape, border_tolerance_px=0.0)
        sides = [_region_side(run, mask) for run in runs]
        if labels is not None:
            split = []
            for run, side in zip(runs, sides, strict=True):
                nb = neighbour_labels(run, -side, labels, self_label)
                split += [(piece, side) for piece in split_by_neighbour(run, nb)]
            runs, sides = [r for r, _ in split], [s for _, s in split]
        for run, side in zip(runs, sides, strict=True):
            if offset > 0:
                ends_on_border = on_border(run[[0, -1]], mask.shape, 1e-9)
                moved = offset_polyline(run, -offset * side)
                # keep restored border points on the edge: slide them back onto it
                for k, on in zip((0, -1), ends_on_border, strict=True):
                    if on:
                        moved[k] = _onto_edge(moved[k], run[k], mask.shape)
                run = moved
            out.append(simplify_polyline(run, options.simplify_px))
    return out


def _onto_edge(p: np.ndarray, edge_point: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    h, w = shape
    q = np.clip(p, [0.0, 0.0], [float(w), float(h)])
    for axis, limit in ((0, 0.0), (0, float(w)), (1, 0.0), (1, float(h))):
        if abs(edge_point[axis] - limit) < 1e-9:
            q[axis] = limit
    return q


def _mean_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance from the points of polyline a to polyline b (px)."""
    line = shapely.LineString(b)
    return float(np.mean(shapely.distance(shapely.points(a), line)))


def _dedup(
    polylines: list[tuple[int, float, np.ndarray]], tol_px: float
) -> list[tuple[int, float, np.ndarray]]:
    """Drop a polyline lying within tol_px (mean distance, both ways) of a kept higher-score
    one from ANOTHER instance (two sides of one instance are two curbs, however close). Both
    ways: a long run that merely contains a short one is a different curb."""
    kept: list[tuple[int, float, np.ndarray]] = []
    boxes: list[tuple[np.ndarray, np.ndarray]] = []
    for k, score, p in sorted(polylines, key=lambda b: -b[1]):
        lo, hi = p.min(axis=0), p.max(axis=0)
        dup = False
        for (j, _, q), (qlo, qhi) in zip(kept, boxes, strict=True):
            if j == k:
                continue
            # a mean distance is at least the gap between the two bounding boxes
            gap = np.maximum(np.maximum(qlo - hi, lo - qhi), 0.0)
            if np.hypot(gap[0], gap[1]) >= tol_px:
                continue
            if max(_mean_distance(p, q), _mean_distance(q, p)) < tol_px:
                dup = True
                break
        if not dup:
            kept.append((k, score, p))
            boxes.append((lo, hi))
    return kept


def mask_nms(
    masks: Sequence[np.ndarray] | np.ndarray, scores: Sequence[float], overlap: float
) -> list[int]:
    """The indices of the masks kept by descending score (ties in input order): a mask is
    dropped when it shares more than `overlap` of the smaller of the two with a kept one."""
    flat = [np.asarray(m, dtype=bool).ravel() for m in masks]
    areas = [int(f.sum()) for f in flat]
    kept: list[int] = []
    for i in sorted(range(len(flat)), key=lambda i: -scores[i]):
        if any(
            int((flat[i] & flat[j]).sum()) > overlap * max(min(areas[i], areas[j]), 1) for j in kept
        ):
            continue
        kept.append(i)
    return kept


def vectorize_instances(
    masks: np.ndarray,
    class_ids: np.ndarray,
    scores: np.ndarray,
    grid: BevGrid,
    *,
    backend: Backend = "potrace",
    score_threshold: float = 0.5,
    options: VectorizeOptions = VectorizeOptions(),
    instance_attrs: Sequence[Mapping[str, str]] | None = None,
) -> list[MapElement]:
    """Vectorize instance masks (Algorithm 2).

    masks: bool [K, H, W] with (H, W) == grid.shape; class_ids: int [K] (0 divider,
    1 ped_crossing, 2 boundary); scores: float [K]. Instances with score <= score_threshold are
    skipped. Returns MapElements in ego-frame metres with the instance's score (a boundary
    instance may give several polylines, a degenerate mask none): dividers and crossings in
    instance order, then the boundaries.

    instance_attrs: per instance, attrs its elements carry (TileInstances.query_attrs), with
    `PIECES` added: how many elements its instance was traced into (pinched boundary pieces
    joined into one instance carry the first piece's attrs).
    """
    masks = np.asarray(masks)
    class_ids = np.asarray(class_ids).reshape(-1)
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    if masks.ndim != 3 or masks.shape[1:] != grid.shape:
        raise ValueError(
            f"masks must be [K, {grid.rows}, {grid.cols}] for {grid}, got shape {masks.shape}"
        )
    if not (len(class_ids) == len(scores) == len(masks)):
        raise ValueError(
            f"masks, class_ids and scores disagree on K: {len(masks)}, {len(class_ids)}, {len(scores)}"
        )
    if instance_attrs is not None and len(instance_attrs) != len(masks):
        raise ValueError(
            f"instance_attrs has {len(instance_attrs)} entries for {len(masks)} instances"
        )
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; expected one of {BACKENDS}")
    bad = [int(c) for c in class_ids if int(c) not in range(NUM_CLASSES)]
    if bad:
        raise ValueError(f"class_ids must be in 0..{NUM_CLASSES - 1}, got {bad}")
    masks = masks.astype(bool, copy=False)

    elements: list[MapElement] = []
    source: list[int] = []  # each element's instance
    boundaries: list[tuple[int, float, np.ndarray]] = []
    active = [int(k) for k in np.nonzero(scores > score_threshold)[0]]
    # boundary instances after re-joining pinched pieces: k -> (mask, score)
    bnd = {k: (masks[k], float(scores[k])) for k in active if int(class_ids[k]) == BOUNDARY}
    if options.boundary_nms_overlap > 0 and len(bnd) > 1:
        keys = list(bnd)
        kept = mask_nms(
            [bnd[k][0] for k in keys], [bnd[k][1] for k in keys], options.boundary_nms_overlap
        )
        bnd = {keys[i]: bnd[keys[i]] for i in kept}
    if options.merge_pinched and len(bnd) > 1:
        keys = list(bnd)
        for members, merged in merge_pinched([bnd[k][0] for k in keys]):
            score = max(bnd[keys[i]][1] for i in members)
            for i in members[1:]:
                bnd.pop(keys[i])
            bnd[keys[members[0]]] = (merged, score)
    active = [k for k in active if int(class_ids[k]) != BOUNDARY or k in bnd]
    regions = [
        k
        for k, (m, _) in bnd.items()
        if options.boundary_rule != "line" and not is_line_mask(m, options.line_max_halfwidth_px)
    ]
    labels = None
    if options.split_at_junctions and len(regions) > 1:
        labels = np.full(grid.shape, -1, dtype=np.int64)
        for k in regions:
            labels[bnd[k][0]] = k
    crossings = None  # the barrier of divider_cut_at_crossings
    if options.divider_cut_at_crossings:
        ped = [k for k in active if int(class_ids[k]) == PED_CROSSING]
        crossings = masks[ped].any(axis=0) if ped else None
    for k in active:
        mask, cls, score = masks[k], int(class_ids[k]), float(scores[k])
        if k in bnd:
            mask, score = bnd[k]
        if cls == DIVIDER:
            for line in mask_centerlines_px(
                mask,
                min_fragment_px=options.min_divider_fragment_px,
                smooth_passes=options.centerline_smooth_passes,
                simplify_px=options.centerline_simplify_px,
                max_gap_px=options.divider_max_gap_m / grid.resolution_m,
                barrier=crossings,
                min_branch_px=options.divider_min_branch_m / grid.resolution_m,
            ):
                line = without_self_crossings(line)
                elements.append(MapElement(DIVIDER, grid.to_m(line), score=score))
                source.append(k)
        elif cls == PED_CROSSING:
            ring = crossing_polygon_px(mask, backend=backend, options=options)
            if ring is not None and len(ring) >= 3:
                elements.append(MapElement(PED_CROSSING, grid.to_m(ring), score=score))
                source.append(k)
        else:
            assert cls == BOUNDARY
            if k not in regions:
                line = mask_centerline_px(
                    mask,
                    min_fragment_px=options.min_divider_fragment_px,
                    smooth_passes=options.centerline_smooth_passes,
                    simplify_px=options.centerline_simplify_px,
                )
                lines = [] if line is None else [line]
            else:
                lines = boundary_polylines_px(
                    mask, backend=backend, options=options, labels=labels, self_label=k
                )
            for line in lines:
                boundaries.append((k, score, without_self_crossings(line)))
    if options.dedup_boundary_px > 0 and len(boundaries) > 1:
        kept_ids = {id(p) for _, _, p in _dedup(boundaries, options.dedup_boundary_px)}
        boundaries = [b for b in boundaries if id(b[2]) in kept_ids]
    for k, score, p in boundaries:
        points = grid.to_m(p)
        if options.boundary_full_score_m > 0:
            score *= min(1.0, polyline_length_m(points) / options.boundary_full_score_m)
        elements.append(MapElement(BOUNDARY, points, score=score))
        source.append(k)
    if instance_attrs is None:
        return elements
    pieces = Counter(source)
    return [
        replace(e, attrs={**e.attrs, **instance_attrs[k], PIECES: str(pieces[k])})
        for e, k in zip(elements, source, strict=True)
    ]
