"""Polyline helpers every map source shares: orienting, resampling, deduplicating and merging
lines, crossing polygons from two edges, outlines of a drivable area.

Pure functions on [N, 2] float64 metre arrays.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely
from numba import njit
from scipy.spatial import cKDTree
from shapely.geometry import LineString, MultiLineString, Polygon
from shapely.strtree import STRtree


class MapFormatError(ValueError):
    """A map file is malformed (a broken reference, a missing field); names the file and element."""

    def __init__(self, path: object, element: str, problem: str) -> None:
        self.path = str(path)
        self.element = element
        self.problem = problem
        super().__init__(f"{self.path}: {element}: {problem}")


def bilinear_sample(raster: np.ndarray, cols: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Bilinear values of `raster` [H, W] (H, W >= 2) at continuous (col, row) positions where
    integer positions are the cell centres; positions outside are clamped to the edge cells,
    NaN positions give NaN. float64, the shape of `cols` and `rows` broadcast. Compiled: the
    simulator's ground look-ups make thousands of calls per sweep."""
    c, r = np.broadcast_arrays(np.asarray(cols, np.float64), np.asarray(rows, np.float64))
    out = np.empty(c.shape)
    _bilinear_many(
        raster,
        np.ascontiguousarray(c).reshape(-1),
        np.ascontiguousarray(r).reshape(-1),
        out.reshape(-1),
    )
    return out


@njit(cache=True, nogil=True)
def _bilinear_at(raster, col, row):  # pragma: no cover - jitted
    """One bilinear_sample look-up."""
    if col != col or row != row:
        return np.nan
    h, w = raster.shape
    c = min(max(col, 0.0), w - 1.0)
    r = min(max(row, 0.0), h - 1.0)
    c0 = min(int(np.floor(c)), w - 2)
    r0 = min(int(np.floor(r)), h - 2)
    fc, fr = c - c0, r - r0
    top = (1 - fc) * raster[r0, c0] + fc * raster[r0, c0 + 1]
    bottom = (1 - fc) * raster[r0 + 1, c0] + fc * raster[r0 + 1, c0 + 1]
    return (1 - fr) * top + fr * bottom


@njit(cache=True, nogil=True)
def _bilinear_many(raster, cols, rows, out):  # pragma: no cover - jitted
    for k in range(cols.shape[0]):
        out[k] = _bilinear_at(raster, cols[k], rows[k])


def polyline_length_m(points: np.ndarray) -> float:
    d = np.diff(np.asarray(points, dtype=np.float64)[:, :2], axis=0)
    return float(np.hypot(d[:, 0], d[:, 1]).sum())


def drop_repeats(points: np.ndarray, eps_m: float = 1e-6) -> np.ndarray:
    """[N, 2] without consecutive duplicate vertices."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 2:
        return pts
    keep = np.ones(len(pts), bool)
    keep[1:] = np.hypot(*np.diff(pts, axis=0).T) > eps_m
    return pts[keep]


def resample_polyline(points: np.ndarray, num: int) -> np.ndarray:
    """[N, 2] -> [num, 2] evenly spaced by arc length (endpoints kept)."""
    pts = drop_repeats(points)
    if len(pts) < 2:
        return np.repeat(pts[:1], num, axis=0)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    t = np.linspace(0.0, s[-1], num)
    return np.stack([np.interp(t, s, pts[:, 0]), np.interp(t, s, pts[:, 1])], axis=1)


def orient_along(reference: np.ndarray, other: np.ndarray) -> np.ndarray:
    """`other` reversed if that makes its ends closer to `reference`'s ends (same direction).

    Lanelet2 and AV2 store the two sides of a lanelet / crossing in either direction (177
    lanelets of the Karlsruhe map store one side reversed); joining them unoriented makes a
    bow-tie polygon.
    """
    a0, a1 = reference[0], reference[-1]
    same = np.linalg.norm(a0 - other[0]) + np.linalg.norm(a1 - other[-1])
    flipped = np.linalg.norm(a0 - other[-1]) + np.linalg.norm(a1 - other[0])
    return other[::-1].copy() if flipped < same else np.asarray(other)


def centerline(left: np.ndarray, right: np.ndarray, num: int | None = None) -> np.ndarray:
    """Midline of two roughly parallel sides (right oriented along left), [num, 2]."""
    right = orient_along(left, right)
    if num is None:
        num = max(2, int(np.ceil(max(polyline_length_m(left), polyline_length_m(right)))) + 1)
    return 0.5 * (resample_polyline(left, num) + resample_polyline(right, num))


def crossing_ring(edge_a: np.ndarray, edge_b: np.ndarray) -> np.ndarray | None:
    """A crossing polygon from two opposite edges: edge_a + reversed(edge_b oriented along a).

    Returns the exterior ring [N, 2] without the closing vertex, or None when the edges span no
    area. A self-intersecting result is repaired with make_valid (largest part kept).
    """
    b = orient_along(edge_a, edge_b)
    ring = drop_repeats(np.vstack([edge_a, b[::-1]]))
    if len(ring) < 3:
        return None
    poly = Polygon(ring)
    if not poly.is_valid:
        parts = [p for p in shapely.get_parts(shapely.make_valid(poly)) if isinstance(p, Polygon)]
        if not parts:
            return None
        poly = max(parts, key=lambda p: p.area)
    if poly.area <= 1e-6:
        return None
    return np.asarray(poly.exterior.coords)[:-1]


def nearest_line_distances(lines: Sequence[np.ndarray], min_length_m: float = 4.0) -> list[float]:
    """For each polyline at least `min_length_m` long, the distance from its midpoint to the
    nearest other of those lines (inf when it is alone): how close beside a lane line its twin
    runs (bike-lane lines, split yellow centres; experiments/cache_gt_stats.py, docs/MAPS.md)."""
    long = [ln for ln in (LineString(p) for p in lines if len(p) >= 2) if ln.length >= min_length_m]
    out = []
    for i, a in enumerate(long):
        mid = a.interpolate(0.5, normalized=True)
        out.append(
            float(min((b.distance(mid) for j, b in enumerate(long) if j != i), default=np.inf))
        )
    return out


def dedupe_polylines(lines: Sequence[np.ndarray], tol_m: float = 0.1) -> list[int]:
    """Indices of `lines` to keep: a line within `tol_m` (Hausdorff) of a kept one is dropped.

    Neighbouring AV2 lane segments each store their shared boundary (once per direction).
    """
    geoms = [LineString(p) for p in lines]
    tree = STRtree(geoms)
    kept: list[int] = []
    dropped = np.zeros(len(geoms), bool)
    for i, g in enumerate(geoms):
        if dropped[i]:
            continue
        kept.append(i)
        for j in tree.query(g.buffer(tol_m)):
            if j > i and not dropped[j] and g.hausdorff_distance(geoms[j]) <= tol_m:
                dropped[j] = True
    return kept


def merge_polylines(lines: Sequence[np.ndarray], snap_m: float = 0.05) -> list[np.ndarray]:
    """Join lines that continue each other end to end (through degree-2 vertices only).

    Map formats cut a painted line or curb into many ways/segments; one physical line should be
    one GT instance (the vectorizer returns one polyline per mask region). Endpoints closer than
    `snap_m` are snapped together first; interior vertices are left untouched.
    """
    if not lines:
        return []
    pts = [np.array(p, dtype=np.float64)[:, :2] for p in lines]
    ends = np.array([p[k] for p in pts for k in (0, -1)])
    pairs = cKDTree(ends).query_pairs(snap_m, output_type="ndarray")
    rep = np.arange(len(ends))
    for i, j in sorted(map(tuple, pairs)):
        rep[max(i, j)] = rep[min(i, j)]
    for k, p in enumerate(pts):
        p[0], p[-1] = ends[rep[2 * k]], ends[rep[2 * k + 1]]
    merged = shapely.line_merge(MultiLineString([LineString(p) for p in pts]))
    out = []
    for part in shapely.get_parts(merged):
        coords = drop_repeats(np.asarray(part.coords)[:, :2])
        if len(coords) >= 2 and polyline_length_m(coords) > 0:
            out.append(coords)
    return out


def outline_polylines(area: shapely.Geometry) -> list[np.ndarray]:
    """The exterior and interior rings of a (multi)polygon as closed polylines [N, 2]."""
    out = []
    for part in shapely.get_parts(area):
        if not isinstance(part, Polygon) or part.is_empty:
            continue
        for ring in [part.exterior, *part.interiors]:
            pts = np.asarray(ring.coords)[:, :2]
            if len(pts) >= 3:
                out.append(pts)
    return out


def clip_lines(lines: Sequence[np.ndarray], region: shapely.Geometry) -> list[np.ndarray]:
    """The parts of `lines` inside `region` (lines lying on its border are dropped)."""
    out = []
    for p in lines:
        inter = shapely.intersection(LineString(p), region)
        for part in shapely.get_parts(shapely.line_merge(inter) if not inter.is_empty else inter):
            if isinstance(part, LineString) and part.length > 1e-3:
                out.append(np.asarray(part.coords)[:, :2])
    return out
