"""Shared map helpers: orientation, crossing rings, dedupe, merge, paint."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Polygon

from autolabel.maps.geometry import (
    centerline,
    crossing_ring,
    dedupe_polylines,
    merge_polylines,
    nearest_line_distances,
    orient_along,
    resample_polyline,
)
from autolabel.maps.paint import crossing_stripes, line_paint

A = np.array([[0.0, 0.0], [10.0, 0.0]])
B = np.array([[0.0, 4.0], [10.0, 4.0]])


def test_crossing_ring_orients_the_second_edge() -> None:
    for b in (B, B[::-1]):
        ring = crossing_ring(A, b)
        assert ring is not None
        poly = Polygon(ring)
        assert poly.is_valid and poly.area == pytest.approx(40.0)
    assert crossing_ring(A, A.copy()) is None
    assert orient_along(A, B[::-1])[0].tolist() == [0.0, 4.0]


def test_centerline_and_resample() -> None:
    c = centerline(A, B[::-1], num=11)
    assert np.allclose(c[:, 1], 2.0) and np.allclose(c[:, 0], np.linspace(0, 10, 11))
    r = resample_polyline(np.array([[0.0, 0.0], [0.0, 0.0], [3.0, 0.0], [3.0, 4.0]]), 8)
    assert np.allclose(np.hypot(*np.diff(r, axis=0).T), 1.0)


def test_dedupe_and_merge() -> None:
    lines = [A, A[::-1] + [0.0, 0.05], B, np.array([[10.0, 0.0], [20.0, 0.0]])]
    keep = dedupe_polylines(lines, tol_m=0.1)
    assert keep == [0, 2, 3]
    merged = merge_polylines([lines[i] for i in keep])
    lengths = sorted(round(float(np.hypot(*np.diff(m, axis=0).T).sum()), 6) for m in merged)
    assert lengths == [10.0, 20.0]


def test_paint() -> None:
    line = np.array([[0.0, 0.0], [48.0, 0.0]])
    solid = line_paint(line, width_m=0.15)
    assert sum(p.area for p in solid) == pytest.approx(48 * 0.15, rel=1e-6)
    dashed = line_paint(line, pattern="dashed", dash_m=3.0, gap_m=9.0)
    assert len(dashed) == 4 and sum(p.area for p in dashed) == pytest.approx(4 * 3 * 0.15, rel=1e-6)
    double = line_paint(line, double=True)
    assert len(double) == 2 and min(p.distance(q) for p in double[:1] for q in double[1:]) > 0.1
    stripes = crossing_stripes(
        np.array([[0.0, 0.0], [0.0, 10.0]]), np.array([[4.0, 10.0], [4.0, 0.0]])
    )
    assert len(stripes) == 10 and all(p.area == pytest.approx(0.5 * 4, rel=0.05) for p in stripes)
    with pytest.raises(ValueError, match="pattern"):
        line_paint(line, pattern="dotted")  # type: ignore[arg-type]


def test_nearest_line_distances_measures_twins_from_the_midpoint() -> None:
    a = np.array([[0.0, 0.0], [10.0, 0.0]])
    twin = np.array([[0.0, 1.5], [10.0, 1.5]])  # a bike-lane line 1.5 m beside it
    far = np.array([[0.0, 9.0], [10.0, 9.0]])
    short = np.array([[4.0, 0.5], [6.0, 0.5]])  # under 4 m: neither measured nor a neighbour
    assert nearest_line_distances([a, twin, far, short]) == pytest.approx([1.5, 1.5, 7.5])
    assert nearest_line_distances([a]) == [np.inf]
    assert nearest_line_distances([]) == []


def test_bilinear_sample_equals_the_numpy_formula():
    """The compiled look-up against the plain numpy formula: clamped to the edge cells outside,
    exact at cell centres, bit for bit elsewhere, for float32 and float64 rasters; NaN in,
    NaN out."""
    from autolabel.maps.geometry import bilinear_sample

    def reference(raster, cols, rows):
        h, w = raster.shape
        c, r = np.clip(cols, 0, w - 1), np.clip(rows, 0, h - 1)
        c0 = np.minimum(np.floor(c).astype(np.int64), w - 2)
        r0 = np.minimum(np.floor(r).astype(np.int64), h - 2)
        fc, fr = c - c0, r - r0
        top = (1 - fc) * raster[r0, c0] + fc * raster[r0, c0 + 1]
        bottom = (1 - fc) * raster[r0 + 1, c0] + fc * raster[r0 + 1, c0 + 1]
        return (1 - fr) * top + fr * bottom

    rng = np.random.default_rng(2)
    for dtype in (np.float64, np.float32):
        raster = rng.normal(size=(7, 11)).astype(dtype)
        cols = np.concatenate([rng.uniform(-3, 14, 5000), [0, 10, 9.5, np.inf, -np.inf]])
        rows = np.concatenate([rng.uniform(-3, 10, 5000), [0, 6, 5.5, 2.0, 2.0]])
        got = bilinear_sample(raster, cols, rows)
        assert got.dtype == np.float64 and np.array_equal(got, reference(raster, cols, rows))
        assert bilinear_sample(raster, np.array([3.0]), np.array([4.0]))[0] == raster[4, 3]
    out = bilinear_sample(raster, np.array([np.nan, 1.0]), np.array([1.0, np.nan]))
    assert np.isnan(out).all()
