"""WGS84 <-> a map frame's local metres: a transverse Mercator centred on the frame's GeoOrigin.

DESIGN.md: "WGS84 conversion uses a transverse Mercator centred on that origin". Over several km a
tmerc with k=1 on the origin agrees with a true local ENU within millimetres (REFERENCE.md
section 6), and it is what Lanelet2's local projectors and Autoware's map_projector_info use in
spirit: a metric frame plus a stated origin. x = east, y = north at the origin, metres.

Pure functions, vectorized over points; the PROJ transformers are cached per origin.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pyproj

from autolabel.elements import GeoOrigin


def projection_string(origin: GeoOrigin) -> str:
    """The PROJ string of the local frame of `origin` (for metadata and GeoJSON foreign members)."""
    return (
        f"+proj=tmerc +lat_0={origin.lat_deg!r} +lon_0={origin.lon_deg!r} +k=1 +x_0=0 +y_0=0 "
        "+ellps=WGS84 +units=m +no_defs"
    )


# The map frame of a scene without a geodetic origin: metres, x east, y north, anchored nowhere.
UNANCHORED_WKT = (
    'ENGCRS["autolabel map frame (no geodetic origin)",EDATUM["scene start"],CS[Cartesian,2],'
    'AXIS["x (E)",east,ORDER[1],LENGTHUNIT["metre",1]],'
    'AXIS["y (N)",north,ORDER[2],LENGTHUNIT["metre",1]]]'
)


@functools.lru_cache(maxsize=64)
def local_crs_wkt(origin: GeoOrigin | None) -> str:
    """WKT2 of the map frame: the transverse Mercator on `origin` (projection_string's), named
    for it; without an origin, an engineering CRS in metres (UNANCHORED_WKT)."""
    if origin is None:
        return UNANCHORED_WKT
    crs = pyproj.CRS.from_proj4(projection_string(origin)).to_json_dict()
    crs["name"] = (
        f"autolabel map frame (transverse Mercator on {origin.lat_deg!r}, {origin.lon_deg!r})"
    )
    return str(pyproj.CRS.from_json_dict(crs).to_wkt())


@functools.lru_cache(maxsize=64)
def _transformers(origin: GeoOrigin) -> tuple[pyproj.Transformer, pyproj.Transformer]:
    local = pyproj.CRS.from_proj4(projection_string(origin))
    fwd = pyproj.Transformer.from_crs("EPSG:4326", local, always_xy=True)
    inv = pyproj.Transformer.from_crs(local, "EPSG:4326", always_xy=True)
    return fwd, inv


def _check_origin(origin: GeoOrigin) -> None:
    if not isinstance(origin, GeoOrigin):
        raise TypeError(f"origin must be a GeoOrigin, got {type(origin).__name__}")


def to_local(lon_deg: np.ndarray, lat_deg: np.ndarray, *, origin: GeoOrigin) -> np.ndarray:
    """WGS84 degrees -> local metres. `lon_deg`, `lat_deg` [N] (or scalars) -> xy_m [N, 2]."""
    _check_origin(origin)
    lon = np.atleast_1d(np.asarray(lon_deg, dtype=np.float64))
    lat = np.atleast_1d(np.asarray(lat_deg, dtype=np.float64))
    if lon.shape != lat.shape or lon.ndim != 1:
        raise ValueError(
            f"lon_deg and lat_deg must be equal-length 1-D, got {lon.shape}, {lat.shape}"
        )
    if not (np.all(np.isfinite(lon)) and np.all(np.isfinite(lat))):
        raise ValueError("lon_deg/lat_deg contain NaN or inf")
    if np.any(np.abs(lat) > 90.0) or np.any(np.abs(lon) > 180.0):
        raise ValueError(
            f"coordinates out of range: lat in [{lat.min()}, {lat.max()}], lon in [{lon.min()}, {lon.max()}]"
        )
    x, y = _transformers(origin)[0].transform(lon, lat)
    return np.stack([np.asarray(x, np.float64), np.asarray(y, np.float64)], axis=1)


def to_wgs84(xy_m: np.ndarray, *, origin: GeoOrigin) -> tuple[np.ndarray, np.ndarray]:
    """Local metres [N, 2] -> (lon_deg [N], lat_deg [N]) WGS84 degrees."""
    _check_origin(origin)
    xy = np.asarray(xy_m, dtype=np.float64)
    if xy.ndim == 1 and xy.shape == (2,):
        xy = xy[None]
    if xy.ndim != 2 or xy.shape[1] < 2:
        raise ValueError(f"xy_m must be [N, 2], got shape {xy.shape}")
    if not np.all(np.isfinite(xy[:, :2])):
        raise ValueError("xy_m contains NaN or inf")
    lon, lat = _transformers(origin)[1].transform(xy[:, 0], xy[:, 1])
    return np.asarray(lon, np.float64), np.asarray(lat, np.float64)


@dataclass(frozen=True)
class LocalProjection:
    """The local frame of one origin, as an object for code that passes a projection around."""

    origin: GeoOrigin

    def to_local(self, lon_deg: np.ndarray, lat_deg: np.ndarray) -> np.ndarray:
        return to_local(lon_deg, lat_deg, origin=self.origin)

    def to_wgs84(self, xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return to_wgs84(xy_m, origin=self.origin)

    @property
    def proj_string(self) -> str:
        return projection_string(self.origin)


def centroid_origin(lon_deg: np.ndarray, lat_deg: np.ndarray) -> GeoOrigin:
    """A GeoOrigin at the centre of the bounding box of the given WGS84 points."""
    lon = np.asarray(lon_deg, dtype=np.float64)
    lat = np.asarray(lat_deg, dtype=np.float64)
    if lon.size == 0:
        raise ValueError("centroid_origin needs at least one point")
    return GeoOrigin(
        lat_deg=float((lat.min() + lat.max()) / 2), lon_deg=float((lon.min() + lon.max()) / 2)
    )
