"""Chamfer AP and mask IoU: the worked case, one hand-computed case per rule, properties."""

from __future__ import annotations

import numpy as np
import pytest
from ap_cases import cd, line, rect, worked_case
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import cdist
from shapely.geometry import LineString

from autolabel.elements import MapElement
from autolabel.grid import BOUNDARY, DIVIDER, PED_CROSSING
from autolabel.metrics import (
    ap_row_cells,
    average_precision,
    buffers_intersect,
    chamfer_ap,
    chamfer_matrix,
    class_mask_iou,
    greedy_tp,
    ordered_vertices,
    resample_elements,
    resample_polylines,
)
from autolabel.metrics_reference import reference_chamfer_ap

# ------------------------------------------------------------------ building blocks


def test_resample_matches_shapely_interpolate_and_is_even():
    pts = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 10.0], [-2.0, 10.0]])
    out = resample_polylines([pts], np.array([False]), num_points=100)[0]
    ls = LineString(pts)
    ref = np.array([ls.interpolate(d).coords[0] for d in np.linspace(0, ls.length, 100)])
    assert np.abs(out - ref).max() < 1e-9  # MapTR's order: as written
    canon = resample_polylines([pts], np.array([False]), num_points=100, canonical_order=True)[0]
    # canonical order: a polyline runs from its lexicographically smaller end, here (-2, 10)
    assert np.abs(canon - ref[::-1]).max() < 1e-9
    # chord lengths are equal except where a chord cuts a corner
    chords = np.hypot(*np.diff(out, axis=0).T)
    assert np.median(chords) == pytest.approx(ls.length / 99, rel=1e-9)


SQUARE = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])


def test_ring_sampled_from_its_first_vertex_unless_canonical():
    """MapTR samples a ring from the vertex the file starts at: the same square started at its
    opposite corner lands its samples half a spacing off (CD 0.080 m); the canonical order
    restarts both at (0, 0), counter-clockwise, and they coincide."""
    gt = MapElement(PED_CROSSING, SQUARE)
    moved = MapElement(PED_CROSSING, np.roll(SQUARE[::-1], -1, axis=0), score=0.9)
    a, b = resample_elements([gt, moved])
    assert a[0] == pytest.approx(SQUARE[0]) and b[0] == pytest.approx(SQUARE[2])
    assert b[1] - b[0] == pytest.approx([0.0, -16 / 99])  # clockwise, as written
    assert cd(gt, moved) == pytest.approx(0.0803347, abs=1e-6)
    a, b = resample_elements([gt, moved], canonical_order=True)
    assert np.abs(a - b).max() < 1e-12 and a[0] == pytest.approx(SQUARE[0])
    # at a 0.05 m threshold the prediction is a FP in MapTR's order and a TP in the canonical
    pred, gts = {"s": [moved]}, {"s": [gt]}
    for canonical, expected in ((False, 0.0), (True, 1.0)):
        fast = chamfer_ap(pred, gts, threshold_sets=[(0.05,)], canonical_order=canonical)
        ref = reference_chamfer_ap(pred, gts, thresholds=(0.05,), canonical_order=canonical)
        assert fast.ap["ped_crossing"] == ref["ped_crossing"] == {0.05: expected}
        assert fast.to_dict()["options"]["canonical_order"] is canonical


def test_polygon_resampled_as_closed_ring():
    ring = resample_elements([rect(0, 0, 4, 2)], num_points=13)[0]
    assert np.allclose(ring[0], ring[-1])
    perimeter = np.hypot(*np.diff(ring, axis=0).T).sum()
    assert perimeter == pytest.approx(
        12.0, abs=1e-9
    )  # all 12 samples fall on the ring's corners/edges


def test_chamfer_matches_brute_force():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(3, 40, 2)), rng.normal(size=(4, 25, 2)) + 1.0
    mat = chamfer_matrix(a, b)
    for i in range(3):
        for j in range(4):
            d = cdist(a[i], b[j])
            assert mat[i, j] == pytest.approx(0.5 * (d.min(1).mean() + d.min(0).mean()), abs=1e-12)
    assert cd(line(0.0), line(0.8)) == pytest.approx(0.8, abs=1e-12)


def test_voc_area_by_hand():
    # TP, FP, TP with 2 GT: mrec [0,.5,.5,1,1], mpre made non-increasing -> 0.5*1 + 0.5*2/3
    assert average_precision(np.array([True, False, True]), 2) == pytest.approx(0.5 + 1 / 3)
    assert average_precision(np.array([False, True]), 1) == pytest.approx(0.5)
    assert average_precision(np.array([], dtype=bool), 3) == 0.0
    assert average_precision(np.array([False]), 0) == 0.0  # no GT: recall stays 0 (MapTR)
    with pytest.raises(ValueError, match="true positives"):
        average_precision(np.array([True]), 0)


# ------------------------------------------------------------------ the worked case


def test_worked_case_geometry_has_the_stated_distances():
    pred, gt = worked_case()
    p, g = pred["s0"], gt["s0"]
    assert [
        round(cd(a, b), 3) for a, b in [(p[0], g[0]), (p[1], g[0]), (p[2], g[1]), (p[3], g[2])]
    ] == [
        0.8,
        0.3,
        0.697,
        1.199,
    ]


def test_worked_case_map():
    pred, gt = worked_case()
    res = chamfer_ap(pred, gt)
    assert res.ap["divider"] == {0.2: 0.0, 0.5: 0.5, 1.0: 1.0, 1.5: 1.0}
    assert res.ap["ped_crossing"] == {0.2: 0.0, 0.5: 0.0, 1.0: 1.0, 1.5: 1.0}
    assert res.ap["boundary"] == {0.2: 0.0, 0.5: 0.0, 1.0: 0.0, 1.5: 1.0}
    assert res.mean_ap((0.5, 1.0, 1.5)) == pytest.approx(0.611, abs=5e-4)
    assert res.mean_ap((0.2, 0.5, 1.0)) == pytest.approx(0.278, abs=5e-4)
    for canonical in (False, True):
        ref = reference_chamfer_ap(
            pred, gt, thresholds=(0.2, 0.5, 1.0, 1.5), canonical_order=canonical
        )
        assert ref == res.ap == chamfer_ap(pred, gt, canonical_order=canonical).ap


# ------------------------------------------------------------------ one case per rule


def ap_at(pred: dict, gt: dict, t: float, cls: str = "divider", **kw) -> float:
    return chamfer_ap(pred, gt, threshold_sets=[(t,)], **kw).ap[cls][t]


def test_duplicate_prediction_is_a_false_positive():
    gt = {"s": [line(0.0), line(5.0)]}
    pred = {"s": [line(0.1, score=0.9), line(0.05, score=0.8), line(5.1, score=0.7)]}
    # TP, FP (GT taken), TP -> AP = 0.5 * 1 + 0.5 * 2/3
    assert ap_at(pred, gt, 0.5) == pytest.approx(0.5 + 1 / 3)


def test_gt_without_prediction_caps_recall():
    gt = {"s": [line(0.0), line(5.0)]}
    assert ap_at({"s": [line(0.0, score=0.9)]}, gt, 0.5) == pytest.approx(0.5)
    assert ap_at({}, gt, 0.5) == 0.0


def test_prediction_in_frame_without_gt_is_a_false_positive():
    gt = {"a": [line(0.0)], "b": []}
    pred = {"a": [line(0.0, score=0.5)], "b": [line(0.0, score=0.9)]}
    assert ap_at(pred, gt, 0.5) == pytest.approx(0.5)  # FP ranked first, then TP
    gt_missing = {"a": [line(0.0)]}  # a sample absent from GT has no GT
    assert ap_at(pred, gt_missing, 0.5) == pytest.approx(0.5)


def test_no_fallback_to_the_second_nearest_gt():
    g1, g2 = line(0.0), line(0.6)
    p1, p2 = line(-0.1, score=0.9), line(0.2, score=0.8)  # p2: CD 0.2 to g1, 0.4 to g2
    assert cd(p2, g1) == pytest.approx(0.2) and cd(p2, g2) == pytest.approx(0.4)
    # p1 takes g1; p2's nearest is g1 (taken) -> FP although g2 is within 0.5
    assert ap_at({"s": [p1, p2]}, {"s": [g1, g2]}, 0.5) == pytest.approx(0.5)


def test_score_order_decides_who_takes_the_gt():
    g = line(0.0)
    far, near = line(0.4, score=0.9), line(0.1, score=0.8)
    tp = greedy_tp(np.array([0.9, 0.8]), np.array([0, 0]), np.array([0.4, 0.1]), 0.5)
    assert tp.tolist() == [True, False]  # the higher score wins, not the closer one
    assert ap_at({"s": [far, near]}, {"s": [g]}, 0.5) == 1.0
    assert ap_at({"s": [far, near]}, {"s": [g]}, 0.2) == pytest.approx(0.5)


def test_buffer_prefilter_drops_pairs_whose_flat_buffers_miss():
    # collinear, end to end with a 0.1 m gap: CD 0.3, but flat-capped buffers do not meet
    gt = {"s": [MapElement(DIVIDER, [[0.0, 0.0], [0.4, 0.0]])]}
    pred = {"s": [MapElement(DIVIDER, [[0.5, 0.0], [0.9, 0.0]], score=0.9)]}
    assert cd(pred["s"][0], gt["s"][0]) == pytest.approx(0.3, abs=1e-9)
    assert ap_at(pred, gt, 0.5) == 0.0
    assert ap_at(pred, gt, 0.5, buffer_prefilter=False) == 1.0
    ra, rb = resample_elements([pred["s"][0], gt["s"][0]])
    assert not buffers_intersect(ra[None], rb[None])[0]
    # side by side at the same CD, the buffers meet
    side = {"s": [MapElement(DIVIDER, [[0.0, 0.3], [0.4, 0.3]], score=0.9)]}
    assert ap_at(side, gt, 0.5) == 1.0


def test_class_without_gt_scores_zero_and_counts_are_reported():
    res = chamfer_ap({"s": [line(0.0, score=0.5)]}, {"s": [line(0.0)]})
    assert res.ap["ped_crossing"][0.5] == 0.0
    assert res.num_gt == {"divider": 1, "ped_crossing": 0, "boundary": 0}
    assert res.to_dict()["mAP"]["0.5,1.0,1.5"] == pytest.approx(1 / 3)  # MapTR's figure
    # a subset lacking classes (one log) also gets the mean over the classes it holds
    assert res.to_dict()["mAP_classes_with_gt"]["0.5,1.0,1.5"] == pytest.approx(1.0)
    maps, cls = ap_row_cells(res.to_dict(), ["0.5,1.0,1.5"])
    assert maps == ["1.000*"] and cls == "1.000 /   -   /   -  "
    # with every class present the row is MapTR's mAP, unmarked
    held = [
        MapElement(c, [[0.0, 0.0], [4.0, 0.0], [4.0, 3.0]])
        for c in (DIVIDER, PED_CROSSING, BOUNDARY)
    ]
    full = chamfer_ap({"s": [line(0.0, score=0.5)]}, {"s": held}).to_dict()
    assert ap_row_cells(full, ["0.5,1.0,1.5"])[0] == [f"{full['mAP']['0.5,1.0,1.5']:.3f} "]


def test_bad_thresholds_rejected():
    with pytest.raises(ValueError, match="positive"):
        chamfer_ap({}, {}, threshold_sets=[(0.5, -1.0)])


# ------------------------------------------------------------------ properties

coord = st.floats(-14.0, 14.0, allow_nan=False)


@st.composite
def elements(draw, cls: int) -> MapElement:
    n = draw(st.integers(3 if cls == PED_CROSSING else 2, 6))
    pts = np.array(draw(st.lists(st.tuples(coord, coord), min_size=n, max_size=n)))
    assume(np.hypot(*np.diff(pts, axis=0).T).min() > 0.5)
    if cls == PED_CROSSING:
        # the canonical ring order is defined for distinct vertices and a nonzero area: a ring
        # through one point twice, or a flat one, has no unique start vertex or direction
        gaps = np.hypot(*(pts[:, None] - pts[None]).transpose(2, 0, 1))
        assume(gaps[np.triu_indices(n, 1)].min() > 0.5)
        x, y = pts.T
        assume(abs(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)) > 2.0)
    return MapElement(cls, pts, score=draw(st.floats(0.01, 1.0)))


@st.composite
def frames(draw) -> dict:
    out = {}
    for f in range(draw(st.integers(1, 3))):
        out[f"f{f}"] = [
            draw(elements(c))
            for c in (DIVIDER, PED_CROSSING, BOUNDARY)
            for _ in range(draw(st.integers(1, 3)))
        ]
    return out


def _noisy(samples: dict, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    return {
        tok: [
            MapElement(
                e.class_id, e.points + rng.normal(0, 0.3, e.points.shape), score=float(rng.random())
            )
            for e in els
        ]
        for tok, els in samples.items()
    }


SETTINGS = settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


@SETTINGS
@given(frames())
def test_gt_against_itself_scores_one(gt):
    # distinct elements only: two identical GTs would tie, and a tie goes to one of them
    for els in gt.values():
        keys = {resample_elements([e])[0].round(6).tobytes() for e in els}
        assume(len(keys) == len(els))
    res = chamfer_ap(gt, gt)
    assert all(v == pytest.approx(1.0) for per in res.ap.values() for v in per.values())


@SETTINGS
@given(frames(), st.integers(0, 10_000), st.integers(0, 5))
def test_reversal_and_start_vertex_change_nothing(gt, seed, shift):
    pred = _noisy(gt, seed)

    def permute(e: MapElement) -> MapElement:
        if e.is_polygon:
            ring = np.roll(e.points, shift % len(e.points), axis=0)
            return e.with_points(ring[::-1] if shift % 2 else ring)
        return e.with_points(e.points[::-1])

    moved_pred = {t: [permute(e) for e in els] for t, els in pred.items()}
    moved_gt = {t: [permute(e) for e in els] for t, els in gt.items()}
    assert (
        chamfer_ap(moved_pred, moved_gt, canonical_order=True).ap
        == chamfer_ap(pred, gt, canonical_order=True).ap
    )


def _restarted(samples: dict) -> dict:
    """Every element rewritten in the canonical vertex order (rings without the closing vertex)."""
    out = {}
    for tok, els in samples.items():
        verts, counts = ordered_vertices(
            [e.points for e in els], np.array([e.is_polygon for e in els]), canonical_order=True
        )
        ends = np.cumsum(counts)
        out[tok] = [
            e.with_points(verts[end - n : end - 1 if e.is_polygon else end])
            for e, n, end in zip(els, counts, ends, strict=True)
        ]
    return out


@SETTINGS
@given(frames(), st.integers(0, 10_000))
def test_canonical_order_is_maptrs_order_on_restarted_rings(gt, seed):
    # the two orders differ only in where the samples start: on files already written in the
    # canonical order, MapTR's order gives the canonical figures exactly
    pred = _noisy(gt, seed)
    assert (
        chamfer_ap(_restarted(pred), _restarted(gt)).ap
        == chamfer_ap(pred, gt, canonical_order=True).ap
    )


@SETTINGS
@given(
    frames(),
    st.integers(0, 10_000),
    elements(DIVIDER),
    st.sampled_from([DIVIDER, PED_CROSSING, BOUNDARY]),
)
def test_lowest_score_prediction_never_lowers_ap_and_a_false_one_changes_nothing(
    gt, seed, extra, cls
):
    # A prediction ranked last adds one point at the end of the precision-recall curve: a TP
    # there raises AP (it may find a GT the others missed: the earlier form of this test,
    # "a low-score FP never raises AP", failed on such a case), an FP leaves it as it was.
    pred = _noisy(gt, seed)
    low = min(e.score for els in pred.values() for e in els) / 2
    pts = extra.points if cls != PED_CROSSING else np.vstack([extra.points, extra.points[:1] + 1.0])
    before = chamfer_ap(pred, gt).ap
    near = MapElement(cls, pts, score=low)
    far = MapElement(cls, pts + 1000.0, score=low)  # no GT within any threshold: a sure FP
    after_near = chamfer_ap({**pred, "f0": [*pred["f0"], near]}, gt).ap
    after_far = chamfer_ap({**pred, "f0": [*pred["f0"], far]}, gt).ap
    for c in before:
        for t in before[c]:
            assert after_near[c][t] >= before[c][t] - 1e-12
            assert after_far[c][t] == pytest.approx(before[c][t], abs=1e-12)


@settings(
    max_examples=15,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
@given(frames(), st.integers(0, 10_000), st.booleans(), st.booleans())
def test_vectorised_equals_per_pair_reference(gt, seed, prefilter, canonical):
    pred = _noisy(gt, seed)
    fast = chamfer_ap(pred, gt, buffer_prefilter=prefilter, canonical_order=canonical).ap
    ref = reference_chamfer_ap(
        pred,
        gt,
        thresholds=(0.2, 0.5, 1.0, 1.5),
        buffer_prefilter=prefilter,
        canonical_order=canonical,
    )
    for c in ref:
        for t in ref[c]:
            assert fast[c][t] == pytest.approx(ref[c][t], abs=1e-12)


# ------------------------------------------------------------------ mask IoU


def test_mask_iou_accumulates_over_the_dataset():
    a = np.zeros((3, 4, 4), bool)
    b = np.zeros((3, 4, 4), bool)
    a[0, :2] = True  # 8 px predicted
    b[0, :1] = True  # 4 px GT, inside
    c = np.zeros((3, 4, 4), bool)
    d = np.zeros((3, 4, 4), bool)
    d[0, 3, 3] = True  # a missed pixel in the second sample
    iou = class_mask_iou([(a, b), (c, d)])
    # dataset level: (4 + 0) / (8 + 1); the mean of per-sample IoUs would be (0.5 + 0) / 2
    assert iou[0] == pytest.approx(4 / 9)
    assert np.isnan(iou[1]) and np.isnan(iou[2])
    with pytest.raises(ValueError, match="C, H, W"):
        class_mask_iou([(a[0], b[0])])


def test_a_tie_between_identical_gts_goes_to_the_lower_index():
    """Two identical GT crossings: every prediction's nearest is the first, in the fast path
    as in the reference, although their CDs are computed a rounding apart."""
    ring = [[-1.0, 0.0], [0.0, 3.0], [0.0, 2.0], [0.0, 0.0], [0.0, 1.0], [1.0, 0.0]]
    gt = {"f0": [MapElement(PED_CROSSING, ring), MapElement(PED_CROSSING, ring)]}
    pred = _noisy(gt, 0)
    fast = chamfer_ap(pred, gt, buffer_prefilter=False).ap
    ref = reference_chamfer_ap(pred, gt, thresholds=(0.2, 0.5, 1.0, 1.5), buffer_prefilter=False)
    assert fast["ped_crossing"] == pytest.approx(ref["ped_crossing"], abs=1e-12)
