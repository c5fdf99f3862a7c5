import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from autolabel.elements import MapElement, Pose, VectorMap, clip_to_patch
from autolabel.grid import CLASSES, BevGrid, class_id


def test_default_grid_shape_and_ego_cell():
    g = BevGrid()
    assert g.shape == (200, 100)
    assert g.ego_px() == (100, 50)
    assert CLASSES == ("divider", "ped_crossing", "boundary")
    assert class_id("boundary") == 2
    with pytest.raises(ValueError, match="unknown class"):
        class_id("curb")


def test_corners_map_to_pixel_corners():
    g = BevGrid()
    px = g.to_px(np.array([[30.0, 15.0], [-30.0, -15.0]]))
    assert px.tolist() == [[0.0, 0.0], [100.0, 200.0]]


@given(
    st.lists(st.tuples(st.floats(-30, 30), st.floats(-15, 15)), min_size=1, max_size=20),
    st.sampled_from([0.15, 0.3, 0.5]),
)
def test_pixel_metre_round_trip(points, res):
    g = BevGrid(resolution_m=res)
    xy = np.array(points)
    assert np.allclose(g.to_m(g.to_px(xy)), xy, atol=1e-9)


def test_bad_grid_rejected():
    with pytest.raises(ValueError, match="whole number"):
        BevGrid(resolution_m=0.7)


def test_clip_cuts_polyline_into_pieces_and_clips_polygons():
    g = BevGrid()
    # a U-shaped line leaving and re-entering the patch through the left edge
    u = MapElement(0, [[-10, 10], [-10, 20], [10, 20], [10, 10]], element_id="u")
    crossing = MapElement(1, [[25, -5], [35, -5], [35, 5], [25, 5]])
    out = clip_to_patch(VectorMap((u, crossing)), None, g)
    lines = out.of_class(0)
    assert len(lines) == 2 and {e.element_id for e in lines} == {"u:0", "u:1"}
    poly = out.of_class(1)[0]
    assert poly.points[:, 0].max() == pytest.approx(30.0)
    assert poly.geometry().area == pytest.approx(50.0)


def test_clip_transforms_into_ego_frame():
    g = BevGrid()
    pose = Pose.from_xy_yaw(100.0, 50.0, np.pi / 2)  # ego at (100, 50) facing +y of the map
    line = MapElement(0, [[100.0, 55.0], [100.0, 60.0]])  # 5..10 m straight ahead
    out = clip_to_patch(VectorMap((line,)), pose, g)
    assert np.allclose(out.elements[0].points, [[5.0, 0.0], [10.0, 0.0]], atol=1e-9)


def test_clip_of_a_tilted_pose_high_above_the_map_origin_keeps_the_ground_registered():
    """AV2 city poses: z = 67 m and a 1.5 deg pitch. Ego ground points that the pose takes into
    the map come back where they were (the 2D inverse), not 1.8 m off (inverse().apply would
    take the map points at z = 0)."""
    pitch, roll = np.radians(1.5), np.radians(0.7)
    cy, sy = np.cos(0.4), np.sin(0.4)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array(
        [[np.cos(pitch), 0, np.sin(pitch)], [0, 1, 0], [-np.sin(pitch), 0, np.cos(pitch)]]
    )
    rx = np.array([[1, 0, 0], [0, np.cos(roll), -np.sin(roll)], [0, np.sin(roll), np.cos(roll)]])
    pose = Pose(rz @ ry @ rx, np.array([5200.0, 2361.0, 67.0]))
    ego_pts = np.array([[-20.0, 5.0], [0.0, 0.0], [25.0, -10.0]])
    map_pts = pose.apply(ego_pts)
    np.testing.assert_allclose(pose.inverse_apply_2d(map_pts), ego_pts, atol=1e-9)
    out = clip_to_patch(VectorMap((MapElement(0, map_pts),)), pose, BevGrid())
    np.testing.assert_allclose(out.elements[0].points, ego_pts, atol=1e-9)
    # what the 3D inverse gives for map points taken at z = 0: metres off
    naive = pose.inverse().apply(map_pts)
    assert np.linalg.norm(naive - ego_pts, axis=1).min() > 1.5
    # and on the ground under the car, the 3D inverse agrees with the 2D one
    ground = pose.apply(np.c_[ego_pts, np.zeros(3)])
    np.testing.assert_allclose(pose.inverse().apply(ground)[:, :2], ego_pts, atol=1e-9)


def test_pose_quaternion_round_trip():
    p = Pose.from_xy_yaw(1.0, 2.0, 2.5, z=0.3)
    back = Pose.from_quaternion(p.translation, *p.quaternion())
    assert np.allclose(back.matrix(), p.matrix())
    assert np.allclose(p.inverse().compose(p).matrix(), np.eye(4))


def test_element_validation_names_the_problem():
    with pytest.raises(ValueError, match="NaN"):
        MapElement(0, [[0, 0], [np.nan, 1]])
    with pytest.raises(ValueError, match="at least 3"):
        MapElement(1, [[0, 0], [1, 1]])
    closed = MapElement(1, [[0, 0], [1, 0], [1, 1], [0, 0]])
    assert len(closed.points) == 3
