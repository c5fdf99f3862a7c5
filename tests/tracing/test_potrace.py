"""Our Potrace (autolabel/tracing/potrace.py) against Debian's `potrace` program, plus the
defined results on degenerate masks and the API's conventions."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial import cKDTree

from autolabel.tracing.potrace import Curve, TracedPath, flatten, trace_bitmap
from tests.helpers.potrace_corpus import mask_corpus
from tests.helpers.potrace_oracle import compare, potrace_available, run_potrace

needs_potrace = pytest.mark.skipif(
    not potrace_available(), reason="Debian's `potrace` program is not installed (oracle)"
)

# The brief's bar. Measured on the 90-mask corpus: 88/90 with curve optimisation, 90/90
# without. The disagreements are exact ties between equal-penalty joins (symmetric shapes),
# which the two programs' rounding breaks differently (docs/TRACING.md).
MIN_AGREEMENT = 0.95


@pytest.fixture(scope="module")
def corpus() -> list[tuple[str, np.ndarray]]:
    return mask_corpus()


def _ring(curve: Curve) -> shapely.LinearRing:
    return shapely.LinearRing(flatten(curve, tolerance_px=0.02))


@needs_potrace
@pytest.mark.parametrize("opticurve", [True, False])
def test_agrees_with_potrace_program(corpus: list, opticurve: bool) -> None:
    """Same paths, same segments per path (kinds and count), control points within 0.5 px."""
    results = {
        name: compare(trace_bitmap(m, opticurve=opticurve), run_potrace(m, opticurve=opticurve))
        for name, m in corpus
    }
    bad = {name: why for name, (ok, why) in results.items() if not ok}
    rate = 1 - len(bad) / len(results)
    assert rate >= MIN_AGREEMENT, f"agreement {rate:.3f}; disagreements: {bad}"


def _dense(curve: Curve, step_px: float = 0.05) -> np.ndarray:
    """Points every `step_px` along the flattened curve [N, 2]."""
    ring = flatten(curve, tolerance_px=0.02)
    closed = np.vstack([ring, ring[:1]])
    seg = np.diff(closed, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    out = [closed[:-1]]
    for k in np.nonzero(length > step_px)[0]:
        t = np.arange(step_px, length[k], step_px)[:, None] / length[k]
        out.append(closed[k] + t * seg[k])
    return np.vstack(out)


def _unlike(a: Curve, b: Curve) -> float:
    """Centroid distance plus relative area difference: pairs a curve with its counterpart."""
    pa, pb = shapely.Polygon(flatten(a)), shapely.Polygon(flatten(b))
    return pa.centroid.distance(pb.centroid) + 10 * abs(pa.area - pb.area) / max(pa.area, 1.0)


def _hausdorff_px(a: Curve, b: Curve) -> float:
    pa, pb = _dense(a), _dense(b)
    return max(cKDTree(pa).query(pb)[0].max(), cKDTree(pb).query(pa)[0].max())


@needs_potrace
@pytest.mark.parametrize("opticurve", [True, False])
def test_disagreeing_masks_have_the_same_shape(corpus: list, opticurve: bool) -> None:
    """The rest of the corpus: where the segmentation differs (tie-breaks, docs/TRACING.md),
    the path count still agrees and each outline lies within 0.65 px (Hausdorff) of its
    counterpart among the program's curves (same centroid and area)."""
    seen = 0
    for name, m in corpus:
        ours = trace_bitmap(m, opticurve=opticurve)
        ref = run_potrace(m, opticurve=opticurve)
        if compare(ours, ref)[0]:
            continue
        assert len(ours) == len(ref), name
        for p in ours:
            ref_curves = [Curve(r.is_corner, r.points_px) for r in ref]
            twin = min(ref_curves, key=lambda c: _unlike(p.curve, c))
            d = _hausdorff_px(p.curve, twin)
            assert d <= 0.65, (name, d)
        seen += 1
    assert seen <= len(corpus) * (1 - MIN_AGREEMENT)


def test_empty_and_single_pixel() -> None:
    assert trace_bitmap(np.zeros((200, 100), bool)) == []
    assert trace_bitmap(np.zeros((0, 0), bool)) == []
    one = np.zeros((5, 5), bool)
    one[2, 3] = True
    assert trace_bitmap(one) == []  # area 1 <= turdsize 2
    (p,) = trace_bitmap(one, turdsize=0)
    assert (p.sign, p.area, p.parent) == (1, 1, -1)
    ring = flatten(p)
    assert ring[:, 0].min() >= 3 and ring[:, 0].max() <= 4  # inside pixel (2, 3)'s square
    assert ring[:, 1].min() >= 2 and ring[:, 1].max() <= 3


def test_full_mask_is_the_frame_with_four_corners() -> None:
    (p,) = trace_bitmap(np.ones((200, 100), bool))
    assert (p.sign, p.area, p.parent) == (1, 200 * 100, -1)
    assert p.curve.is_corner.all() and len(p.curve) == 4
    vertices = {tuple(v) for v in p.curve.points_px[:, 1]}
    assert vertices == {(0.0, 0.0), (100.0, 0.0), (100.0, 200.0), (0.0, 200.0)}


def test_all_border_mask_gives_outer_and_hole() -> None:
    m = np.zeros((200, 100), bool)
    m[[0, -1], :] = True
    m[:, [0, -1]] = True
    outer, hole = trace_bitmap(m)
    assert (outer.sign, outer.parent, outer.area) == (1, -1, 200 * 100)
    assert (hole.sign, hole.parent, hole.area) == (-1, 0, 198 * 98)
    assert {tuple(v) for v in hole.curve.points_px[:, 1]} == {
        (1.0, 1.0),
        (99.0, 1.0),
        (99.0, 199.0),
        (1.0, 199.0),
    }


def test_pixel_corner_convention_and_orientation() -> None:
    """A rectangle of rows 10..19, cols 5..24 traces to the corners (5, 10)-(25, 20) in (u, v);
    outer rings have negative shoelace area in (u, v), holes positive."""
    m = np.zeros((40, 40), bool)
    m[10:20, 5:25] = True
    m[14:16, 10:12] = False  # a 2x2 hole: area 4 > turdsize
    outer, hole = trace_bitmap(m)
    assert outer.curve.is_corner.all()
    assert {tuple(v) for v in outer.curve.points_px[:, 1]} == {(5, 10), (25, 10), (25, 20), (5, 20)}
    assert shapely.Polygon(flatten(outer)).area == pytest.approx(200.0)

    def signed(ring: np.ndarray) -> float:
        u, v = ring[:, 0], ring[:, 1]
        return 0.5 * float(np.dot(u, np.roll(v, -1)) - np.dot(v, np.roll(u, -1)))

    assert signed(flatten(outer)) < 0 < signed(flatten(hole))
    assert (hole.sign, hole.parent) == (-1, 0)


def test_nesting_island_in_hole() -> None:
    m = np.zeros((60, 60), bool)
    m[5:55, 5:55] = True
    m[15:45, 15:45] = False
    m[25:35, 25:35] = True
    paths = trace_bitmap(m)
    assert [(p.sign, p.parent) for p in paths] == [(1, -1), (-1, 0), (1, 1)]
    assert [p.area for p in paths] == [2500, 900, 100]


def test_flatten_within_tolerance_of_the_bezier_curve() -> None:
    yy, xx = np.mgrid[:80, :80]
    disc = (yy - 40.3) ** 2 + (xx - 39.6) ** 2 < 30**2
    (p,) = trace_bitmap(disc)
    assert not p.curve.is_corner.any()
    for tol in (0.5, 0.1, 0.02):
        ring = flatten(p, tolerance_px=tol)
        assert not np.allclose(ring[0], ring[-1])  # no repeated closing vertex
        t = np.linspace(0, 1, 50)[:, None]
        b = p.curve.points_px
        dense = (
            (1 - t) ** 3 * b[:, None, 0]
            + 3 * (1 - t) ** 2 * t * b[:, None, 1]
            + 3 * (1 - t) * t**2 * b[:, None, 2]
            + t**3 * b[:, None, 3]
        ).reshape(-1, 2)
        d = shapely.distance(shapely.LinearRing(ring), shapely.points(dense))
        assert d.max() <= tol + 1e-9
    assert len(flatten(p, tolerance_px=0.02)) > len(flatten(p, tolerance_px=0.5))
    # the smooth outline cuts the staircase: its area is within 2% of the pixel count
    poly = shapely.Polygon(flatten(p))
    assert poly.area == pytest.approx(float(disc.sum()), rel=0.02)


def test_alphamax_and_opticurve_switches() -> None:
    m = np.zeros((60, 60), bool)
    yy, xx = np.mgrid[:60, :60]
    m[(yy - 30) ** 2 + (xx - 30) ** 2 < 20**2] = True
    (smooth,) = trace_bitmap(m)
    (polygon,) = trace_bitmap(m, alphamax=0.0)
    (long,) = trace_bitmap(m, opticurve=False)
    assert polygon.curve.is_corner.all()
    assert not smooth.curve.is_corner.any()
    assert len(long.curve) == len(long.polygon_px) > len(smooth.curve)


def test_traced_path_fields_and_errors() -> None:
    m = np.zeros((10, 10), bool)
    m[2:6, 2:6] = True
    (p,) = trace_bitmap(m)
    assert isinstance(p, TracedPath) and p.curve.points_px.shape == (len(p.curve), 4, 2)
    np.testing.assert_array_equal(p.curve.points_px[:, 0], np.roll(p.curve.ends_px, 1, axis=0))
    with pytest.raises(TypeError, match="bool"):
        trace_bitmap(m.astype(np.uint8))
    with pytest.raises(ValueError, match="shape"):
        trace_bitmap(np.zeros((2, 2, 2), bool))
    with pytest.raises(ValueError, match="turnpolicy"):
        trace_bitmap(m, turnpolicy="sideways")
    with pytest.raises(ValueError, match="tolerance_px"):
        flatten(p, tolerance_px=0)
    with pytest.raises(TypeError):
        flatten(np.zeros((3, 2)))  # type: ignore[arg-type]


@needs_potrace
def test_turn_policies_against_program() -> None:
    """Diagonal pixel pairs: each turn policy joins or splits them as the program does."""
    m = np.zeros((40, 40), bool)
    m[10:20:2, 10:20:2] = True
    m[11:21:2, 11:21:2] = True
    m[30, 5:35] = True
    for policy in ("black", "white", "left", "right", "minority", "majority"):
        ok, why = compare(trace_bitmap(m, turnpolicy=policy), run_potrace(m, turnpolicy=policy))
        assert ok, (policy, why)


@settings(max_examples=150, deadline=None)
@given(arrays(np.bool_, st.tuples(st.integers(1, 16), st.integers(1, 16))))
def test_signed_areas_count_the_pixels(m: np.ndarray) -> None:
    """With nothing dropped, outer areas minus hole areas (plus islands...) = pixel count,
    parents come first and alternate in sign, and every curve flattens to a closed ring."""
    paths = trace_bitmap(m, turdsize=0)
    assert sum(p.sign * p.area for p in paths) == int(m.sum())
    for k, p in enumerate(paths):
        assert p.parent < k
        assert p.sign == (1 if p.parent < 0 else -paths[p.parent].sign)
        assert len(flatten(p)) >= 3
