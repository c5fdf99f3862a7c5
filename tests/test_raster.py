"""Algorithm 1 ground-truth masks: boundary domains, crossings, dividers and the hard cases."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from autolabel.elements import MapElement, VectorMap, clip_to_patch
from autolabel.grid import BOUNDARY, DIVIDER, PED_CROSSING, BevGrid
from autolabel.raster import BoundaryMode, rasterize_instances, semantic_masks

GRID = BevGrid()
EGO = GRID.ego_px()


def ego_map(*elements: MapElement) -> VectorMap:
    """Elements given in the ego frame, clipped to the patch as the GT builder does."""
    return clip_to_patch(VectorMap(tuple(elements)), None, GRID)


def centres_m() -> np.ndarray:
    """Ego-frame metres of every pixel centre, [H, W, 2]."""
    rows, cols = np.mgrid[0 : GRID.rows, 0 : GRID.cols]
    uv = np.stack([cols.ravel() + 0.5, rows.ravel() + 0.5], axis=1)
    return GRID.to_m(uv).reshape(GRID.rows, GRID.cols, 2)


def curb(y: float) -> MapElement:
    return MapElement(BOUNDARY, [[-40.0, y], [40.0, y + 0.5]])


def test_two_curb_road_gives_two_off_road_domains_without_the_ego():
    out = rasterize_instances(ego_map(curb(7.0), curb(-7.0)), GRID)
    bnd = out.of_class(BOUNDARY)
    assert len(bnd) == 2
    assert not bnd[:, EGO[0], EGO[1]].any()
    y = centres_m()[..., 1]
    left = bnd[np.argmax([m[y > 9].sum() for m in bnd])]
    # the left domain is everything beyond the left curb (7 .. 7.5 m), minus the line pixels
    assert left[y > 8.0].all() and not left[y < 6.5].any()
    assert set(out.source_index.tolist()) == {0, 1}  # each domain points at its own curb


def test_median_island_is_its_own_instance():
    island = [[8.0, -2.0], [20.0, -2.0], [20.0, 2.0], [8.0, 2.0], [8.0, -2.0]]  # closed curb loop
    vm = ego_map(curb(10.0), curb(-10.0), MapElement(BOUNDARY, island))
    bnd = rasterize_instances(vm, GRID).of_class(BOUNDARY)
    assert len(bnd) == 3
    xy = centres_m()
    inside = shapely.contains_xy(Polygon(island), xy[..., 0], xy[..., 1])
    island_mask = bnd[np.argmax([(m & inside).sum() for m in bnd])]
    assert (island_mask & ~inside).sum() == 0  # nothing outside the loop
    assert island_mask.sum() >= 0.75 * inside.sum()  # all of it but the rim under the line


def test_crossing_is_filled():
    cross = MapElement(PED_CROSSING, [[10.0, -6.0], [14.0, -6.0], [14.0, 6.0], [10.0, 6.0]])
    out = rasterize_instances(ego_map(cross), GRID)
    (mask,) = out.of_class(PED_CROSSING)
    xy = centres_m()
    interior = (xy[..., 0] > 10.3) & (xy[..., 0] < 13.7) & (np.abs(xy[..., 1]) < 5.7)
    assert mask[interior].all()
    area_px = 4.0 * 12.0 / GRID.resolution_m**2
    assert abs(mask.sum() - area_px) <= 2 * (4.0 + 12.0) / GRID.resolution_m  # within the rim


def test_a_sliver_crossing_along_any_patch_edge_keeps_its_edge_row():
    """A crossing clipped by the patch to a triangle 0.23 m tall along an edge (procedural:2
    in the oracle) is drawn on the edge row or column, on all four edges alike."""
    g = BevGrid()
    x0, x1, y0, y1 = g.x_min_m, g.x_max_m, g.y_min_m, g.y_max_m
    slivers = {
        "bottom": [[x0 + 0.23, 13.5], [x0, 0.0], [x0, 13.5]],
        "top": [[x1 - 0.23, 13.5], [x1, 0.0], [x1, 13.5]],
        "right": [[20.0, y0 + 0.23], [5.0, y0], [20.0, y0]],
        "left": [[20.0, y1 - 0.23], [5.0, y1], [20.0, y1]],
    }
    for side, ring in slivers.items():
        inst = rasterize_instances(ego_map(MapElement(PED_CROSSING, ring)), g)
        mask = inst.masks[0]
        edge = {"bottom": mask[-1], "top": mask[0], "right": mask[:, -1], "left": mask[:, 0]}[side]
        assert edge.sum() >= 40, (side, int(edge.sum()))  # 13.5 m / 0.3 m = 45 cells
        assert mask.sum() - edge.sum() <= 5, side  # and hardly anything off the edge


def test_ego_inside_a_crossing_changes_nothing_for_boundaries():
    cross = MapElement(PED_CROSSING, [[-2.0, -6.0], [2.0, -6.0], [2.0, 6.0], [-2.0, 6.0]])
    out = rasterize_instances(ego_map(cross, curb(7.0), curb(-7.0)), GRID)
    assert out.of_class(PED_CROSSING)[0][EGO]
    assert len(out.of_class(BOUNDARY)) == 2


def test_no_boundaries_no_boundary_instances():
    out = rasterize_instances(ego_map(MapElement(DIVIDER, [[-30.0, 0.0], [30.0, 1.0]])), GRID)
    assert out.class_ids.tolist() == [DIVIDER]


def test_curb_touching_the_border_once_becomes_a_line_instance():
    dead_end = MapElement(BOUNDARY, [[-40.0, 6.0], [10.0, 6.0]])  # enters, stops inside
    kept = rasterize_instances(ego_map(dead_end), GRID)
    assert kept.class_ids.tolist() == [BOUNDARY] and kept.source_index.tolist() == [0]
    assert kept.masks[0].sum() <= 1.1 * 40 / GRID.resolution_m  # a 1-px line, not a region
    dropped = rasterize_instances(ego_map(dead_end), GRID, keep_orphan_boundaries=False)
    assert len(dropped) == 0


def test_curb_touching_a_domain_at_one_end_keeps_its_free_part_as_a_line():
    """docs/ORACLE.md failure 1: a curb that leaves a kept domain and ends in the open road
    (Lanelet2: a kerb ending at a driveway) bounds no domain over most of its length; the part
    farther than 3 px from every kept domain becomes a line instance (it had no mask)."""
    spur = MapElement(BOUNDARY, [[0.0, 7.0], [0.0, 2.0]])  # from the left curb towards the ego
    out = rasterize_instances(ego_map(curb(7.0), curb(-7.0), spur), GRID)
    bnd = out.masks[out.class_ids == BOUNDARY]
    src = out.source_index[out.class_ids == BOUNDARY]
    assert len(bnd) == 3 and sorted(src.tolist()) == [0, 1, 2]
    (line,) = bnd[src == 2]
    xy = centres_m()[line]
    assert np.abs(xy[:, 0]).max() <= GRID.resolution_m  # on the spur's column
    # from the spur's open end to within ~1 m of where it meets the curb (3 px + the line)
    assert xy[:, 1].min() <= 2.0 + GRID.resolution_m and xy[:, 1].max() >= 6.0
    assert not out.masks[:2, line].any()  # disjoint from the domains
    dropped = rasterize_instances(ego_map(curb(7.0), curb(-7.0), spur), GRID, min_orphan_px=10**6)
    assert len(dropped.of_class(BOUNDARY)) == 2


def test_curb_lying_along_another_curb_is_not_a_free_line():
    """A median pinched to nothing (its two curbs a pixel apart, AV2 3bffdcff): the ego-side
    curb is 2-3 px from the far domain, through the other curb's pixels; no line instance."""
    out = rasterize_instances(ego_map(curb(3.0), curb(3.3), curb(10.0)), GRID)
    assert len(out.of_class(BOUNDARY)) == 2  # beyond the median, beyond the far curb
    assert 0 not in out.source_index.tolist()  # the ego-side curb has no line of its own


def test_ego_on_a_line_pixel_drops_the_nearest_domain():
    out = rasterize_instances(ego_map(curb(-0.2)), GRID)  # the curb runs through the ego cell
    assert len(out.of_class(BOUNDARY)) == 1


def test_polyline_variant_draws_boundaries_as_lines():
    out = rasterize_instances(
        ego_map(curb(7.0), curb(-7.0)), GRID, boundary_mode=BoundaryMode.POLYLINE
    )
    bnd = out.of_class(BOUNDARY)
    assert len(bnd) == 2
    assert all(m.sum() <= 1.1 * 60 / GRID.resolution_m for m in bnd)  # 1-px lines


def test_divider_is_a_thin_4_connected_line_on_its_cells():
    pts = np.array([[-20.0, 3.1], [25.0, -4.2]])
    vm = ego_map(MapElement(DIVIDER, pts))
    (mask,) = rasterize_instances(vm, GRID).masks
    assert cv2.connectedComponents(mask.astype(np.uint8), connectivity=4)[0] == 2  # bg + 1
    xy = centres_m()[mask]
    d = pts[1] - pts[0]
    dist_m = np.abs((xy - pts[0]) @ np.array([-d[1], d[0]])) / np.hypot(*d)
    assert dist_m.max() <= GRID.resolution_m  # every pixel within one pixel of the line
    du, dv = np.abs(np.diff(GRID.to_px(pts), axis=0))[0]
    assert max(du, dv) <= mask.sum() <= du + dv + 3  # 1 px wide, plus the diagonal steps
    # a thicker line covers every cell the line passes through
    samples = pts[0] + np.linspace(0, 1, 500)[:, None] * d
    rows, cols, inside = GRID.cell_of(samples)
    (thick,) = rasterize_instances(vm, GRID, line_thickness_px=3).masks
    assert thick[rows[inside], cols[inside]].all() and thick.sum() > 2.5 * mask.sum()
    with pytest.raises(ValueError, match="odd"):
        rasterize_instances(vm, GRID, line_thickness_px=2)


def test_semantic_masks_and_validation():
    out = rasterize_instances(ego_map(curb(7.0), curb(-7.0)), GRID)
    sem = semantic_masks(out)
    assert sem.shape == (3, 200, 100)
    assert np.array_equal(sem[BOUNDARY], out.of_class(BOUNDARY).any(axis=0))
    with pytest.raises(ValueError, match="ego-frame"):
        rasterize_instances(VectorMap((curb(1.0),), frame="map"), GRID)
    with pytest.raises(ValueError, match="connectivity"):
        rasterize_instances(ego_map(curb(7.0)), GRID, connectivity=6)


@settings(max_examples=40, deadline=None)
@given(
    st.floats(0.0, np.pi),
    st.floats(-12.0, 12.0),
    st.floats(-25.0, 25.0),
    st.sampled_from([4, 8]),
)
def test_a_straight_curb_across_the_patch_splits_it_in_two(angle, y0, x0, connectivity):
    """Property: a border-to-border line never leaks; the far side is the only instance."""
    d = np.array([np.cos(angle), np.sin(angle)])
    base = np.array([x0, y0])
    normal = np.array([-d[1], d[0]])
    ego_side = np.sign(-base @ normal)
    if abs(base @ normal) < 1.0:  # the ego is on (or next to) the line: a different case
        return
    vm = ego_map(MapElement(BOUNDARY, [base - 100 * d, base + 100 * d]))
    out = rasterize_instances(vm, GRID, connectivity=connectivity, min_domain_px=0)
    side = np.sign((centres_m() - base) @ normal)
    far = (side == -ego_side) & (np.abs((centres_m() - base) @ normal) > 0.5)
    if far.sum() < 5:
        return
    (mask,) = out.of_class(BOUNDARY)
    assert mask[far].all()  # the whole far side, in one piece
    near = (side == ego_side) & (np.abs((centres_m() - base) @ normal) > 0.5)
    assert not mask[near].any()  # nothing leaked to the ego side
