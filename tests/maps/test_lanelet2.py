"""Lanelet2 reader: the Karlsruhe example (published figures) and broken references."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point

from autolabel.elements import GeoOrigin
from autolabel.geodesy import to_wgs84
from autolabel.grid import BOUNDARY, DIVIDER, PED_CROSSING
from autolabel.maps import MapFormatError, load_world
from autolabel.maps.lanelet2 import load_lanelet2, parse_osm, way_stats

KARLSRUHE = GeoOrigin(lat_deg=49.0, lon_deg=8.4)


@pytest.fixture(scope="module")
def osm_path(shared_data: Path) -> Path:
    return shared_data / "lanelet2" / "mapping_example.osm"


@pytest.fixture(scope="module")
def world(osm_path: Path):
    return load_world(f"lanelet2:{osm_path}@49.0,8.4")


@pytest.mark.needs_shared_data
def test_published_way_figures(osm_path: Path) -> None:
    st = way_stats(osm_path)
    # shared/data/README.md: curbstone 325 ways / 6.1 km, road_border 238 / 8.5 km, 8 zebra.
    assert st["curbstone"][0] == 325 and st["curbstone"][1] / 1000 == pytest.approx(6.1, abs=0.05)
    assert st["road_border"][0] == 238 and st["road_border"][1] / 1000 == pytest.approx(
        8.5, abs=0.05
    )
    assert st["zebra_marking"][0] == 8 and st["pedestrian_marking"][0] == 61
    assert st["stop_line"][0] == 28


@pytest.mark.needs_shared_data
def test_gt_classes(world, osm_path: Path) -> None:
    st = way_stats(osm_path)
    gt = world.gt
    assert gt.origin == KARLSRUHE
    # Joining ways end to end keeps every metre of curb and marking.
    bnd_m = sum(e.length_m() for e in gt.of_class(BOUNDARY))
    assert bnd_m == pytest.approx(st["curbstone"][1] + st["road_border"][1], rel=1e-3)
    div_m = sum(e.length_m() for e in gt.of_class(DIVIDER))
    assert div_m == pytest.approx(st["line_thin"][1] + st["line_thick"][1], rel=1e-3)
    assert len(gt.of_class(BOUNDARY)) < 325 + 238
    # 8 crosswalk lanelets + 4 lanelets bounded by the 8 zebra_marking ways.
    crossings = gt.of_class(PED_CROSSING)
    assert len(crossings) == 12
    for e in crossings:
        g = e.geometry()
        assert g.is_valid and g.area > 5.0
        # A bow-tie (unoriented sides) would be repaired into a sliver: walking widths here are
        # 1.5-5 m, so area / (perimeter / 2) stays above a metre.
        assert g.area / (g.length / 2) > 0.7


@pytest.mark.needs_shared_data
def test_geodesy_and_lanes(world) -> None:
    lon, lat = to_wgs84(np.vstack([e.points for e in world.gt]), origin=world.gt.origin)
    # README: about 3.4 km x 1.0 km near (49.0, 8.4).
    assert 8.40 < lon.min() < lon.max() < 8.46 and 49.0 < lat.min() < lat.max() < 49.02
    x0, y0, x1, y1 = world.bounds_m()
    assert 3.0e3 < x1 - x0 < 3.8e3 and 0.8e3 < y1 - y0 < 1.4e3
    assert len(world.lanes) > 300
    linked = [i for i, s in world.successors.items() if s]
    assert len(linked) > 0.6 * len(world.lanes)
    for i in linked:
        for j in world.successors[i]:
            assert np.linalg.norm(world.lanes[i][-1] - world.lanes[j][0]) < 0.5
    assert world.surface.drivable.area > 1e4 and world.surface.raised.area > 1e4


def _osm(body: str) -> str:
    return f"<?xml version='1.0'?>\n<osm version='0.6'>\n{body}\n</osm>\n"


def test_broken_references(tmp_path: Path) -> None:
    f = tmp_path / "m.osm"
    f.write_text(
        _osm("<node id='1' lat='49' lon='8.4'/><way id='7'><nd ref='1'/><nd ref='2'/></way>")
    )
    with pytest.raises(MapFormatError, match=r"m\.osm: way 7: references missing node 2"):
        parse_osm(f)
    f.write_text(
        _osm(
            "<node id='1' lat='49' lon='8.4'/><node id='2' lat='49.001' lon='8.4'/>"
            "<way id='7'><nd ref='1'/><nd ref='2'/></way>"
            "<relation id='9'><member type='way' ref='7' role='left'/>"
            "<member type='way' ref='8' role='right'/><tag k='type' v='lanelet'/></relation>"
        )
    )
    with pytest.raises(MapFormatError, match="relation 9: references missing way 8"):
        load_lanelet2(f)
    f.write_text("<osm><node id='1'")
    with pytest.raises(MapFormatError, match="invalid XML"):
        parse_osm(f)
    with pytest.raises(FileNotFoundError):
        parse_osm(tmp_path / "absent.osm")


def test_tiny_map_from_scratch(tmp_path: Path) -> None:
    """A two-lanelet road with a reversed right way and a crosswalk, built by hand."""
    nodes = {1: (0, 0), 2: (0, 30), 3: (0, 60), 4: (3.5, 0), 5: (3.5, 30), 6: (3.5, 60)}
    dy = 1 / 111_200  # ~1 m of latitude in degrees
    dx = 1 / (111_200 * np.cos(np.radians(49)))
    xml = "".join(
        f"<node id='{k}' lat='{49 + y * dy}' lon='{8.4 + x * dx}'/>" for k, (x, y) in nodes.items()
    )
    ways = {
        10: ([1, 2], "line_thin", "dashed"),
        11: ([5, 4], "curbstone", ""),
        12: ([2, 3], "line_thin", "dashed"),
        13: ([5, 6], "curbstone", ""),
    }
    for wid, (nds, t, sub) in ways.items():
        xml += f"<way id='{wid}'>" + "".join(f"<nd ref='{n}'/>" for n in nds)
        xml += (
            f"<tag k='type' v='{t}'/>" + (f"<tag k='subtype' v='{sub}'/>" if sub else "") + "</way>"
        )
    for rid, (lw, rw) in {20: (10, 11), 21: (12, 13)}.items():
        xml += (
            f"<relation id='{rid}'><member type='way' ref='{lw}' role='left'/>"
            f"<member type='way' ref='{rw}' role='right'/><tag k='type' v='lanelet'/>"
            "<tag k='subtype' v='road'/></relation>"
        )
    f = tmp_path / "tiny.osm"
    f.write_text(_osm(xml))
    w = load_lanelet2(f, origin=GeoOrigin(lat_deg=49.0, lon_deg=8.4))
    # The two dashed ways join into one 60 m divider, the two curb ways into one boundary.
    (div,) = w.gt.of_class(DIVIDER)
    (bnd,) = w.gt.of_class(BOUNDARY)
    assert div.length_m() == pytest.approx(60.0, abs=0.1) and bnd.length_m() == pytest.approx(
        60.0, abs=0.1
    )
    # Lanelet 20's right way is stored reversed; lanelet 21 still follows it (shared nodes 2, 5).
    assert w.successors == {0: (1,), 1: ()}
    assert np.allclose(w.lanes[0][0], [1.75, 0.0], atol=0.05)
    assert np.allclose(w.lanes[1][-1], [1.75, 60.0], atol=0.05)
    assert w.surface.drivable.area == pytest.approx(3.5 * 60, rel=0.01)


def test_sides_align_like_lanelet2() -> None:
    """The driving direction puts the left way on the left, whichever way is stored reversed."""
    from autolabel.maps.lanelet2 import align_sides, signed_distance_m

    north_left = np.array([[0.0, 0.0], [0.0, 10.0]])
    north_right = np.array([[3.5, 0.0], [3.5, 10.0]])
    assert signed_distance_m(north_left, np.array([-2.0, 5.0])) == pytest.approx(2.0)
    assert signed_distance_m(north_left, np.array([3.5, 5.0])) == pytest.approx(-3.5)
    assert align_sides(north_left, north_right) == (False, False)
    assert align_sides(north_left, north_right[::-1]) == (False, True)
    # The LEFT way stored reversed: the lanelet still runs north (keeping the left way's
    # stored direction would send it south with its left way on the right).
    assert align_sides(north_left[::-1], north_right) == (True, False)
    assert align_sides(north_left[::-1], north_right[::-1]) == (True, True)


def _write_map(
    path: Path,
    nodes: dict[int, tuple[float, float]],
    ways: dict[int, tuple[list[int], str]],
    lanelets: dict[int, tuple[int, int]] = {},  # noqa: B006 - read only
    areas: dict[int, tuple[list[int], str]] = {},  # noqa: B006 - read only
) -> Path:
    """An OSM file of `nodes` (id -> x, y in metres east / north of 49.0, 8.4), `ways` (id ->
    node ids, type), road `lanelets` (id -> left way, right way) and multipolygon `areas`
    (id -> outer ways, subtype)."""
    dy = 1 / 111_200  # ~1 m of latitude in degrees
    dx = 1 / (111_200 * np.cos(np.radians(49)))
    xml = "".join(
        f"<node id='{k}' lat='{49 + y * dy}' lon='{8.4 + x * dx}'/>" for k, (x, y) in nodes.items()
    )
    for wid, (nds, t) in ways.items():
        xml += f"<way id='{wid}'>" + "".join(f"<nd ref='{n}'/>" for n in nds)
        xml += f"<tag k='type' v='{t}'/></way>"
    for rid, (lw, rw) in lanelets.items():
        xml += (
            f"<relation id='{rid}'><member type='way' ref='{lw}' role='left'/>"
            f"<member type='way' ref='{rw}' role='right'/><tag k='type' v='lanelet'/>"
            "<tag k='subtype' v='road'/></relation>"
        )
    for rid, (outer, sub) in areas.items():
        xml += f"<relation id='{rid}'>"
        xml += "".join(f"<member type='way' ref='{w}' role='outer'/>" for w in outer)
        xml += f"<tag k='type' v='multipolygon'/><tag k='subtype' v='{sub}'/></relation>"
    path.write_text(_osm(xml))
    return path


def _raised_at(world, x: float, y: float) -> bool:
    return bool(world.surface.raised.contains(Point(x, y)))


def test_kerb_on_the_curbstone_beside_a_lanelet(tmp_path: Path) -> None:
    """A curbstone on a lanelet's right: the kerb (raised edge) is the GT line, raised away
    from the lanelet; the lane line on the other side builds no kerb."""
    nodes = {1: (0, 0), 2: (0, 40), 3: (3.5, 0), 4: (3.5, 40)}
    ways = {10: ([1, 2], "line_thin"), 11: ([3, 4], "curbstone")}
    f = _write_map(tmp_path / "side.osm", nodes, ways, {20: (10, 11)})
    w = load_lanelet2(f, origin=KARLSRUHE)
    (bnd,) = w.gt.of_class(BOUNDARY)
    x = float(bnd.points[:, 0].mean())  # 3.5 m, to the degree conversion's 1 %
    assert x == pytest.approx(3.5, abs=0.05)
    for y in (5.0, 20.0, 35.0):
        assert _raised_at(w, x + 0.2, y) and _raised_at(w, x + 2.8, y)  # the sidewalk, 3 m
        assert not _raised_at(w, x - 0.2, y) and not _raised_at(w, x + 3.3, y)
    # the raised area's road-side edge is the GT line (within 1 cm)
    assert w.surface.raised.bounds[0] == pytest.approx(x, abs=0.01)
    # the lane line (x = 0) is no kerb: nothing raised within 2 m of it
    assert w.surface.raised.intersection(LineString([(0, 0), (0, 40)]).buffer(2.0)).area == 0


def test_kerbs_around_a_parking_bay(tmp_path: Path) -> None:
    """A parking bay between a (low) curbstone to the road and a (high) one to the walkway:
    both are GT boundaries and both are steps; the bay stays at road level between a kerb
    stone's strip and the walkway (raising the bay from the road curb put no step at the
    walkway's)."""
    nodes = {1: (0, 0), 2: (0, 40), 3: (3.5, 0), 4: (3.5, 40), 5: (6, 0), 6: (6, 40)}
    ways = {
        10: ([1, 2], "line_thin"),
        11: ([3, 4], "curbstone"),
        12: ([5, 6], "curbstone"),
        13: ([4, 6], "road_border"),  # the bay's two ends close its outline
        14: ([5, 3], "road_border"),
    }
    f = _write_map(
        tmp_path / "bay.osm", nodes, ways, {20: (10, 11)}, {30: ([11, 13, 12, 14], "parking")}
    )
    w = load_lanelet2(f, origin=KARLSRUHE)
    for y in (10.0, 20.0, 30.0):
        assert not _raised_at(w, 3.3, y) and _raised_at(w, 3.7, y)  # the road's kerb
        assert not _raised_at(w, 4.8, y) and w.surface.drivable.contains(Point(4.8, y))  # the bay
        assert not _raised_at(w, 5.8, y) and _raised_at(w, 6.2, y)  # the walkway's kerb
        assert _raised_at(w, 8.5, y)


def test_kerbs_of_a_street_without_lanelets(tmp_path: Path) -> None:
    """Karlsruhe's curbstones along streets it has no lanelets for: each curb raises the side
    away from the street (a 3 m band on both sides put the steps 3 m off the GT lines), a
    median's two curbs raise the median, and the carriageway is road level."""
    # Curbs at x = 0 and x = 16 (the street's outer curbs), a median from x = 7 to x = 9,
    # a lane line at x = 3.5; ways stored in either direction.
    nodes = {
        1: (0, 0), 2: (0, 60), 3: (16, 60), 4: (16, 0),
        5: (7, 0), 6: (7, 60), 7: (9, 60), 8: (9, 0), 9: (3.5, 0), 10: (3.5, 60),
    }  # fmt: skip
    ways = {
        11: ([1, 2], "curbstone"),
        12: ([3, 4], "curbstone"),
        13: ([5, 6], "curbstone"),
        14: ([7, 8], "road_border"),
        15: ([9, 10], "line_thin"),
    }
    w = load_lanelet2(_write_map(tmp_path / "street.osm", nodes, ways), origin=KARLSRUHE)
    assert len(w.gt.of_class(BOUNDARY)) == 4
    for y in (10.0, 30.0, 50.0):
        # outer sidewalks raised from the GT line on
        assert _raised_at(w, -0.2, y) and _raised_at(w, -2.8, y)
        assert _raised_at(w, 16.2, y) and _raised_at(w, 18.8, y)
        # the carriageways (with and without the lane line) at road level, up to the lines
        for x in (0.2, 3.5, 6.8, 9.2, 12.0, 15.8):
            assert not _raised_at(w, x, y), (x, y)
            assert w.surface.drivable.contains(Point(x, y)), (x, y)
        # the median raised between its two curbs
        assert _raised_at(w, 7.2, y) and _raised_at(w, 8.0, y) and _raised_at(w, 8.8, y)


@pytest.mark.needs_shared_data
def test_karlsruhe_curbs_are_kerbs(world) -> None:
    """Every GT boundary of the Karlsruhe map is a height step in the simulated world: 0.5 m
    either side of its line one side is raised and the other is not (a 3 m band on both sides
    of each curbstone had 16 % of the GT boundary within 0.5 m of a raised edge)."""
    one_side, n = 0, 0
    raised = world.surface.raised
    shapely.prepare(raised)
    for e in world.gt.of_class(BOUNDARY):
        line = LineString(e.points[:, :2])
        f = np.linspace(0.05, 0.95, max(2, int(line.length / 2)))
        at = shapely.get_coordinates(shapely.line_interpolate_point(line, f, normalized=True))
        ahead = shapely.get_coordinates(
            shapely.line_interpolate_point(line, np.minimum(f + 0.01, 1), normalized=True)
        )
        t = ahead - at
        t /= np.maximum(np.hypot(*t.T), 1e-9)[:, None]
        nrm = np.stack([-t[:, 1], t[:, 0]], axis=1)
        left = shapely.contains_xy(raised, *(at + 0.5 * nrm).T)
        right = shapely.contains_xy(raised, *(at - 0.5 * nrm).T)
        one_side += int((left != right).sum())
        n += len(at)
    assert one_side / n > 0.8  # 0.86 measured (was 0.13)
