"""Argoverse 2 logs -> World: the map archive JSON, ego poses and the ground height raster.

GT follows the MapTR / StreamMapNet AV2 conventions (shared/data/README.md):
- divider: lane boundaries whose mark type is not NONE, deduplicated (neighbouring segments both
  store a shared boundary), joined end to end into one line per painted line;
- boundary: the outline (exterior + holes) of the UNION of the drivable areas (the areas are cut
  at tile seams, so they are unioned before taking the outline);
- ped_crossing: edge1 + reversed edge2.

Frames. AV2 "city" coordinates are UTM easting/northing minus the UTM position of a published
per-city origin (av2-api `av2/geometry/utm.py`, CITY_ORIGIN_LATLONG_DICT). A transverse Mercator
on that origin is NOT the same frame: at a PIT log 5.6 km from the origin the UTM meridian
convergence (~0.6 deg) alone moves points by tens of metres. So by default (`frame="local"`) the
reader re-projects everything (map, poses, ground-height lookups) into the tmerc frame of the
city origin (autolabel.geodesy), where `to_wgs84` is exact; `frame="city"` keeps the raw AV2
city frame (then the GeoOrigin is only approximate away from the city origin).
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pyproj
import shapely
from numba import njit
from scipy import ndimage
from shapely.geometry import Polygon

from autolabel.elements import GeoOrigin, MapElement, Pose, VectorMap
from autolabel.geodesy import projection_string
from autolabel.grid import BOUNDARY, DIVIDER, PED_CROSSING
from autolabel.maps.geometry import (
    MapFormatError,
    bilinear_sample,
    centerline,
    crossing_ring,
    dedupe_polylines,
    merge_polylines,
    outline_polylines,
)
from autolabel.maps.paint import crossing_stripes, line_paint, with_wear
from autolabel.world import Surface, World

Frame = Literal["local", "city"]

# av2-api av2/geometry/utm.py: (lat, lon) of each city frame's origin and its UTM zone (north).
CITY_ORIGINS: dict[str, tuple[float, float, int]] = {
    "ATX": (30.27464237939507, -97.7404457407424, 14),
    "DTW": (42.29993066912924, -83.17555750783717, 17),
    "MIA": (25.77452579915163, -80.19656914449405, 17),
    "PAO": (37.416065, -122.13571963362166, 10),
    "PIT": (40.44177902989321, -80.01294377242584, 17),
    "WDC": (38.889377, -77.0355047439081, 18),
}
DRIVE_LANE_TYPES = ("VEHICLE", "BUS")
SIDEWALK_M = 3.0


@dataclass(frozen=True)
class Av2LogFiles:
    log_dir: Path
    map_json: Path
    poses: Path
    ground_npy: Path | None
    ground_sim2: Path | None
    city: str


def find_log_files(log_dir: str | Path) -> Av2LogFiles:
    """Locate the map archive, poses and ground-height files of an AV2 log directory."""
    log_dir = Path(log_dir)
    if not log_dir.is_dir():
        raise FileNotFoundError(f"AV2 log directory not found: {log_dir}")
    archives = sorted((log_dir / "map").glob("log_map_archive_*.json"))
    if not archives:
        raise MapFormatError(log_dir, "map/", "no log_map_archive_*.json")
    m = re.search(r"____([A-Z]{3})_city_", archives[0].name)
    city = m.group(1) if m else ""
    npys = sorted((log_dir / "map").glob("*_ground_height_surface____*.npy"))
    sims = sorted((log_dir / "map").glob("*___img_Sim2_city.json"))
    if not city and npys:
        city = npys[0].stem.rsplit("____", 1)[-1]
    return Av2LogFiles(
        log_dir=log_dir,
        map_json=archives[0],
        poses=log_dir / "city_SE3_egovehicle.feather",
        ground_npy=npys[0] if npys else None,
        ground_sim2=sims[0] if sims else None,
        city=city,
    )


def _xy(path: Path, where: str, pts: Any) -> np.ndarray:
    try:
        arr = np.array([[float(p["x"]), float(p["y"])] for p in pts], dtype=np.float64)
    except (TypeError, KeyError, ValueError) as exc:
        raise MapFormatError(path, where, f"points must be a list of {{x, y, z}}: {exc}") from None
    if arr.ndim != 2 or len(arr) < 2 or not np.all(np.isfinite(arr)):
        raise MapFormatError(path, where, f"needs >= 2 finite points, got {len(arr)}")
    return arr


class CityToLocal:
    """City (UTM offset) metres -> tmerc-on-the-origin metres, and back; vectorized."""

    def __init__(self, city: str) -> None:
        lat, lon, zone = CITY_ORIGINS[city]
        self.origin = GeoOrigin(lat_deg=lat, lon_deg=lon)
        utm = pyproj.CRS.from_proj4(f"+proj=utm +zone={zone} +ellps=WGS84 +datum=WGS84 +units=m")
        local = pyproj.CRS.from_proj4(projection_string(self.origin))
        self._fwd = pyproj.Transformer.from_crs(utm, local, always_xy=True)
        self._inv = pyproj.Transformer.from_crs(local, utm, always_xy=True)
        to_utm = pyproj.Transformer.from_crs("EPSG:4326", utm, always_xy=True)
        self._origin_utm = np.array(to_utm.transform(lon, lat), dtype=np.float64)

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        u = np.asarray(xy, np.float64)[:, :2] + self._origin_utm
        x, y = self._fwd.transform(u[:, 0], u[:, 1])
        return np.stack([x, y], axis=1)

    def inverse(self, xy: np.ndarray) -> np.ndarray:
        u = np.asarray(xy, np.float64)[:, :2]
        x, y = self._inv.transform(u[:, 0], u[:, 1])
        return np.stack([x, y], axis=1) - self._origin_utm

    def heading_offset_rad(self, xy: np.ndarray) -> np.ndarray:
        """Angle of the city +x axis in the local frame at each point (grid convergence), [N]."""
        d = self(np.asarray(xy)[:, :2] + [1.0, 0.0]) - self(xy)
        return np.arctan2(d[:, 1], d[:, 0])


def _identity(xy: np.ndarray) -> np.ndarray:
    return np.asarray(xy, np.float64)[:, :2]


def read_poses(path: Path) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(timestamp_ns, [qw, qx, qy, qz], [tx, ty, tz]) per row of city_SE3_egovehicle.feather."""
    import pyarrow.feather as feather

    table = feather.read_table(path)
    need = ["timestamp_ns", "qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m"]
    missing = [c for c in need if c not in table.column_names]
    if missing:
        raise MapFormatError(path, "columns", f"missing {missing}")
    cols = {c: table.column(c).to_numpy() for c in need}
    order = np.argsort(cols["timestamp_ns"], kind="stable")
    q = np.stack([cols[c] for c in ("qw", "qx", "qy", "qz")], axis=1)[order].astype(np.float64)
    t = np.stack([cols[c] for c in ("tx_m", "ty_m", "tz_m")], axis=1)[order].astype(np.float64)
    ts = cols["timestamp_ns"][order].astype(np.int64)
    return [(int(ts[i]), q[i], t[i]) for i in range(len(ts))]


_WARP_STEP_M = 10.0  # node spacing of the interpolated map -> raster-pixel warp
_WARP_MARGIN_M = 200.0  # nodes this far past the raster on every side


def _ground_height_fn(
    npy: Path,
    sim2_json: Path,
    local_to_city: Callable[[np.ndarray], np.ndarray],
    city_to_local: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Callable[[np.ndarray], np.ndarray]:
    """The ground z at map-frame xy [N, 2] -> [N], bilinear in the height raster.

    With `city_to_local` (the local frame: a transverse Mercator on the map origin) the
    map -> raster-pixel warp is smooth but costs a pyproj call per look-up, which the ray
    caster makes thousands of times per sweep. It is then tabulated once on a 10 m grid over
    the raster (and 200 m past it) and interpolated bilinearly, linear beyond the grid: the
    warp is a rotation and scale to within ~1e-6 per km, so the interpolated pixel position
    is off by < 1e-3 px on the grid and ~3e-3 px a kilometre past it (tests/maps/test_av2.py
    measures it against pyproj)."""
    raster = np.load(npy).astype(np.float64)
    sim = json.loads(sim2_json.read_text())
    rot = np.asarray(sim["R"], np.float64).reshape(2, 2)
    trans = np.asarray(sim["t"], np.float64).reshape(2)
    scale = float(sim["s"])
    # Cells off the mapped area are NaN; take the nearest mapped cell so a ray cast off the
    # road still finds a ground (av2-api returns NaN there).
    nan = ~np.isfinite(raster)
    if nan.any() and (~nan).any():
        idx = ndimage.distance_transform_edt(nan, return_distances=False, return_indices=True)
        raster = raster[tuple(idx)]

    def to_pixel(xy_m: np.ndarray) -> np.ndarray:
        """Map-frame xy [N, 2] -> continuous (col, row) [N, 2] (av2-api Sim(2): s * (R p + t))."""
        city = local_to_city(np.asarray(xy_m, np.float64).reshape(-1, 2))
        return scale * (city @ rot.T + trans) - 0.5  # pixel i covers [i, i+1): centres at i + 0.5

    warp = (
        to_pixel
        if city_to_local is None
        else _TabulatedWarp(
            to_pixel, _raster_bounds(raster.shape, scale, rot, trans, city_to_local)
        )
    )

    def ground_height(xy_m: np.ndarray) -> np.ndarray:
        img = warp(xy_m)
        return bilinear_sample(raster, img[:, 0], img[:, 1])

    return ground_height


def _raster_bounds(
    shape: tuple[int, ...],
    scale: float,
    rot: np.ndarray,
    trans: np.ndarray,
    city_to_local: Callable[[np.ndarray], np.ndarray],
) -> tuple[float, float, float, float]:
    """(min x, min y, max x, max y) of the raster's corners in the map frame."""
    h, w = shape[:2]
    px = np.array([[0, 0], [w, 0], [0, h], [w, h]], np.float64)
    city = (px / scale - trans) @ rot  # R orthonormal: p = R^T (q / s - t)
    xy = city_to_local(city)
    return (*xy.min(axis=0), *xy.max(axis=0))


class _TabulatedWarp:
    """`warp` ([N, 2] -> [N, 2], smooth) tabulated on a 10 m grid over `bounds` plus a 200 m
    margin and interpolated bilinearly (linearly extrapolated outside the grid)."""

    def __init__(
        self, warp: Callable[[np.ndarray], np.ndarray], bounds: tuple[float, float, float, float]
    ) -> None:
        self.x0, self.y0 = bounds[0] - _WARP_MARGIN_M, bounds[1] - _WARP_MARGIN_M
        nx = int(np.ceil((bounds[2] + _WARP_MARGIN_M - self.x0) / _WARP_STEP_M)) + 1
        ny = int(np.ceil((bounds[3] + _WARP_MARGIN_M - self.y0) / _WARP_STEP_M)) + 1
        gx, gy = np.meshgrid(
            self.x0 + _WARP_STEP_M * np.arange(nx), self.y0 + _WARP_STEP_M * np.arange(ny)
        )
        nodes = np.column_stack([gx.ravel(), gy.ravel()])
        self.table = np.ascontiguousarray(warp(nodes).reshape(ny, nx, 2))

    def __call__(self, xy_m: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy_m, np.float64).reshape(-1, 2)
        out = np.empty((len(xy), 2))
        _warp_points(np.ascontiguousarray(xy), self.x0, self.y0, self.table, out)
        return out


@njit(cache=True, nogil=True)
def _warp_point(x, y, x0, y0, table):  # pragma: no cover - jitted
    """Bilinear interpolation of the warp table [ny, nx, 2] at map point (x, y)."""
    ny, nx = table.shape[0], table.shape[1]
    u = (x - x0) / _WARP_STEP_M
    v = (y - y0) / _WARP_STEP_M
    i = min(max(int(np.floor(u)), 0), nx - 2)
    j = min(max(int(np.floor(v)), 0), ny - 2)
    fu, fv = u - i, v - j
    a = (1 - fu) * table[j, i, 0] + fu * table[j, i + 1, 0]
    b = (1 - fu) * table[j + 1, i, 0] + fu * table[j + 1, i + 1, 0]
    c = (1 - fu) * table[j, i, 1] + fu * table[j, i + 1, 1]
    d = (1 - fu) * table[j + 1, i, 1] + fu * table[j + 1, i + 1, 1]
    return (1 - fv) * a + fv * b, (1 - fv) * c + fv * d


@njit(cache=True, nogil=True)
def _warp_points(xy, x0, y0, table, out):  # pragma: no cover - jitted
    for k in range(xy.shape[0]):
        out[k, 0], out[k, 1] = _warp_point(xy[k, 0], xy[k, 1], x0, y0, table)


def load_av2(log_dir: str | Path, *, frame: Frame = "local", seed: int = 0) -> World:
    """An AV2 log directory -> World (GT map, road graph, recorded trajectory, ground height).

    `seed` draws the paint wear; `frame` as in the module docstring.
    """
    if frame not in ("local", "city"):
        raise ValueError(f"frame must be 'local' or 'city', got {frame!r}")
    files = find_log_files(log_dir)
    try:
        data = json.loads(files.map_json.read_text())
    except json.JSONDecodeError as exc:
        raise MapFormatError(files.map_json, "file", f"invalid JSON: {exc}") from None
    for key in ("lane_segments", "pedestrian_crossings", "drivable_areas"):
        if not isinstance(data.get(key), dict):
            raise MapFormatError(files.map_json, key, "missing or not an object")
    if files.city in CITY_ORIGINS:
        proj = CityToLocal(files.city)
        origin = proj.origin
        to_map = proj if frame == "local" else _identity
        to_city = proj.inverse if frame == "local" else _identity
    else:
        if frame == "local":
            raise MapFormatError(files.map_json, "city", f"unknown AV2 city {files.city!r}")
        proj, origin, to_map, to_city = None, None, _identity, _identity
    rng = np.random.default_rng(seed)
    path = files.map_json

    # Lane segments: dividers, paint and the road graph.
    segs = data["lane_segments"]
    marked: list[tuple[np.ndarray, str]] = []
    lane_ids: list[int] = []
    lanes: list[np.ndarray] = []
    raw_succ: list[list[int]] = []
    for sid, seg in segs.items():
        where = f"lane_segment {sid}"
        try:
            left = to_map(_xy(path, where + " left_lane_boundary", seg["left_lane_boundary"]))
            right = to_map(_xy(path, where + " right_lane_boundary", seg["right_lane_boundary"]))
            marks = (seg["left_lane_mark_type"], seg["right_lane_mark_type"])
        except KeyError as exc:
            raise MapFormatError(path, where, f"missing field {exc}") from None
        for pts, mark in zip((left, right), marks, strict=True):
            if mark != "NONE":
                marked.append((pts, str(mark)))
        if seg.get("lane_type", "VEHICLE") in DRIVE_LANE_TYPES:
            lane_ids.append(int(seg.get("id", sid)))
            lanes.append(centerline(left, right))
            raw_succ.append([int(s) for s in seg.get("successors") or []])
    index = {lid: i for i, lid in enumerate(lane_ids)}
    successors = {i: tuple(index[s] for s in succ if s in index) for i, succ in enumerate(raw_succ)}

    keep = dedupe_polylines([p for p, _ in marked])
    marked = [marked[i] for i in keep]
    paint = []
    for pts, mark in marked:
        paint += line_paint(
            pts,
            pattern="dashed" if mark.startswith("DASHED") else "solid",
            double=mark.startswith("DOUBLE"),
            phase_m=float(rng.uniform(0, 12)),
        )
    elements: list[MapElement] = [
        MapElement(DIVIDER, p, element_id=f"divider:{k}")
        for k, p in enumerate(merge_polylines([p for p, _ in marked]))
    ]

    # Crossings.
    stripes = []
    for cid, pc in data["pedestrian_crossings"].items():
        where = f"pedestrian_crossing {cid}"
        try:
            e1 = to_map(_xy(path, where + " edge1", pc["edge1"]))
            e2 = to_map(_xy(path, where + " edge2", pc["edge2"]))
        except KeyError as exc:
            raise MapFormatError(path, where, f"missing field {exc}") from None
        ring = crossing_ring(e1, e2)
        if ring is None:
            raise MapFormatError(path, where, "edges span no area")
        elements.append(MapElement(PED_CROSSING, ring, element_id=f"ped_crossing:{cid}"))
        stripes += crossing_stripes(e1, e2)

    # Drivable area: the union's outline is the boundary class.
    polys = []
    for aid, da in data["drivable_areas"].items():
        where = f"drivable_area {aid}"
        if "area_boundary" not in da:
            raise MapFormatError(path, where, "missing field 'area_boundary'")
        ring = to_map(_xy(path, where, da["area_boundary"]))
        if len(ring) < 3:
            raise MapFormatError(path, where, "needs >= 3 points")
        polys.append(shapely.make_valid(Polygon(ring)))
    # Tile seams leave sub-centimetre slivers between areas: a 2 cm closing removes them.
    drivable = (
        shapely.unary_union(polys)
        .buffer(0.02, join_style="mitre")
        .buffer(-0.02, join_style="mitre")
    )
    for k, ring in enumerate(outline_polylines(drivable)):
        elements.append(MapElement(BOUNDARY, ring, element_id=f"boundary:{k}"))

    # Curbs as height steps at the boundary: a sidewalk band outside the drivable area.
    raised = shapely.difference(drivable.buffer(SIDEWALK_M), drivable)
    surface = Surface(
        drivable=drivable,
        raised=raised,
        paint=tuple(with_wear(paint + stripes, rng)),
    )

    trajectory = None
    if files.poses.is_file():
        rows = read_poses(files.poses)
        if rows:
            xy = np.array([t[:2] for _, _, t in rows])
            new_xy = to_map(xy)
            dyaw = (
                proj.heading_offset_rad(xy)
                if (proj is not None and frame == "local")
                else np.zeros(len(xy))
            )
            trajectory = []
            for (ts, q, t), p_xy, a in zip(rows, new_xy, dyaw, strict=True):
                pose = Pose.from_quaternion(t, *q, timestamp_ns=ts)
                c, s = np.cos(a), np.sin(a)
                rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
                trajectory.append(Pose(rz @ pose.rotation, np.array([p_xy[0], p_xy[1], t[2]]), ts))
            trajectory = tuple(trajectory)

    ground = None
    if files.ground_npy is not None and files.ground_sim2 is not None:
        ground = _ground_height_fn(
            files.ground_npy, files.ground_sim2, to_city, proj if frame == "local" else None
        )

    return World(
        name=f"av2:{files.log_dir.name}",
        gt=VectorMap(tuple(elements), frame="map", origin=origin),
        surface=surface,
        lanes=tuple(lanes),
        successors=successors,
        trajectory=trajectory,
        ground_height=ground,
    )


def lane_ids(log_dir: str | Path) -> list[int]:
    """AV2 lane-segment ids in the order `load_av2` lists World.lanes (for cross-referencing)."""
    files = find_log_files(log_dir)
    segs = json.loads(files.map_json.read_text())["lane_segments"]
    return [
        int(s.get("id", k))
        for k, s in segs.items()
        if s.get("lane_type", "VEHICLE") in DRIVE_LANE_TYPES
    ]


__all__ = ["CITY_ORIGINS", "Av2LogFiles", "find_log_files", "lane_ids", "load_av2", "read_poses"]
