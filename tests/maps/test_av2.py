"""Argoverse 2 reader on the shared logs (skipped when ../shared/data is absent) + bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import shapely

from autolabel.geodesy import to_local, to_wgs84
from autolabel.grid import BOUNDARY, DIVIDER, PED_CROSSING
from autolabel.maps import MapFormatError, load_world
from autolabel.maps.av2 import CITY_ORIGINS, find_log_files, load_av2

LOG = "7fab2350-7eaf-3b7e-a39d-6937a4c1bede"
pytestmark = pytest.mark.needs_shared_data


@pytest.fixture(scope="module")
def world(shared_data: Path):
    return load_world(f"av2:{shared_data / 'av2' / LOG}")


@pytest.fixture(scope="module")
def archive(shared_data: Path) -> dict:
    return json.loads(find_log_files(shared_data / "av2" / LOG).map_json.read_text())


def test_counts_match_the_archive(world, archive) -> None:
    # README: 7fab2350 has 183 lane segments and 11 crossings.
    assert len(archive["lane_segments"]) == 183
    assert len(world.gt.of_class(PED_CROSSING)) == 11 == len(archive["pedestrian_crossings"])
    vehicle = [s for s in archive["lane_segments"].values() if s["lane_type"] in ("VEHICLE", "BUS")]
    assert len(world.lanes) == len(vehicle)
    # Each marked boundary appears once: total divider length <= the sum of distinct marked sides.
    marked = [
        np.array([[p["x"], p["y"]] for p in s[side + "_lane_boundary"]])
        for s in archive["lane_segments"].values()
        for side in ("left", "right")
        if s[side + "_lane_mark_type"] != "NONE"
    ]
    raw_len = sum(float(np.hypot(*np.diff(m, axis=0).T).sum()) for m in marked)
    div_len = sum(e.length_m() for e in world.gt.of_class(DIVIDER))
    assert 0.3 * raw_len < div_len < 0.95 * raw_len  # shared boundaries were dropped
    assert len(world.gt.of_class(DIVIDER)) < len(marked)


def test_boundary_is_the_union_outline(world, archive) -> None:
    polys = [
        shapely.Polygon([[p["x"], p["y"]] for p in a["area_boundary"]])
        for a in archive["drivable_areas"].values()
    ]
    area = shapely.unary_union(polys).area
    # Same area in the local frame up to the tmerc/UTM scale difference (~1e-3 here).
    assert world.surface.drivable.area == pytest.approx(area, rel=2e-3)
    rings = world.gt.of_class(BOUNDARY)
    assert len(rings) >= 1
    outline_len = sum(e.length_m() for e in rings)
    assert outline_len == pytest.approx(world.surface.drivable.boundary.length, rel=1e-6)
    for e in world.gt.of_class(PED_CROSSING):
        assert e.geometry().is_valid and e.geometry().area > 5.0


def test_trajectory_ground_and_lanes(world) -> None:
    traj = world.trajectory
    assert traj is not None and len(traj) > 2000
    ts = np.array([p.timestamp_ns for p in traj])
    assert np.all(np.diff(ts) > 0)
    xyz = np.array([p.translation for p in traj])
    # The egovehicle origin (rear axle) rides ~0.3 m above the ground raster.
    dz = xyz[:, 2] - world.ground_height(xyz[:, :2])
    assert 0.15 < np.median(dz) < 0.5 and np.percentile(np.abs(dz - np.median(dz)), 95) < 0.2
    # Heading matches the direction of motion in the re-projected frame.
    d = np.diff(xyz[:, :2], axis=0)
    moving = np.hypot(*d.T) > 0.05
    yaw = np.array([p.yaw_rad for p in traj])[:-1][moving]
    err = np.angle(np.exp(1j * (np.arctan2(d[moving, 1], d[moving, 0]) - yaw)))
    assert abs(np.degrees(np.median(err))) < 1.0
    # The trajectory runs on the drivable area.
    on_road = shapely.contains_xy(world.surface.drivable.buffer(1.0), xyz[:, 0], xyz[:, 1])
    assert on_road.mean() > 0.95
    for i, succ in world.successors.items():
        for j in succ:
            assert np.linalg.norm(world.lanes[i][-1] - world.lanes[j][0]) < 1.0


def test_tabulated_ground_warp_matches_pyproj(shared_data: Path, world) -> None:
    """The local frame's ground look-up interpolates the map -> raster warp on a grid instead
    of calling pyproj per point: positions agree to < 0.1 mm (< 1e-3 of a 0.3 m pixel) on the
    grid, to < 1 cm 1.8 km past it (linear extrapolation), and so do the heights."""
    from autolabel.maps.av2 import CityToLocal, _ground_height_fn, _TabulatedWarp

    files = find_log_files(shared_data / "av2" / LOG)
    proj = CityToLocal(files.city)
    rng = np.random.default_rng(0)
    xyz = np.array([p.translation for p in world.trajectory])
    xy = xyz[rng.integers(len(xyz), size=20_000), :2] + rng.uniform(-150, 150, (20_000, 2))
    lo, hi = xyz[:, :2].min(axis=0), xyz[:, :2].max(axis=0)
    warp = _TabulatedWarp(proj.inverse, (lo[0], lo[1], hi[0], hi[1]))
    far = xyz[:50, :2] + [1500.0, -1000.0]  # well past the grid's 200 m margin
    assert np.abs(warp(xy) - proj.inverse(xy)).max() < 1e-4
    assert np.abs(warp(far) - proj.inverse(far)).max() < 1e-2
    exact = _ground_height_fn(files.ground_npy, files.ground_sim2, proj.inverse)
    fast = _ground_height_fn(files.ground_npy, files.ground_sim2, proj.inverse, proj)
    assert np.abs(fast(xy) - exact(xy)).max() < 1e-4
    assert np.array_equal(world.ground_height(xy[:100]), fast(xy[:100]))


def test_local_frame_is_exact_wgs84(shared_data: Path, world) -> None:
    city = load_av2(shared_data / "av2" / LOG, frame="city")
    lat0, lon0, _ = CITY_ORIGINS["PIT"]
    assert world.gt.origin.lat_deg == lat0 and world.gt.origin.lon_deg == lon0
    # The same crossing in both frames maps to one WGS84 place only via the local frame:
    # city coordinates are UTM offsets, whose meridian convergence (~0.64 deg at PIT) matters.
    loc = world.gt.of_class(PED_CROSSING)[0].points.mean(axis=0)
    cty = city.gt.of_class(PED_CROSSING)[0].points.mean(axis=0)
    assert np.linalg.norm(loc - cty) > 10.0
    import pyproj

    utm = pyproj.Transformer.from_crs("EPSG:32617", "EPSG:4326", always_xy=True)
    e0, n0 = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32617", always_xy=True).transform(
        lon0, lat0
    )
    lon_true, lat_true = utm.transform(cty[0] + e0, cty[1] + n0)
    lon, lat = to_wgs84(loc[None], origin=world.gt.origin)
    back = to_local(np.array([lon_true]), np.array([lat_true]), origin=world.gt.origin)
    assert np.linalg.norm(back[0] - loc) < 0.01
    assert city.trajectory[0].timestamp_ns == world.trajectory[0].timestamp_ns


def test_other_logs_load(shared_data: Path) -> None:
    for log in ("3bffdcff-c3a7-38b6-a0f2-64196d130958", "3b3570b4-7b0b-3268-a571-b0889dbf40b6"):
        w = load_av2(shared_data / "av2" / log)
        assert w.gt.counts()["ped_crossing"] > 0 and w.gt.counts()["divider"] > 0
        assert all(np.all(np.isfinite(e.points)) for e in w.gt)


def test_bad_input(tmp_path: Path, shared_data: Path) -> None:
    with pytest.raises(FileNotFoundError):
        load_av2(tmp_path / "nope")
    (tmp_path / "map").mkdir()
    with pytest.raises(MapFormatError, match="log_map_archive"):
        load_av2(tmp_path)
    src = find_log_files(shared_data / "av2" / LOG).map_json
    data = json.loads(src.read_text())
    cid = next(iter(data["pedestrian_crossings"]))
    del data["pedestrian_crossings"][cid]["edge2"]
    bad = tmp_path / "map" / src.name
    bad.write_text(json.dumps(data))
    with pytest.raises(MapFormatError, match=f"pedestrian_crossing {cid}.*edge2"):
        load_av2(tmp_path)
    bad.write_text("{not json")
    with pytest.raises(MapFormatError, match="invalid JSON"):
        load_av2(tmp_path)
    shutil.rmtree(tmp_path / "map")
