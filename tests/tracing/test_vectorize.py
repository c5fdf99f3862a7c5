"""Per-class vectorization rules (Algorithm 2) on masks drawn here with cv2, both backends."""

from __future__ import annotations

import importlib.util

import cv2
import numpy as np
import pytest
import shapely

from autolabel.elements import MapElement, VectorMap, clip_to_patch
from autolabel.grid import BOUNDARY, DIVIDER, PED_CROSSING, BevGrid
from autolabel.raster import rasterize_instances
from autolabel.tracing.centerline import mask_centerline_px, mask_centerlines_px
from autolabel.tracing.curb import curb_runs_px, densify_ring
from autolabel.tracing.pinch import merge_pinched
from autolabel.tracing.vectorize import (
    PIECES,
    VectorizeOptions,
    boundary_polylines_px,
    crossing_polygon_px,
    vectorize_instances,
)

GRID = BevGrid()  # 200 x 100 at 0.3 m/px
HAS_POTRACE = importlib.util.find_spec("autolabel.tracing.potrace") is not None
# The OpenCV baseline's staircase contour (approxPolyDP, 1 px) is looser than Potrace's curve.
CURB_TOL_PX = {"potrace": 0.5, "opencv": 0.75}
CROSSING_IOU = {"potrace": 0.95, "opencv": 0.93}
BACKENDS = [
    pytest.param(
        "potrace",
        marks=pytest.mark.skipif(not HAS_POTRACE, reason="autolabel.tracing.potrace not landed"),
    ),
    "opencv",
]


def _line_mask(points_px: np.ndarray, thickness: int = 2, shape=GRID.shape) -> np.ndarray:
    """A thin polyline drawn through pixel-corner coordinates (u, v)."""
    m = np.zeros(shape, np.uint8)
    pts = np.round((np.asarray(points_px) - 0.5) * 16).astype(np.int32)
    cv2.polylines(m, [pts], False, 1, thickness, lineType=cv2.LINE_8, shift=4)
    return m > 0


def _polygon_mask(corners_px: np.ndarray, shape=GRID.shape) -> np.ndarray:
    """The pixels whose centres lie inside a polygon given in pixel-corner coordinates."""
    v, u = np.mgrid[0 : shape[0], 0 : shape[1]] + 0.5
    return shapely.contains_xy(shapely.Polygon(corners_px), u, v)


def _mean_dist_px(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric mean distance between two polylines (px), as Chamfer: both ways, densified."""
    la, lb = shapely.LineString(a), shapely.LineString(b)
    da = shapely.distance(
        shapely.points(np.asarray(shapely.segmentize(la, 0.25).coords)), lb
    ).mean()
    db = shapely.distance(
        shapely.points(np.asarray(shapely.segmentize(lb, 0.25).coords)), la
    ).mean()
    return float(0.5 * (da + db))


def _regions(lines_px: list[np.ndarray], shape=GRID.shape) -> list[np.ndarray]:
    """Algorithm 1 for boundaries, minimally: 4-connected domains not covered by the lines,
    minus the one holding the ego cell."""
    canvas = np.zeros(shape, np.uint8)
    for p in lines_px:
        canvas |= _line_mask(p, thickness=1, shape=shape)
    n, labels = cv2.connectedComponents((canvas == 0).astype(np.uint8), connectivity=4)
    r, c = GRID.ego_px()
    return [labels == i for i in range(1, n) if i != labels[r, c]]


# ---------------------------------------------------------------- divider
CURVE = np.array(
    [[20.0 + 40 * np.sin(t), 10.0 + 180 * t / np.pi] for t in np.linspace(0, np.pi, 60)]
)


@pytest.mark.parametrize("thickness", [1, 2, 3])
def test_divider_centerline_within_half_pixel(thickness):
    line = mask_centerline_px(_line_mask(CURVE, thickness))
    assert line is not None
    assert _mean_dist_px(line, CURVE) < 0.5
    # full length: both ends within 1.5 px of the drawn ends (either direction)
    ends = sorted([line[0], line[-1]], key=lambda p: p[1])
    assert np.hypot(*(ends[0] - CURVE[0])) < 1.5 and np.hypot(*(ends[1] - CURVE[-1])) < 1.5


@pytest.mark.parametrize("angle_deg", [0, 17, 45, 71])
def test_algorithm1_divider_masks_come_back_at_full_length(angle_deg):
    # raster.py draws dividers 1 px wide and 4-connected: a diagonal is a 2-px staircase, which
    # skimage's `skeletonize` eats from one end (a failure found by the oracle benchmark)
    t = np.deg2rad(angle_deg)
    # (offset 0.05 m: a line exactly on a pixel edge is drawn half a pixel to either side)
    truth_m = (
        np.array([[-20 * np.cos(t), -10 * np.sin(t)], [20 * np.cos(t), 10 * np.sin(t)]]) + 0.05
    )
    inst = rasterize_instances(VectorMap((MapElement(DIVIDER, truth_m),), frame="ego"), GRID)
    (el,) = vectorize_instances(inst.masks, inst.class_ids, [1.0], GRID)
    assert _mean_dist_px(GRID.to_px(el.points), GRID.to_px(truth_m)) < 0.5
    assert el.length_m() == pytest.approx(np.hypot(*(truth_m[1] - truth_m[0])), abs=0.5)


def test_broken_divider_is_chained_into_one_line():
    mask = _line_mask(CURVE, 2)
    # break it into four fragments (prediction-like gaps of 3-6 px)
    mask[50:54] = False
    mask[95:101] = False
    mask[140:143] = False
    line = mask_centerline_px(mask)
    assert _mean_dist_px(line, CURVE) < 0.5
    assert shapely.LineString(line).length > 0.95 * shapely.LineString(CURVE).length


def test_divider_pieces_far_apart_are_separate_lines():
    # one mask holding two lane lines 12 m apart along the road (a prediction covering both)
    a = np.array([[30.0, 10.0], [30.0, 60.0]])
    b = np.array([[60.0, 100.0], [60.0, 190.0]])
    mask = _line_mask(a, 2) | _line_mask(b, 2)
    lines = mask_centerlines_px(mask, max_gap_px=30)
    assert len(lines) == 2
    assert _mean_dist_px(lines[0], b) < 0.75 and _mean_dist_px(lines[1], a) < 0.75  # longest first
    # within the gap, or with no limit (mask_centerline_px), one chained line
    assert len(mask_centerlines_px(mask, max_gap_px=60)) == 1
    assert len(mask_centerline_px(mask)) > 2
    out = vectorize_instances(mask[None], [DIVIDER], [0.8], GRID)  # default: 9 m = 30 px
    assert len(out) == 2 and all(e.score == pytest.approx(0.8) for e in out)
    assert all(PIECES not in e.attrs for e in out)  # no instance attrs asked for


def test_instance_attrs_follow_each_instance_into_its_elements():
    """Each element carries its instance's attrs and how many elements that instance gave."""
    a = np.array([[30.0, 10.0], [30.0, 60.0]])
    b = np.array([[60.0, 100.0], [60.0, 190.0]])
    two = _line_mask(a, 2) | _line_mask(b, 2)  # one divider instance in two pieces
    one = _line_mask(np.array([[85.0, 20.0], [85.0, 180.0]]), 2)
    attrs = [{"class_prob": "0.9"}, {"class_prob": "0.7"}]
    out = vectorize_instances(
        np.stack([two, one]), [DIVIDER] * 2, [0.8, 0.6], GRID, instance_attrs=attrs
    )
    got = sorted((e.attrs["class_prob"], e.attrs[PIECES], round(e.score, 2)) for e in out)
    assert got == [("0.7", "1", 0.6), ("0.9", "2", 0.8), ("0.9", "2", 0.8)]
    with pytest.raises(ValueError, match="instance_attrs has 1 entries for 2 instances"):
        vectorize_instances(
            np.stack([two, one]), [DIVIDER] * 2, [0.8, 0.6], GRID, instance_attrs=attrs[:1]
        )


def test_divider_through_a_crossing_is_cut_there_when_asked():
    # a divider mask running straight through a crossing (our simulated GT ends it there)
    line = np.array([[50.0, 5.0], [50.0, 195.0]])
    crossing = _polygon_mask(np.array([[10.0, 90.0], [90.0, 90.0], [90.0, 110.0], [10.0, 110.0]]))
    masks = np.stack([_line_mask(line, 2), crossing])
    cut = VectorizeOptions(divider_cut_at_crossings=True)
    out = vectorize_instances(masks, [DIVIDER, PED_CROSSING], [0.9, 0.9], GRID, options=cut)
    divs = [GRID.to_px(e.points) for e in out if e.class_id == DIVIDER]
    assert len(divs) == 2
    for d in divs:
        v = d[:, 1]
        assert v.max() <= 90.5 or v.min() >= 109.5  # each piece stays off the crossing
        assert np.ptp(v) > 80  # and reaches from its end of the line to the crossing
    # by default (3 % of the AV2 GT dividers run on through crossings) it stays one line,
    # and with the option but no crossing too
    kept = vectorize_instances(masks, [DIVIDER, PED_CROSSING], [0.9, 0.9], GRID)
    assert sum(e.class_id == DIVIDER for e in kept) == 1
    assert len(vectorize_instances(masks[:1], [DIVIDER], [0.9], GRID, options=cut)) == 1


def test_hairpin_divider_keeps_both_arms():
    # a U-turn: splitting the outline loop at its farthest point pair would cut across it
    t = np.linspace(0, np.pi, 40)
    hairpin = np.vstack(
        [
            np.c_[np.full(30, 30.0), np.linspace(180, 60, 30)],
            np.c_[50 - 20 * np.cos(t), 60 - 20 * np.sin(t)],
            np.c_[np.full(30, 70.0), np.linspace(60, 180, 30)],
        ]
    )
    line = mask_centerline_px(_line_mask(hairpin, 2))
    assert _mean_dist_px(line, hairpin) < 0.5
    assert shapely.LineString(line).length > 0.95 * shapely.LineString(hairpin).length


def test_ring_divider_is_walked_round_not_cut():
    t = np.linspace(0, 2 * np.pi, 120)
    ring = np.c_[50 + 30 * np.cos(t), 100 + 30 * np.sin(t)]
    line = mask_centerline_px(_line_mask(ring, 2))
    assert np.allclose(line[0], line[-1])
    assert shapely.LineString(line).length == pytest.approx(2 * np.pi * 30, rel=0.03)


def test_divider_touching_the_edge_reaches_it():
    line_px = np.array([[50.0, 0.0], [50.0, 120.0]])
    out = vectorize_instances(_line_mask(line_px)[None], [DIVIDER], [0.9], GRID)[0]
    # ego metres: row 0 is x = +30 m
    assert out.points[:, 0].max() == pytest.approx(30.0, abs=1e-9)
    assert out.score == pytest.approx(0.9)


# ---------------------------------------------------------------- boundary
@pytest.mark.parametrize("backend", BACKENDS)
def test_curb_region_gives_the_curb_at_full_length(backend):
    # a curb crossing the patch diagonally: the region beyond it touches three image edges
    curb = np.array([[70.0, 0.0], [85.0, 100.0], [95.0, 200.0]])
    (region,) = _regions([curb])
    (line,) = boundary_polylines_px(region, backend=backend)
    assert _mean_dist_px(line, curb) < CURB_TOL_PX[backend]
    assert shapely.LineString(line).length == pytest.approx(
        shapely.LineString(curb).length, abs=1.5
    )
    # both ends are on the image edges (top and bottom rows)
    assert sorted([line[0][1], line[-1][1]]) == pytest.approx([0.0, 200.0], abs=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_median_gives_two_curbs(backend):
    left, right = np.array([[20.3, 0.0], [25.3, 200.0]]), np.array([[27.3, 0.0], [32.3, 200.0]])
    regions = _regions([left, right])
    median = [r for r in regions if r[100, 26]]
    assert len(median) == 1
    lines = boundary_polylines_px(median[0], backend=backend)
    assert len(lines) == 2
    for truth in (left, right):
        assert min(_mean_dist_px(line, truth) for line in lines) < CURB_TOL_PX[backend]


@pytest.mark.parametrize("backend", BACKENDS)
def test_curb_between_two_regions_is_emitted_once(backend):
    # two curbs; the region between them is not the ego road, so the inner curb bounds two
    # instances (Algorithm 1) and would be traced twice
    inner, outer = np.array([[20.3, 0.0], [20.3, 200.0]]), np.array([[8.6, 0.0], [8.6, 200.0]])
    regions = _regions([inner, outer])
    assert len(regions) == 2
    els = vectorize_instances(np.stack(regions), [BOUNDARY] * 2, [0.9, 0.8], GRID, backend=backend)
    assert len(els) == 2
    got = [GRID.to_px(e.points) for e in els]
    for truth in (inner, outer):
        assert min(_mean_dist_px(g, truth) for g in got) < CURB_TOL_PX[backend]
    none = vectorize_instances(
        np.stack(regions),
        [BOUNDARY] * 2,
        [0.9, 0.8],
        GRID,
        backend=backend,
        options=VectorizeOptions(dedup_boundary_px=0),
    )
    assert len(none) == 3


def test_boundary_nms_drops_a_second_query_painting_the_same_region():
    # two queries paint the region beyond one curb, the second one short of the bottom: its
    # outline gives a curb piece across the road that is not there, which the dedup keeps
    curb = np.array([[70.0, 0.0], [70.0, 200.0]])
    (region,) = _regions([curb])
    copy = region.copy()
    copy[150:] = False
    masks, classes, scores = np.stack([region, copy]), [BOUNDARY] * 2, [0.9, 0.8]
    both = vectorize_instances(
        masks, classes, scores, GRID, options=VectorizeOptions(boundary_nms_overlap=0)
    )
    assert len(both) > 1
    (line,) = vectorize_instances(masks, classes, scores, GRID)  # on by default (0.5)
    (alone,) = vectorize_instances(region[None], [BOUNDARY], [0.9], GRID)
    np.testing.assert_allclose(line.points, alone.points)
    assert line.score == pytest.approx(0.9)
    # regions that do not overlap are both kept
    left = np.zeros(GRID.shape, bool)
    left[:, :20] = True
    two = vectorize_instances(
        np.stack([region, left]),
        classes,
        scores,
        GRID,
        options=VectorizeOptions(boundary_nms_overlap=0.5),
    )
    assert {round(float(e.score), 2) for e in two} == {0.9, 0.8}


@pytest.mark.parametrize("backend", BACKENDS)
def test_curb_t_junction_splits_runs_where_the_neighbour_changes(backend):
    # a curb across the patch with a second curb meeting it from the front: the two regions
    # in front each run round the junction corner; the pieces are the three curb arms
    across, stem = np.array([[0.0, 60.3], [100.0, 60.3]]), np.array([[50.3, 0.0], [50.3, 60.3]])
    regions = _regions([across, stem])
    assert len(regions) == 2
    arms = [stem, np.array([[0.0, 60.3], [50.3, 60.3]]), np.array([[50.3, 60.3], [100.0, 60.3]])]
    els = vectorize_instances(np.stack(regions), [BOUNDARY] * 2, [0.9, 0.8], GRID, backend=backend)
    got = [GRID.to_px(e.points) for e in els]
    assert len(got) == 3  # the stem is traced by both regions and emitted once
    for arm in arms:
        assert min(_mean_dist_px(g, arm) for g in got) < CURB_TOL_PX[backend]
    whole = vectorize_instances(
        np.stack(regions),
        [BOUNDARY] * 2,
        [0.9, 0.8],
        GRID,
        backend=backend,
        options=VectorizeOptions(split_at_junctions=False),
    )
    assert len(whole) == 2  # each region's run goes round the corner: stem + half the curb


@pytest.mark.parametrize("backend", BACKENDS)
def test_two_islands_sharing_a_curb(backend):
    # two raised cells side by side in the road (a row of parking bays, Lanelet2): each cell's
    # outline is a closed loop; it splits only where its neighbour changes (not at its seam)
    u0, u1, um, v0, v1 = 20.3, 80.3, 50.3, 20.3, 60.3
    outline = np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1], [u0, v0]])
    shared = np.array([[um, v0], [um, v1]])
    regions = _regions([outline, shared])
    assert len(regions) == 2
    els = vectorize_instances(np.stack(regions), [BOUNDARY] * 2, [0.9, 0.8], GRID, backend=backend)
    got = [GRID.to_px(e.points) for e in els]
    assert len(got) == 3
    left = np.array([[um, v0], [u0, v0], [u0, v1], [um, v1]])
    right = np.array([[um, v0], [u1, v0], [u1, v1], [um, v1]])
    for truth in (shared, left, right):
        assert min(_mean_dist_px(g, truth) for g in got) < CURB_TOL_PX[backend]


def test_island_curb_is_a_closed_loop():
    ring = densify_ring(np.array([[30.0, 50.0], [60.0, 50.0], [60.0, 90.0], [30.0, 90.0]]), 1.0)
    (run,) = curb_runs_px(ring, GRID.shape)
    assert np.allclose(run[0], run[-1])


def test_curb_runs_drop_only_border_points():
    # a region in the top-left corner bounded by a diagonal curb: ring = two edges + the curb
    ring = np.array([[0.0, 0.0], [40.0, 0.0], [0.0, 80.0]])
    (run,) = curb_runs_px(ring, GRID.shape)
    # the restored ends are on the edges, within one densification step of the true corners
    assert run[0][1] == 0.0 and run[-1][0] == 0.0
    assert np.hypot(*(run[0] - [40.0, 0.0])) < 0.5 and np.hypot(*(run[-1] - [0.0, 80.0])) < 0.5
    assert shapely.LineString(run).length == pytest.approx(np.hypot(40, 80), abs=0.5)


# ---------------------------------------------------------------- ped_crossing
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("fit", ["auto", "rectangle", "trace"])
def test_rotated_crossing_keeps_four_corners(backend, fit):
    angle = np.deg2rad(27)
    c, s = np.cos(angle), np.sin(angle)
    half = np.array([[-12, -30], [12, -30], [12, 30], [-12, 30]], float)
    corners = half @ np.array([[c, s], [-s, c]]) + [50, 100]
    # exact pixel-centre coverage, and Algorithm 1's mask (fill + 1-px outline, ~0.5 px fatter)
    exact = crossing_polygon_px(
        _polygon_mask(corners),
        backend=backend,
        options=VectorizeOptions(crossing_fit=fit, crossing_offset_px=0.0),
    )
    gt = MapElement(PED_CROSSING, GRID.to_m(corners))
    inst = rasterize_instances(VectorMap((gt,), frame="ego"), GRID)
    (el,) = vectorize_instances(
        inst.masks,
        inst.class_ids,
        [1.0],
        GRID,
        backend=backend,
        options=VectorizeOptions(crossing_fit=fit),
    )
    for ring in (exact, GRID.to_px(el.points)):
        # each true corner has a polygon vertex within 1.5 px
        for corner in corners:
            assert np.hypot(*(ring - corner).T).min() < 1.5, (fit, corner)
        iou = (
            shapely.Polygon(ring).intersection(shapely.Polygon(corners)).area
            / shapely.Polygon(ring).union(shapely.Polygon(corners)).area
        )
        assert iou > CROSSING_IOU[backend]


@pytest.mark.parametrize("backend", BACKENDS)
def test_crossing_cut_by_the_patch_edge_keeps_that_side_on_the_edge(backend):
    # a crossing running off the left edge (y = +15 m): clip_to_patch cuts it there, so the GT
    # polygon has a side ON the edge; shrinking the traced polygon must not pull that side in
    gt = MapElement(PED_CROSSING, [[4.1, 10.05], [7.1, 10.05], [7.1, 20.0], [4.1, 20.0]])
    patch = clip_to_patch(VectorMap((gt,)), None, GRID)
    inst = rasterize_instances(patch, GRID)
    (el,) = vectorize_instances(inst.masks, inst.class_ids, [1.0], GRID, backend=backend)
    assert el.points[:, 1].max() == pytest.approx(15.0, abs=1e-9)
    truth = patch.elements[0].geometry()
    iou = el.geometry().intersection(truth).area / el.geometry().union(truth).area
    assert iou > 0.85


# ---------------------------------------------------------------- degenerate masks
def _degenerate() -> dict[str, np.ndarray]:
    h, w = GRID.shape
    single = np.zeros((h, w), bool)
    single[100, 50] = True
    border = np.zeros((h, w), bool)
    border[0, :] = border[-1, :] = border[:, 0] = border[:, -1] = True
    corner = np.zeros((h, w), bool)
    corner[0, :2] = True  # two pixels in a corner: both line ends snap towards one edge point
    return {
        "empty": np.zeros((h, w), bool),
        "full": np.ones((h, w), bool),
        "single": single,
        "border": border,
        "corner": corner,
    }


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("cls", [DIVIDER, PED_CROSSING, BOUNDARY])
def test_degenerate_masks_give_defined_results(backend, cls):
    cases = _degenerate()
    for name, mask in cases.items():
        els = vectorize_instances(mask[None], [cls], [1.0], GRID, backend=backend)
        for e in els:
            assert e.class_id == cls and np.all(np.isfinite(e.points))
            # a zero-length element has an empty buffer and can never match (MapTR pre-filter)
            assert e.length_m() > 0, name
        if name == "empty":
            assert els == []
        if cls == BOUNDARY and name == "full":
            assert els == []  # all of its outline is image edge: no curb
        if cls == DIVIDER and name == "single":
            assert len(els) == 1 and els[0].length_m() <= 2 * GRID.resolution_m


def test_score_threshold_and_validation():
    mask = _line_mask(CURVE)[None]
    assert vectorize_instances(mask, [DIVIDER], [0.5], GRID) == []  # strictly above
    assert len(vectorize_instances(mask, [DIVIDER], [0.51], GRID)) == 1
    assert len(vectorize_instances(mask, [DIVIDER], [0.3], GRID, score_threshold=0.2)) == 1
    with pytest.raises(ValueError, match="masks must be"):
        vectorize_instances(mask[:, :100], [DIVIDER], [1.0], GRID)
    with pytest.raises(ValueError, match="disagree on K"):
        vectorize_instances(mask, [DIVIDER, DIVIDER], [1.0], GRID)
    with pytest.raises(ValueError, match="class_ids"):
        vectorize_instances(mask, [7], [1.0], GRID)
    with pytest.raises(ValueError, match="backend"):
        vectorize_instances(mask, [DIVIDER], [1.0], GRID, backend="inkscape")
    empty = vectorize_instances(np.zeros((0, *GRID.shape), bool), [], [], GRID)
    assert empty == []


# ---------------------------------------------------------------- pinched regions
def test_pinched_median_pieces_are_rejoined():
    # a median strip one pixel wide inside its two curb lines, pinched shut (the lines touch)
    # at three places: Algorithm 1 gives four thin domains instead of one
    pieces = []
    for v0, v1 in ((0, 48), (50, 99), (101, 150), (152, 200)):
        m = np.zeros(GRID.shape, bool)
        m[v0:v1, 40] = True
        pieces.append(m)
    groups = merge_pinched(pieces)
    assert len(groups) == 1 and groups[0][0] == [0, 1, 2, 3]
    els = vectorize_instances(np.stack(pieces), [BOUNDARY] * 4, [0.9] * 4, GRID)
    assert len(els) == 1
    assert els[0].length_m() > 0.95 * GRID.x_max_m * 2
    alone = vectorize_instances(
        np.stack(pieces),
        [BOUNDARY] * 4,
        [0.9] * 4,
        GRID,
        options=VectorizeOptions(merge_pinched=False),
    )
    assert len(alone) == 4


def test_regions_along_a_curb_are_not_merged():
    # two thin strips either side of one curb line touch along the whole curb: not a pinch
    a = np.zeros(GRID.shape, bool)
    b = np.zeros(GRID.shape, bool)
    a[:, 38:40] = True
    b[:, 41:43] = True
    assert merge_pinched([a, b]) == []


def test_crossing_and_forking_dividers_split_at_branch_points_when_asked():
    """Fusion melts dividers that cross or fork (Karlsruhe's junctions) into one mask."""
    a = np.array([[20.0, 20.0], [80.0, 180.0]])  # (u, v) px
    b = np.array([[80.0, 20.0], [20.0, 180.0]])  # crosses a at (50, 100)
    x = _line_mask(a, 2) | _line_mask(b, 2)
    assert len(mask_centerlines_px(x)) == 1  # the default: one line
    lines = mask_centerlines_px(x, min_branch_px=10)
    assert len(lines) == 2
    for truth in (a, b):
        best = min(lines, key=lambda line: _mean_dist_px(line, truth))
        assert _mean_dist_px(best, truth) < 1.0
        assert shapely.LineString(best).length > 0.9 * shapely.LineString(truth).length
    # a fork: the stem joins the main line where it grows from it
    stem = np.array([[50.0, 100.0], [95.0, 100.0]])
    fork = _line_mask(np.array([[50.0, 10.0], [50.0, 190.0]]), 2) | _line_mask(stem, 2)
    lines = mask_centerlines_px(fork, min_branch_px=10)
    assert len(lines) == 2
    assert _mean_dist_px(lines[1], stem) < 1.0 and abs(lines[1][:, 0].min() - 50.0) < 2.0
    # spurs shorter than the branch length stay off
    spur = fork & ~(_line_mask(np.array([[58.0, 100.0], [95.0, 100.0]]), 2))
    assert len(mask_centerlines_px(spur, min_branch_px=10)) == 1
