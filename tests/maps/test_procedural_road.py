"""Road cross-sections: offsets, centring, tapers, sampled lines."""

from __future__ import annotations

import numpy as np
import pytest

from autolabel.maps.procedural_road import RoadSpec, build_profile, ramp

STRAIGHT = np.stack([np.linspace(0.0, 100.0, 101), np.zeros(101)], axis=1)


def test_two_way_cross_section() -> None:
    spec = RoadSpec(
        lanes_fwd=2,
        lanes_bwd=1,
        lane_width_m=3.5,
        centre="raised",
        median_width_m=2.0,
        parking_right=True,
        parking_width_m=2.5,
    )
    p = build_profile(STRAIGHT, spec)
    # Right of the centre: median half 1 + 2 lanes + parking; left: 1 + one lane; centred.
    width = 1.0 + 7.0 + 2.5 + 1.0 + 3.5
    assert np.allclose(p.left_curb - p.right_curb, width)
    assert np.allclose(p.left_curb + p.right_curb, 0.0)
    assert np.allclose(p.fwd_line(0) - p.bwd_line(0), -2.0)  # the median between the two
    ribbon = p.ribbon()
    from shapely.geometry import Polygon

    assert Polygon(ribbon).area == pytest.approx(100.0 * width, rel=1e-9)
    line = p.line(p.fwd_line(1), 10.0, 20.0)
    assert np.allclose(line[[0, -1], 0], [10.0, 20.0]) and np.allclose(
        line[:, 1], float(p.fwd_line(1)[0])
    )


def test_taper_widens_by_one_lane() -> None:
    spec = RoadSpec(lanes_fwd=1, lanes_bwd=1, lane_width_m=3.0, centre="double_yellow")
    s = np.linspace(0.0, 100.0, 101)
    p = build_profile(STRAIGHT, spec, n_fwd=1 + ramp(s, 40.0, 55.0))
    width = p.left_curb - p.right_curb
    assert width[0] == pytest.approx(6.0) and width[-1] == pytest.approx(9.0)
    assert width[47] == pytest.approx(6.0 + 3.0 * 7 / 15)
    assert p.half_width_at(100.0) == pytest.approx(4.5)


def test_curved_offsets_keep_their_distance() -> None:
    t = np.linspace(0.0, np.pi / 2, 200)
    arc = np.stack([50 * np.cos(t), 50 * np.sin(t)], axis=1)  # counter-clockwise, radius 50
    p = build_profile(arc, RoadSpec(lanes_fwd=1, lanes_bwd=0, lane_width_m=3.0, centre="none"))
    left = p.line(p.left_curb, 0.0, p.length_m)
    right = p.line(p.right_curb, 0.0, p.length_m)
    assert np.allclose(np.hypot(*left.T), 48.5, atol=0.01)  # left of a CCW arc is inward
    assert np.allclose(np.hypot(*right.T), 51.5, atol=0.01)


def test_bad_specs() -> None:
    with pytest.raises(ValueError, match="lanes_fwd"):
        RoadSpec(lanes_fwd=0, lanes_bwd=1, lane_width_m=3.0, centre="dashed_yellow")
    with pytest.raises(ValueError, match="one-way"):
        RoadSpec(lanes_fwd=2, lanes_bwd=0, lane_width_m=3.0, centre="double_yellow")


def test_bike_lanes_sit_between_the_outer_lane_and_the_parking() -> None:
    spec = RoadSpec(
        lanes_fwd=2,
        lanes_bwd=1,
        lane_width_m=3.5,
        centre="painted",
        median_width_m=0.6,
        parking_right=True,
        parking_left=True,
        parking_width_m=2.4,
        bike_right=True,
        bike_left=True,
        bike_width_m=1.6,
    )
    p = build_profile(STRAIGHT, spec)
    assert spec.side_width_m(right=True) == spec.side_width_m(right=False) == pytest.approx(4.0)
    # right: lanes, then the bike lane, then the parking, then the curb
    assert np.allclose(p.fwd_line(2) - p.fwd_parking_edge(), 1.6)
    assert np.allclose(p.fwd_parking_edge() - p.right_curb, 2.4)
    assert np.allclose(p.bwd_parking_edge() - p.bwd_line(1), 1.6)
    assert np.allclose(p.left_curb - p.bwd_parking_edge(), 2.4)
    assert np.allclose(p.left_curb - p.right_curb, 0.6 + 3 * 3.5 + 2 * 4.0)
    plain = build_profile(p.points, RoadSpec(2, 1, 3.5, "painted", 0.6, True, True, 2.4))
    assert np.allclose(plain.fwd_parking_edge(), plain.fwd_line(2))  # no bike lane: as before
    with pytest.raises(ValueError, match="bike_width_m"):
        RoadSpec(1, 1, 3.5, "none", bike_right=True, bike_width_m=0.0)
