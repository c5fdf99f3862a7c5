import cv2
import numpy as np
import pytest

from autolabel.elements import MapElement, Pose
from autolabel.fusion import FusionConfig, MapCanvas, drop_uncovered_runs
from autolabel.grid import BOUNDARY, DIVIDER, NUM_CLASSES, PED_CROSSING, BevGrid


def _frame_prob(pose: Pose, grid: BevGrid) -> np.ndarray:
    """Per-class probabilities of a frame seeing a divider along map y = 102 and off-road y < 94."""
    prob = np.zeros((NUM_CLASSES, *grid.shape), np.float32)
    inv = pose.inverse()
    line = inv.apply(np.array([[-1000.0, 102.0], [1000.0, 102.0]]))
    cv2.polylines(prob[DIVIDER], [grid.to_cv2_px(line)], False, 0.9, thickness=2)
    off = inv.apply(
        np.array([[-1000.0, 94.0], [1000.0, 94.0], [1000.0, -1000.0], [-1000.0, -1000.0]])
    )
    cv2.fillPoly(prob[BOUNDARY], [grid.to_cv2_px(off)], 0.8)
    return prob


def test_fused_divider_appears_once_at_full_length():
    grid = BevGrid()
    canvas = MapCanvas(np.array([0.0, 100.0]))
    for k in range(20):  # drive 5 m per keyframe along +x at y = 100, slight heading jitter
        pose = Pose.from_xy_yaw(5.0 * k, 100.0, 0.02 * np.sin(k))
        canvas.add_frame(_frame_prob(pose, grid), pose, grid)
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
        canvas.add_frame(_frame_prob(pose, grid), pose, grid)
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
        canvas.add_frame(_frame_prob(pose, grid), pose, grid)
    tiles = canvas.num_tiles
    assert tiles <= 9
    assert len(canvas.fuse()) >= 1


def test_bad_inputs():
    canvas = MapCanvas(np.zeros(2), FusionConfig(extent_m=100.0))
    grid = BevGrid()
    with pytest.raises(ValueError, match="class_prob"):
        canvas.add_frame(np.zeros((2, 10, 10), np.float32), Pose.identity(), grid)
    with pytest.raises(ValueError, match="outside the fusion canvas"):
        canvas.add_frame(np.zeros((3, *grid.shape), np.float32), Pose.from_xy_yaw(1e4, 0, 0), grid)
    with pytest.raises(ValueError, match="threshold"):
        FusionConfig(threshold=1.5)
    assert len(canvas.fuse()) == 0


def test_closed_outline_is_cut_once_whatever_its_start():
    grid = BevGrid()
    canvas = MapCanvas(np.array([0.0, 100.0]))
    for k in range(10):
        pose = Pose.from_xy_yaw(5.0 * k, 100.0, 0.0)
        canvas.add_frame(_frame_prob(pose, grid), pose, grid)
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
            prob = np.zeros((NUM_CLASSES, *grid.shape), np.float32)
            if abs(x) < 8:
                cv2.fillPoly(
                    prob[PED_CROSSING], [grid.to_cv2_px(pose.inverse().apply(square))], 0.9
                )
            canvas.add_frame(prob, pose, grid)
        return [i for i in canvas.fuse().instances if i.class_id == PED_CROSSING]

    assert fused_crossings(FusionConfig()) == []
    (inst,) = fused_crossings(FusionConfig(range_scale_m=5.0))
    rows, cols = np.nonzero(inst.mask)
    xy = inst.grid.to_m(np.stack([cols + 0.5, rows + 0.5], 1))
    assert np.allclose(xy.min(0), [-2, 96], atol=0.6) and np.allclose(xy.max(0), [2, 104], atol=0.6)
    with pytest.raises(ValueError, match="range_scale_m"):
        FusionConfig(range_scale_m=-1.0)
