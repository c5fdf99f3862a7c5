"""autolabel.geojson_export: RFC 7946 output, ring orientation, crs=local, edit validation."""

from __future__ import annotations

import json

import geojson
import numpy as np
import pytest
import shapely
from shapely.geometry import shape

from autolabel import geodesy
from autolabel.elements import GeoOrigin, MapElement, VectorMap
from autolabel.geojson_export import geometry_to_points, vector_map_to_geojson

ORIGIN = GeoOrigin(37.77, -122.42, 10.0)


def _map() -> VectorMap:
    cw_square = np.array([[0.0, 0.0], [0.0, 4.0], [3.0, 4.0], [3.0, 0.0]])  # clockwise
    return VectorMap(
        (
            MapElement(1, cw_square, 0.8, "x1", {"frames_seen": "3"}),
            MapElement(0, np.array([[-10.0, 1.0], [50.0, 1.5], [90.0, 3.0]]), 0.9, "d1"),
            MapElement(2, np.array([[0.0, -5.0], [120.0, -5.0]]), 0.7, None),
        ),
        frame="map",
        origin=ORIGIN,
    )


def test_wgs84_feature_collection_is_rfc7946() -> None:
    fc = vector_map_to_geojson(_map(), properties=[{"review_status": "pending"}] * 3)
    assert geojson.loads(json.dumps(fc)).is_valid
    assert "crs" not in fc and fc["autolabel"]["projection"].startswith("+proj=tmerc +lat_0=37.77")
    poly, line, curb = fc["features"]
    assert poly["geometry"]["type"] == "Polygon" and shape(poly["geometry"]).exterior.is_ccw
    ring = poly["geometry"]["coordinates"][0]
    assert ring[0] == ring[-1] and len(ring) == 5
    assert poly["properties"] == {
        "class": "ped_crossing",
        "class_id": 1,
        "score": 0.8,
        "confidence": 0.8,
        "element_id": "x1",
        "frames_seen": 3,
        "review_status": "pending",
    }
    lon, lat = np.asarray(line["geometry"]["coordinates"]).T
    back = geodesy.to_local(lon, lat, origin=ORIGIN)
    assert np.abs(back - _map().elements[1].points).max() < 2e-3  # 8 decimals of a degree
    assert "id" not in curb and curb["properties"]["element_id"] is None


def test_thin_ring_is_ccw_after_rounding() -> None:
    # A sliver whose orientation rounding could flip: checked on the rounded output.
    sliver = np.array([[0.0, 0.0], [100.0, 0.0000004], [50.0, 0.0000009]])[::-1]
    fc = vector_map_to_geojson(VectorMap((MapElement(1, sliver),), origin=ORIGIN))
    coords = fc["features"][0]["geometry"]["coordinates"][0]
    assert shapely.LinearRing(coords).is_ccw


def test_local_crs_keeps_metres() -> None:
    fc = vector_map_to_geojson(_map(), crs="local")
    assert fc["autolabel"]["crs"] == "local"
    # not RFC 7946: the CRS is named (WKT of the transverse Mercator on the origin)
    wkt = fc["crs"]["properties"]["name"]
    assert (
        fc["crs"]["type"] == "name" and wkt.startswith("PROJCRS[") and "Transverse Mercator" in wkt
    )
    assert "crs" not in vector_map_to_geojson(_map(), crs="wgs84")
    assert fc["features"][1]["geometry"]["coordinates"] == [[-10.0, 1.0], [50.0, 1.5], [90.0, 3.0]]
    no_origin = VectorMap(_map().elements, origin=None)
    unanchored = vector_map_to_geojson(no_origin, crs="local")
    assert "origin" not in unanchored["autolabel"]
    assert unanchored["crs"]["properties"]["name"].startswith("ENGCRS[")  # metres, anchored nowhere
    with pytest.raises(ValueError, match="GeoOrigin"):
        vector_map_to_geojson(no_origin)


def test_caller_mistakes_name_the_problem() -> None:
    with pytest.raises(ValueError, match="map-frame"):
        vector_map_to_geojson(VectorMap(_map().elements, frame="ego"))
    with pytest.raises(ValueError, match="2 entries for 3"):
        vector_map_to_geojson(_map(), properties=[{}, {}])
    with pytest.raises(ValueError, match="crs"):
        vector_map_to_geojson(_map(), crs="utm")  # type: ignore[arg-type]


def test_geometry_round_trip_and_validation() -> None:
    fc = vector_map_to_geojson(_map())
    pts = geometry_to_points(fc["features"][0]["geometry"], class_id=1, origin=ORIGIN)
    assert (
        shapely.Polygon(pts).symmetric_difference(shapely.Polygon(_map().elements[0].points)).area
        < 1e-2
    )
    line = geometry_to_points(
        {"type": "LineString", "coordinates": [[0, 0, 5], [1, 1, 5]]},
        class_id=0,
        origin=None,
        crs="local",
    )
    assert line.tolist() == [[0.0, 0.0], [1.0, 1.0]]
    bad = [
        ({"type": "Point", "coordinates": [0, 0]}, 0, "expected 'LineString'"),
        ({"type": "LineString", "coordinates": [[0, 0], [float("nan"), 1]]}, 0, "NaN"),
        (
            {
                "type": "Polygon",
                "coordinates": [
                    [[0, 0], [1, 0], [1, 1], [0, 0]],
                    [[0.2, 0.2], [0.3, 0.2], [0.3, 0.3], [0.2, 0.2]],
                ],
            },
            1,
            "no holes",
        ),
        ({"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [0, 0]]]}, 1, "at least 3"),
        (
            {"type": "Polygon", "coordinates": [[[0, 0], [2, 2], [2, 0], [0, 2], [0, 0]]]},
            1,
            "not valid",
        ),
        ({"type": "LineString", "coordinates": "nope"}, 2, "coordinates"),
    ]
    for geom, cls, needle in bad:
        with pytest.raises(ValueError, match=needle):
            geometry_to_points(geom, class_id=cls, origin=None, crs="local")
    with pytest.raises(ValueError, match="GeoOrigin"):
        geometry_to_points(
            {"type": "LineString", "coordinates": [[0, 0], [1, 1]]}, class_id=0, origin=None
        )
