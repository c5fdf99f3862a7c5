"""Curbs and dividers are simple, smooth lines (issue 40 item 11): no polyline crosses itself,
and no divider comes out as the pixel staircase of its skeleton.

The staircase is measured as `stair_steps`: two adjacent vertices turning opposite ways by
at least 5 degrees with at most 1.5 m between them (a 1-px step of a 0.3 m grid at a slant:
the line turns away, runs a pixel or three, and turns back). A divider with 3 or more such
steps has the stair-step pattern; a model's genuinely wavy prediction can have one or two.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import shapely

from autolabel.grid import BOUNDARY, DIVIDER, BevGrid
from autolabel.tracing.simple import without_self_crossings
from autolabel.tracing.vectorize import vectorize_instances

MAX_STEPS = 2  # per divider: more is the stair-step pattern


def stair_steps(points_m: np.ndarray, *, min_turn_deg: float = 5.0, max_gap_m: float = 1.5) -> int:
    """Adjacent vertex pairs turning opposite ways by >= min_turn_deg, <= max_gap_m apart."""
    p = np.asarray(points_m, dtype=np.float64)
    if len(p) < 4:
        return 0
    d = np.diff(p, axis=0)
    seg = np.hypot(d[:, 0], d[:, 1])
    turn = np.degrees(
        np.arctan2(d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0], (d[:-1] * d[1:]).sum(1))
    )
    big = np.abs(turn) >= min_turn_deg
    opposite = np.sign(turn[:-1]) != np.sign(turn[1:])
    return int(np.count_nonzero(big[:-1] & big[1:] & opposite & (seg[1:-1] <= max_gap_m)))


def test_a_loop_is_cut_at_the_crossing() -> None:
    # a curb that curls into a small loop on its way (the loop: x 4.7..6)
    line = np.array([[0, 0], [5, 0], [6, 1], [5, 2], [4.5, -1], [4.5, -2], [10, -2]], float)
    assert not shapely.LineString(line).is_simple
    out = without_self_crossings(line)
    assert shapely.LineString(out).is_simple
    assert out[0].tolist() == [0, 0] and out[-1].tolist() == [10, -2]
    assert shapely.LineString(out).length < shapely.LineString(line).length - 3  # the loop is gone
    np.testing.assert_allclose(out[1], [14 / 3, 0.0])  # through the crossing point


def test_a_figure_eight_ring_keeps_its_larger_lobe_and_stays_closed() -> None:
    ring = np.array([[0, 0], [4, 4], [6, 3], [6, 5], [4, 4], [0, 8], [-4, 4], [0, 0]], float)
    # touches itself at (4, 4): not simple
    assert not shapely.LineString(ring).is_simple
    out = without_self_crossings(ring)
    assert shapely.LineString(out).is_simple and np.allclose(out[0], out[-1])
    assert shapely.Polygon(out).area == pytest.approx(32.0)  # the big diamond, the small lobe cut


def test_simple_lines_come_back_unchanged_and_spikes_go() -> None:
    line = np.array([[0, 0], [1, 0], [2, 1]], float)
    assert without_self_crossings(line) is line or np.array_equal(
        without_self_crossings(line), line
    )
    spike = np.array([[0, 0], [2, 0], [1, 0], [1, 3]], float)
    assert shapely.LineString(without_self_crossings(spike)).is_simple


@pytest.mark.parametrize("slope", [0.03, 0.1, 0.25, 0.5])
@pytest.mark.parametrize("width_px", [1, 2, 3])
def test_a_slanted_divider_mask_traces_without_stair_steps(slope: float, width_px: int) -> None:
    grid = BevGrid()  # 0.3 m pixels
    mask = np.zeros(grid.shape, np.uint8)
    u = np.linspace(10, grid.shape[1] - 10, 200)
    v = grid.shape[0] / 4 + slope * (u - u[0]) + 0.002 * (u - u[0]) ** 2 * (slope < 0.2)
    cv2.polylines(mask, [np.column_stack([u, v]).round().astype(np.int32)], False, 1, width_px)
    (el,) = vectorize_instances(mask[None].astype(bool), np.array([DIVIDER]), np.array([0.9]), grid)
    assert stair_steps(el.points) == 0, el.points
    assert shapely.LineString(el.points).is_simple


@pytest.mark.slow
def test_a_labeled_15_s_drive_has_simple_curbs_and_smooth_dividers(tmp_path: Path) -> None:
    """A 15 s procedural drive labeled with the shipped LiDAR model: every fused (and per-frame)
    curb and divider is simple; no divider has the stair-step pattern. Before the fix the fused
    dividers of this drive had 151 steps (15 of 19 dividers with steps)."""
    import torch

    from autolabel.logs.simulated import write_simulated_log
    from autolabel.maps import load_world
    from autolabel.model.shipped import shipped_model_path
    from autolabel.pipeline import LabelConfig, label_scene
    from autolabel.predict import load_checkpoint

    torch.set_num_threads(1)
    log = tmp_path / "drive.mcap"
    write_simulated_log(load_world("procedural:1000", seed=0), log, seconds=15.0, seed=0)
    model = load_checkpoint(shipped_model_path("lidar"))
    res = label_scene(log, model=model, config=LabelConfig(write_recording=False), out_dir=None)
    fused = [e for e in res.scene_map if e.class_id in (DIVIDER, BOUNDARY)]
    assert (
        sum(e.class_id == DIVIDER for e in fused) >= 5
        and sum(e.class_id == BOUNDARY for e in fused) >= 4
    )
    for el in [
        *fused,
        *(e for vm in res.frames.values() for e in vm if e.class_id in (DIVIDER, BOUNDARY)),
    ]:
        assert shapely.LineString(el.points).is_simple, (el.class_name, el.points.tolist())
    steps = [stair_steps(e.points) for e in fused if e.class_id == DIVIDER]
    assert max(steps) <= MAX_STEPS, steps
