"""Vector maps <-> GeoJSON: the one place that converts element geometry to and from GeoJSON.

RFC 7946 (REFERENCE.md section 6): coordinates are WGS84 [lon, lat], there is no `crs` member and
polygon exterior rings are counter-clockwise. HD-map tools keep a metric local frame plus a stated
origin, so the FeatureCollection carries a foreign member `autolabel` with the origin and the
projection (a transverse Mercator centred on the origin, autolabel/geodesy.py). The `crs="local"`
variant keeps map-frame metres: that is not RFC 7946, so it carries the 2008 GeoJSON `crs` member
naming the local CRS as WKT (GDAL/QGIS read it and place the map correctly; without it GDAL takes
the metres for EPSG:4326 degrees), and the service serves it as application/json, not
application/geo+json.

Pure functions: no I/O, no torch. The server and the pipeline both call `vector_map_to_geojson`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Literal

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon
from shapely.geometry.polygon import orient

from autolabel import geodesy
from autolabel.elements import GeoOrigin, MapElement, VectorMap
from autolabel.grid import POLYGON_CLASSES

Crs = Literal["wgs84", "local"]
# ~8 decimals of a degree is about 1 mm (REFERENCE.md section 6); metres keep 4 (0.1 mm).
WGS84_DECIMALS = 8
LOCAL_DECIMALS = 4


def _to_lonlat(xy_m: np.ndarray, origin: GeoOrigin) -> np.ndarray:
    """Map-frame metres [N, 2] -> [N, 2] (lon, lat) degrees (transverse Mercator on `origin`)."""
    lon, lat = geodesy.to_wgs84(xy_m, origin=origin)
    return np.stack([lon, lat], axis=1)


def _to_local(lonlat_deg: np.ndarray, origin: GeoOrigin) -> np.ndarray:
    """[N, 2] (lon, lat) degrees -> map-frame metres [N, 2]."""
    return geodesy.to_local(lonlat_deg[:, 0], lonlat_deg[:, 1], origin=origin)


def element_geometry(
    points_m: np.ndarray,
    *,
    class_id: int,
    origin: GeoOrigin | None,
    crs: Crs = "wgs84",
) -> dict[str, Any]:
    """A GeoJSON geometry for one element: LineString for polylines, Polygon for crossings.

    `points_m` [N, 2] map-frame metres (polygons without the closing vertex). Rings are
    oriented counter-clockwise AFTER rounding, since rounding can flip a thin ring.
    """
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 2)
    return _geometry(_project(pts, origin=origin, crs=crs), class_id=class_id)


def _project(points_m: np.ndarray, *, origin: GeoOrigin | None, crs: Crs) -> np.ndarray:
    """Map metres [N, 2] -> rounded output coordinates [N, 2] of `crs`."""
    if crs == "wgs84":
        if origin is None:
            raise ValueError("crs='wgs84' needs a GeoOrigin; use crs='local' for map metres")
        return np.round(_to_lonlat(points_m, origin), WGS84_DECIMALS)
    if crs == "local":
        return np.round(points_m, LOCAL_DECIMALS)
    raise ValueError(f"crs must be 'wgs84' or 'local', got {crs!r}")


def _geometry(coords: np.ndarray, *, class_id: int) -> dict[str, Any]:
    if class_id in POLYGON_CLASSES:
        ring = orient(Polygon(coords), sign=1.0).exterior.coords
        return {"type": "Polygon", "coordinates": [[list(c) for c in ring]]}
    return {"type": "LineString", "coordinates": coords.tolist()}


def element_feature(
    element: MapElement,
    *,
    origin: GeoOrigin | None,
    crs: Crs = "wgs84",
    properties: Mapping[str, Any] | None = None,
    coords: np.ndarray | None = None,
) -> dict[str, Any]:
    """One RFC 7946 Feature: geometry plus class, score, confidence, element_id, frames_seen,
    review_state, `properties`.

    `confidence` is the element's score (0-1: the calibrated probability that it is right, when
    the pipeline had a calibrator, autolabel/confidence); `score` is the model's raw score
    (`attrs["raw_score"]`, else the score itself).
    `coords` (optional): the element's points already projected with `crs` (batch callers).
    """
    raw = element.attrs.get("raw_score")
    props: dict[str, Any] = {
        "class": element.class_name,
        "class_id": element.class_id,
        "score": float(raw) if raw is not None else float(element.score),
        "confidence": float(element.score),
        "element_id": element.element_id,
    }
    if "frames_seen" in element.attrs:
        props["frames_seen"] = int(element.attrs["frames_seen"])
    if "review_state" in element.attrs:
        props["review_state"] = element.attrs["review_state"]
    props.update(properties or {})
    if coords is None:
        coords = _project(element.points, origin=origin, crs=crs)
    feature: dict[str, Any] = {
        "type": "Feature",
        "geometry": _geometry(coords, class_id=element.class_id),
        "properties": props,
    }
    if element.element_id is not None:
        feature["id"] = element.element_id
    return feature


def vector_map_to_geojson(
    vector_map: VectorMap,
    *,
    origin: GeoOrigin | None = None,
    crs: Crs = "wgs84",
    properties: Sequence[Mapping[str, Any]] | None = None,
    collection_properties: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """A map-frame VectorMap -> a GeoJSON FeatureCollection dict.

    `origin` defaults to `vector_map.origin`. `properties[i]` (optional) is merged into the
    properties of element i (review status, version...). The foreign member `autolabel` holds
    the frame, the crs, the origin and the PROJ string of the local frame.
    """
    if vector_map.frame != "map":
        raise ValueError(
            f"GeoJSON export needs a map-frame VectorMap, got frame {vector_map.frame!r}"
        )
    origin = origin if origin is not None else vector_map.origin
    if properties is not None and len(properties) != len(vector_map):
        raise ValueError(f"properties has {len(properties)} entries for {len(vector_map)} elements")
    # One projection call for the whole map (pyproj's per-call overhead dominates small maps).
    sizes = [len(el.points) for el in vector_map]
    all_pts = np.concatenate([el.points for el in vector_map]) if sizes else np.zeros((0, 2))
    projected = (
        np.split(_project(all_pts, origin=origin, crs=crs), np.cumsum(sizes)[:-1]) if sizes else []
    )
    features = [
        element_feature(
            el,
            origin=origin,
            crs=crs,
            properties=properties[i] if properties else None,
            coords=projected[i],
        )
        for i, el in enumerate(vector_map)
    ]
    meta: dict[str, Any] = {"frame": "map", "crs": "local" if crs == "local" else "WGS84"}
    if origin is not None:
        meta["origin"] = {
            "lat_deg": origin.lat_deg,
            "lon_deg": origin.lon_deg,
            "alt_m": origin.alt_m,
        }
        meta["projection"] = geodesy.projection_string(origin)
    if collection_properties:
        meta.update(collection_properties)
    out: dict[str, Any] = {"type": "FeatureCollection", "features": features, "autolabel": meta}
    if crs == "local":
        out["crs"] = {"type": "name", "properties": {"name": geodesy.local_crs_wkt(origin)}}
    return out


def geometry_to_points(
    geometry: Mapping[str, Any],
    *,
    class_id: int,
    origin: GeoOrigin | None,
    crs: Crs = "wgs84",
) -> np.ndarray:
    """A GeoJSON geometry -> [N, 2] map-frame metres for an element of `class_id`.

    Validates what an edit must satisfy: the geometry type matches the class (LineString for
    dividers and boundaries, Polygon without holes for crossings), coordinates are finite
    numbers, and the shape is shapely-valid. ValueError names the problem.
    """
    if not isinstance(geometry, Mapping):
        raise TypeError(f"geometry must be a GeoJSON object, got {type(geometry).__name__}")
    gtype = geometry.get("type")
    want = "Polygon" if class_id in POLYGON_CLASSES else "LineString"
    if gtype != want:
        raise ValueError(
            f"geometry type {gtype!r} does not fit class {class_id}: expected {want!r}"
        )
    coords = geometry.get("coordinates")
    if want == "Polygon":
        if not isinstance(coords, list) or len(coords) != 1:
            raise ValueError("a crossing polygon needs exactly one ring (no holes)")
        coords = coords[0]
    try:
        arr = np.asarray(coords, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError("coordinates must be a list of [x, y] number pairs") from None
    if arr.ndim != 2 or arr.shape[1] not in (2, 3):
        raise ValueError(f"coordinates must be [N, 2] positions, got shape {arr.shape}")
    arr = arr[:, :2]
    if not np.all(np.isfinite(arr)):
        raise ValueError("coordinates contain NaN or infinite values")
    if crs == "wgs84":
        if origin is None:
            raise ValueError("WGS84 coordinates need the scene's GeoOrigin; send crs='local'")
        if np.any(np.abs(arr[:, 0]) > 180) or np.any(np.abs(arr[:, 1]) > 90):
            raise ValueError("WGS84 coordinates out of range (expected [lon, lat] degrees)")
        arr = _to_local(arr, origin)
    elif crs != "local":
        raise ValueError(f"crs must be 'wgs84' or 'local', got {crs!r}")
    if want == "Polygon":
        if len(arr) > 1 and np.allclose(arr[0], arr[-1]):
            arr = arr[:-1]
        if len(arr) < 3:
            raise ValueError(f"a polygon needs at least 3 distinct vertices, got {len(arr)}")
        geom: shapely.Geometry = Polygon(arr)
    else:
        if len(arr) < 2:
            raise ValueError(f"a line needs at least 2 vertices, got {len(arr)}")
        geom = LineString(arr)
    if geom.is_empty or geom.length == 0:
        raise ValueError("geometry is degenerate (zero length)")
    if not shapely.is_valid(geom):
        raise ValueError(f"geometry is not valid: {shapely.is_valid_reason(geom)}")
    return arr
