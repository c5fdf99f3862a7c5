import cv2
import numpy as np
import pytest

from autolabel.elements import MapElement, Pose
from autolabel.fusion import FusionConfig, MapCanvas, drop_uncovered_runs
from autolabel.grid import BOUNDARY, DIVIDER, NUM_CLASSES, PED_CROSSING, BevGrid


def _frame_instances(pose: Pose, grid: BevGrid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A frame's instances: a divider along map y = 102 (score 0.9) and off-road y < 94 (0.8)."""
    masks = np.zeros((2, *grid.shape), np.uint8)
    inv = pose.inverse()
    line = inv.apply(np.array([[-1000.0, 102.0], [1000.0, 102.0]]))
    cv2.polylines(masks[0], [grid.to_cv2_px(line)], False, 1, thickness=2)
    off = inv.apply(
        np.array([[-1000.0, 94.0], [1000.0, 94.0], [1000.0, -1000.0], [-1000.0, -1000.0]])
    )
    cv2.fillPoly(masks[1], [grid.to_cv2_px(off)], 1)
    return masks.astype(bool), np.array([DIVIDER, BOUNDARY]), np.array([0.9, 0.8])


def test_fused_divider_appears_once_at_full_length():
    grid = BevGrid()
    canvas = MapCanvas(np.array([0.0, 100.0]))
    for k in range(20):  # drive 5 m per keyframe along +x at y = 100, slight heading jitter
        pose = Pose.from_xy_yaw(5.0 * k, 100.0, 0.02 * np.sin(k))
        canvas.add_frame(*_frame_instances(pose, grid), pose, grid)
    fused = canvas.fuse()
    div = [k for k, inst in enumerate(fused.instances) if inst.class_id == DIVIDER]
    assert len(div) == 1
    m = fused.full_mask(div[0])
    rows, cols = np.nonzero(m)
    xy = fused.grid.to_m(np.stack([cols + 0.5, rows + 0.5], 1))
    # the drive spans x in [0, 95]; patches reach 30 m ahead and behind, minus min_coverage
    assert xy[:, 0].min() < -20 and xy[:, 0].max() > 115
    assert np.abs(xy[:, 1] - 102.0).max() < 0.9  # the 2 px line, widened 1 px each side
    assert (
        0.6 < fused.instances[div[0]].score <= 0.9
    )  # bilinear warping blurs the 2 px line a little
    assert fused.instances[div[0]].frames_seen >= 10
    assert [inst.class_id for inst in fused.instances].count(BOUNDARY) == 1
    # an instance's crop agrees with its place on the canvas
    inst = fused.instances[div[0]]
    rows, cols = np.nonzero(inst.mask)
    assert np.allclose(inst.grid.to_m(np.stack([cols + 0.5, rows + 0.5], 1)).min(0), xy.min(0))


def test_uncovered_edges_do_not_become_curbs():
    grid = BevGrid()
    canvas = MapCanvas(np.array([0.0, 100.0]))
    for k in range(10):
        pose = Pose.from_xy_yaw(5.0 * k, 100.0, 0.0)
        canvas.add_frame(*_frame_instances(pose, grid), pose, grid)
    fused = canvas.fuse()
    # keyframes x in [0, 45] cover x in [-30, 75]: a curb polyline running on to x = 100 is
    # cut where the covered area ends, and a run along the bottom edge (y = 85) is dropped
    curb = np.array([[x, 94.0] for x in np.arange(0.0, 100.0, 1.0)] + [[99.0, 85.2], [0.0, 85.2]])
    pieces = drop_uncovered_runs(MapElement(BOUNDARY, curb), fused.uncovered, fused.grid)
    assert len(pieces) == 1
    assert np.abs(pieces[0].points[:, 1] - 94.0).max() < 1e-9
    assert 70.0 < pieces[0].points[:, 0].max() < 75.0  # the last keyframe covers up to x = 75
    # a polyline wholly outside coverage vanishes
    far = MapElement(BOUNDARY, np.array([[500.0, 0.0], [510.0, 0.0]]))
    assert drop_uncovered_runs(far, fused.uncovered, fused.grid) == []


def test_memory_grows_with_area_not_time():
    grid = BevGrid()
    canvas = MapCanvas(np.array([0.0, 0.0]), FusionConfig(tile_px=128))
    pose = Pose.from_xy_yaw(3.0, 4.0, 0.3)
    for _ in range(30):  # parked: the same patch over and over
        canvas.add_frame(*_frame_instances(pose, grid), pose, grid)
    tiles = canvas.num_tiles
    assert tiles <= 9
    assert len(canvas.fuse()) >= 1


def test_bad_inputs():
    canvas = MapCanvas(np.zeros(2), FusionConfig(extent_m=100.0))
    grid = BevGrid()
    one = np.ones((1, *grid.shape), bool)
    with pytest.raises(ValueError, match="masks"):
        canvas.add_frame(np.zeros((1, 10, 10), bool), [DIVIDER], [0.9], Pose.identity(), grid)
    with pytest.raises(ValueError, match="scores"):
        canvas.add_frame(one, [DIVIDER], [0.9, 0.8], Pose.identity(), grid)
    with pytest.raises(ValueError, match="class_ids"):
        canvas.add_frame(one, [NUM_CLASSES], [0.9], Pose.identity(), grid)
    with pytest.raises(ValueError, match="outside the fusion canvas"):
        canvas.add_frame(one, [DIVIDER], [0.9], Pose.from_xy_yaw(1e4, 0, 0), grid)
    with pytest.raises(ValueError, match="tracked_classes"):
        FusionConfig(tracked_classes=(7,))
    with pytest.raises(ValueError, match="match_overlap"):
        FusionConfig(match_overlap=0.0)
    with pytest.raises(ValueError, match="threshold"):
        FusionConfig(threshold=1.5)
    for bad in (
        {"boundary_seam_share": 1.0},
        {"boundary_seam_max_overlap": -0.1},
        {"boundary_fill_px": -1},
        {"uncovered_margin_px": -1},
        {"divider_branch_m": -3.0},
    ):
        with pytest.raises(ValueError, match=next(iter(bad))):
            FusionConfig(**bad)
    assert len(canvas.fuse()) == 0


def test_closed_outline_is_cut_once_whatever_its_start():
    grid = BevGrid()
    canvas = MapCanvas(np.array([0.0, 100.0]))
    for k in range(10):
        pose = Pose.from_xy_yaw(5.0 * k, 100.0, 0.0)
        canvas.add_frame(*_frame_instances(pose, grid), pose, grid)
    fused = canvas.fuse()
    # a ring round the off-road region, starting in the middle of the curb side (y = 94)
    ring = np.array(
        [[20.0, 94.0], [-25.0, 94.0], [-25.0, 85.2], [70.0, 85.2], [70.0, 94.0], [20.0, 94.0]]
    )
    pieces = drop_uncovered_runs(MapElement(BOUNDARY, ring), fused.uncovered, fused.grid)
    assert len(pieces) == 1
    assert pieces[0].length_m() > 80


def test_range_weighting_lets_the_near_frames_outvote_the_far_ones():
    """A crossing at map x = 0 that the model finds when it passes close by (|dx| < 8 m) and
    misses from further away: with equal votes the far frames outnumber the near ones and
    the fused mean stays under the threshold; weighted by range the near frames carry it."""
    grid = BevGrid()
    square = np.array([[-2.0, 96.0], [2.0, 96.0], [2.0, 104.0], [-2.0, 104.0]])

    def fused_crossings(cfg: FusionConfig) -> list:
        canvas = MapCanvas(np.array([0.0, 100.0]), cfg)
        for x in np.arange(-28.0, 29.0, 4.0):
            pose = Pose.from_xy_yaw(x, 100.0, 0.0)
            mask = np.zeros((1, *grid.shape), np.uint8)
            if abs(x) < 8:
                cv2.fillPoly(mask[0], [grid.to_cv2_px(pose.inverse().apply(square))], 1)
            canvas.add_frame(mask.astype(bool), [PED_CROSSING], [0.9], pose, grid)
        return [i for i in canvas.fuse().instances if i.class_id == PED_CROSSING]

    assert fused_crossings(FusionConfig(range_scale_m=0.0)) == []
    (inst,) = fused_crossings(FusionConfig(range_scale_m=5.0))
    rows, cols = np.nonzero(inst.mask)
    xy = inst.grid.to_m(np.stack([cols + 0.5, rows + 0.5], 1))
    assert np.allclose(xy.min(0), [-2, 96], atol=0.6) and np.allclose(xy.max(0), [2, 104], atol=0.6)
    with pytest.raises(ValueError, match="range_scale_m"):
        FusionConfig(range_scale_m=-1.0)


def _drive(cfg: FusionConfig, instances) -> list:
    """Keyframes every 4 m along map y = 100; `instances(pose)` gives each one's (masks, class
    ids, scores); the fused instances come back."""
    grid = BevGrid()
    canvas = MapCanvas(np.array([0.0, 100.0]), cfg)
    for x in np.arange(-20.0, 21.0, 4.0):
        pose = Pose.from_xy_yaw(x, 100.0, 0.02 * np.sin(x))
        canvas.add_frame(*instances(pose, grid), pose, grid)
    return list(canvas.fuse().instances)


def _polys(pose: Pose, grid: BevGrid, polys: list[np.ndarray], cls: int):
    masks = np.zeros((len(polys), *grid.shape), np.uint8)
    for m, poly in zip(masks, polys, strict=True):
        cv2.fillPoly(m, [grid.to_cv2_px(pose.inverse().apply(poly))], 1)
    return masks.astype(bool), np.full(len(polys), cls), np.full(len(polys), 0.9)


def test_overlapping_crossings_stay_apart():
    """Two crossings of a junction corner overlap in a 3 x 3 m square; per class (the
    default) they melt into one blob, tracked per instance they come out as the two they are."""
    a = np.array([[0.0, 95.0], [3.0, 95.0], [3.0, 110.0], [0.0, 110.0]])  # across the road
    b = np.array([[0.0, 107.0], [12.0, 107.0], [12.0, 110.0], [0.0, 110.0]])  # along it

    def frame(pose, grid):
        return _polys(pose, grid, [a, b], PED_CROSSING)

    tracked = _drive(FusionConfig(tracked_classes=(PED_CROSSING,)), frame)
    assert [i.class_id for i in tracked].count(PED_CROSSING) == 2
    areas = sorted(i.mask.sum() * 0.09 for i in tracked if i.class_id == PED_CROSSING)
    assert np.allclose(areas, [36.0, 45.0], rtol=0.15)
    merged = _drive(FusionConfig(), frame)  # the default: per class
    assert [i.class_id for i in merged].count(PED_CROSSING) == 1


def test_twin_dividers_stay_apart_and_one_divider_stays_one():
    """Dividers tracked (not the default): a double yellow centre line (two dividers 0.6 m
    apart) gives two fused dividers; one
    divider seen by every keyframe gives one, not a duplicate per keyframe that missed the
    matching."""
    grid_lines = [np.array([[-60.0, y], [60.0, y]]) for y in (101.0, 101.6)]

    def frame(pose, grid, lines=grid_lines):
        masks = np.zeros((len(lines), *grid.shape), np.uint8)
        for m, line in zip(masks, lines, strict=True):
            cv2.polylines(m, [grid.to_cv2_px(pose.inverse().apply(line))], False, 1)
        return masks.astype(bool), np.full(len(lines), DIVIDER), np.full(len(lines), 0.9)

    tracked = FusionConfig(tracked_classes=(DIVIDER, PED_CROSSING))
    twins = [i for i in _drive(tracked, frame) if i.class_id == DIVIDER]
    assert len(twins) == 2
    merged = [i for i in _drive(FusionConfig(tracked_classes=()), frame) if i.class_id == DIVIDER]
    assert len(merged) == 1  # per class, the widened twins touch
    one = [
        i
        for i in _drive(tracked, lambda p, g: frame(p, g, grid_lines[:1]))
        if i.class_id == DIVIDER
    ]
    assert len(one) == 1 and one[0].frames_seen == 11


def test_a_divider_seen_in_pieces_then_whole_is_one_line():
    """The first keyframes see a divider broken in two at a junction (two instances), later
    ones see it whole: the two pieces' tracks join into one fused divider."""
    grid = BevGrid()
    pieces = [np.array([[-60.0, 101.0], [-2.0, 101.0]]), np.array([[2.0, 101.0], [60.0, 101.0]])]
    whole = [np.array([[-60.0, 101.0], [60.0, 101.0]])]

    def frame(pose, grid, x):
        lines = pieces if x < 0 else whole
        masks = np.zeros((len(lines), *grid.shape), np.uint8)
        for m, line in zip(masks, lines, strict=True):
            cv2.polylines(m, [grid.to_cv2_px(pose.inverse().apply(line))], False, 1)
        return masks.astype(bool), np.full(len(lines), DIVIDER), np.full(len(lines), 0.9)

    canvas = MapCanvas(np.array([0.0, 100.0]), FusionConfig(tracked_classes=(DIVIDER,)))
    for x in np.arange(-20.0, 21.0, 4.0):
        pose = Pose.from_xy_yaw(x, 100.0, 0.0)
        canvas.add_frame(*frame(pose, grid, x), pose, grid)
    divs = [i for i in canvas.fuse().instances if i.class_id == DIVIDER]
    assert len(divs) == 1
    rows, cols = np.nonzero(divs[0].mask)
    xy = divs[0].grid.to_m(np.stack([cols + 0.5, rows + 0.5], 1))
    assert xy[:, 0].min() < -45 and xy[:, 0].max() > 45


def _curbs_fused(cfg: FusionConfig, curbs_y: list[float], *, heading: float = 0.4):
    """Keyframes every 4 m along a straight road through a map of curbs parallel to it, at
    lateral offsets `curbs_y` (the road's frame: the drive runs along x at y = 100; the map
    holds that frame turned by `heading`, so the lines run across the grid's cells), each
    keyframe's boundary instances rasterized from the map by Algorithm 1. Returns the canvas
    and the fused scene's boundary polylines in the road's frame."""
    from autolabel.elements import VectorMap, clip_to_patch
    from autolabel.fusion import vectorize_scene
    from autolabel.raster import rasterize_instances
    from autolabel.tracing.vectorize import VectorizeOptions

    rot = np.array([[np.cos(heading), -np.sin(heading)], [np.sin(heading), np.cos(heading)]])
    grid = BevGrid()
    vmap = VectorMap(
        tuple(MapElement(BOUNDARY, np.array([[-200.0, y], [200.0, y]]) @ rot.T) for y in curbs_y)
    )
    canvas = MapCanvas(rot @ np.array([0.0, 100.0]), cfg)
    for x in np.arange(-20.0, 21.0, 4.0):
        pose = Pose.from_xy_yaw(*(rot @ np.array([x, 100.0 + 0.1 * np.sin(x)])), heading)
        inst = rasterize_instances(clip_to_patch(vmap, pose, grid), grid)
        canvas.add_frame(inst.masks, inst.class_ids, np.full(len(inst.class_ids), 0.9), pose, grid)
    els = vectorize_scene(canvas, scene_id="s", backend="potrace", options=VectorizeOptions())
    return canvas, [e.with_points(e.points @ rot) for e in els if e.class_id == BOUNDARY]


def _curb_near(curbs: list[MapElement], y: float, *, tol_m: float = 0.35) -> float:
    """Length (m) of the fused boundary polylines lying along y (within tol_m)."""
    return sum(e.length_m() for e in curbs if np.abs(e.points[:, 1] - y).max() < tol_m)


def test_a_curb_between_two_offroad_regions_survives_fusion():
    """A sidewalk (y 90-94) next to a parking strip (y < 90): two off-road regions meeting
    along the curb at y = 90. Each keyframe keeps them apart by a one-cell seam; without the
    seam vote the averaged canvas fills most of it in (one region, the curb traced as the
    outlines of the holes left along it)."""
    canvas, curbs = _curbs_fused(FusionConfig(), [94.0, 90.0])
    regions = [i for i in canvas.fuse().instances if i.class_id == BOUNDARY]
    assert len(regions) == 2
    # keyframes x in [-20, 20] cover x in [-50, 50]; both curbs run most of it, each once
    assert _curb_near(curbs, 94.0) > 85.0
    assert _curb_near(curbs, 90.0) > 85.0
    # no doubled outline, and none along the covered area's edge (y = 85)
    assert sum(e.length_m() for e in curbs) < 2 * 100.0 + 10.0
    assert _curb_near(curbs, 85.0, tol_m=0.2) == 0.0
    merged, _ = _curbs_fused(FusionConfig(boundary_seam_share=0.0), [94.0, 90.0])
    assert [i.class_id for i in merged.fuse().instances].count(BOUNDARY) == 1


def test_a_curb_at_the_edge_of_the_covered_area_is_kept():
    """The drive's patches reach 15 m to either side: a curb 14.4 m to the left of every
    keyframe lies two cells inside the covered edge, and is kept whole."""
    _, curbs = _curbs_fused(FusionConfig(), [85.6, 114.4])
    assert _curb_near(curbs, 85.6) > 85.0
    assert _curb_near(curbs, 114.4) > 85.0
    assert sum(e.length_m() for e in curbs) < 2 * 100.0 + 10.0


def _duplicated_offroad(cfg: FusionConfig) -> list:
    """Keyframes each giving the off-road region twice (the model's duplicates of one region):
    the region ends at y = 94 or, by turns, two cells farther; the copy shares that edge on
    half the patch and falls two cells short of it on the other half."""
    grid = BevGrid()
    canvas = MapCanvas(np.array([0.0, 100.0]), cfg)
    rows, cols = np.mgrid[0 : grid.rows, 0 : grid.cols]
    for k in range(10):
        pose = Pose.from_xy_yaw(4.0 * k, 100.0, 0.0)
        uv = np.stack([cols.ravel() + 0.5, rows.ravel() + 0.5], axis=1).astype(float)
        y = pose.apply(grid.to_m(uv))[:, 1].reshape(grid.shape)
        edge = 94.0 + (0.6 if k % 2 else 0.0)
        off = y < edge
        dup = off.copy()
        dup[: grid.rows // 2] &= y[: grid.rows // 2] < edge - 0.6
        canvas.add_frame(
            np.stack([off, dup]), np.array([BOUNDARY, BOUNDARY]), np.array([0.8, 0.6]), pose, grid
        )
    return [i for i in canvas.fuse().instances if i.class_id == BOUNDARY]


def test_duplicate_boundary_instances_make_no_seam():
    """Duplicates of one region are not two regions meeting along a curb: the fused region
    stays whole, with nothing cut out along its edge."""

    def holes(region) -> int:
        _, hierarchy = cv2.findContours(
            region.mask.astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE
        )
        return int((hierarchy[0][:, 3] >= 0).sum())

    regions = _duplicated_offroad(FusionConfig())
    assert len(regions) == 1
    assert regions[0].mask.sum() * 0.09 > 9.0 * 96.0  # y in [85, 94] over x in [-30, 66]
    assert holes(regions[0]) == 0


def test_seam_votes_between_distinct_regions_only():
    from autolabel.fusion.boundary import boundary_seam

    a = np.zeros((20, 30), bool)
    a[:, :10] = True
    b = np.zeros_like(a)
    b[:, 11:] = True  # a and b: two regions, one cell apart
    seam = boundary_seam(np.stack([a, b]), np.array([BOUNDARY, BOUNDARY]), 0.05)
    assert seam[:, 10].all() and seam.sum() == 20
    dup = np.zeros_like(a)
    dup[5:, :10] = True  # a's duplicate, sharing its edge
    assert boundary_seam(np.stack([a, dup]), np.array([BOUNDARY, BOUNDARY]), 0.05).sum() == 0
    # other classes never vote
    assert boundary_seam(np.stack([a, b]), np.array([BOUNDARY, PED_CROSSING]), 0.05).sum() == 0


def test_crossing_dividers_come_out_as_two_lines_when_branches_are_split():
    """Two painted lines crossing in a junction melt into one fused divider mask; with
    divider_branch_m the fused map traces them as the two lines, not as one V."""
    from autolabel.fusion import vectorize_scene
    from autolabel.tracing.vectorize import VectorizeOptions

    lines = [np.array([[-25.0, 92.0], [25.0, 108.0]]), np.array([[-25.0, 108.0], [25.0, 92.0]])]

    def run(cfg: FusionConfig) -> list[MapElement]:
        grid = BevGrid()
        canvas = MapCanvas(np.array([0.0, 100.0]), cfg)
        for x in np.arange(-8.0, 9.0, 4.0):
            pose = Pose.from_xy_yaw(x, 100.0, 0.02 * np.sin(x))
            masks = np.zeros((2, *grid.shape), np.uint8)
            for m, line in zip(masks, lines, strict=True):
                cv2.polylines(m, [grid.to_cv2_px(pose.inverse().apply(line))], False, 1, 1)
            canvas.add_frame(
                masks.astype(bool), np.array([DIVIDER] * 2), np.full(2, 0.9), pose, grid
            )
        els = vectorize_scene(canvas, scene_id="s", backend="potrace", options=VectorizeOptions())
        return [e for e in els if e.class_id == DIVIDER]

    split = run(FusionConfig(divider_branch_m=3.0))
    assert len(split) == 2
    for truth in lines:
        best = min(split, key=lambda e: np.abs(e.points[[0, -1]] - truth).sum())
        assert (
            np.abs(best.points[[0, -1]] - truth).max() < 1.5
            or np.abs(best.points[[-1, 0]] - truth).max() < 1.5
        )
    # the default traces the network's longest path: half of each line
    assert len(run(FusionConfig())) == 1
