"""Map elements, vector maps, poses, and clipping of a map to an ego patch.

An element's geometry is an [N, 2] float64 array of (x, y) metres. Dividers and boundaries are
open polylines (N >= 2); a ped_crossing is a closed polygon given by its exterior ring WITHOUT
the repeated closing vertex (N >= 3). The frame ("map" or "ego") belongs to the VectorMap.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon, box

from autolabel.grid import CLASSES, POLYGON_CLASSES, BevGrid


@dataclass(frozen=True, eq=False)
class MapElement:
    """One map element. `points` [N, 2] metres; polygons without the closing vertex."""

    class_id: int
    points: np.ndarray
    score: float = 1.0
    element_id: str | None = None
    attrs: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.class_id not in range(len(CLASSES)):
            raise ValueError(f"class_id must be in 0..{len(CLASSES) - 1}, got {self.class_id}")
        pts = np.asarray(self.points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"points must be [N, 2], got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("points contain NaN or inf")
        if self.is_polygon and len(pts) > 3 and np.allclose(pts[0], pts[-1]):
            pts = pts[:-1]
        need = 3 if self.is_polygon else 2
        if len(pts) < need:
            raise ValueError(f"a {self.class_name} needs at least {need} points, got {len(pts)}")
        pts.setflags(write=False)
        object.__setattr__(self, "points", pts)

    @property
    def class_name(self) -> str:
        return CLASSES[self.class_id]

    @property
    def is_polygon(self) -> bool:
        return self.class_id in POLYGON_CLASSES

    def closed_points(self) -> np.ndarray:
        """Polygons with the closing vertex appended; polylines unchanged."""
        if self.is_polygon:
            return np.vstack([self.points, self.points[:1]])
        return self.points

    def geometry(self) -> LineString | Polygon:
        return Polygon(self.points) if self.is_polygon else LineString(self.points)

    def length_m(self) -> float:
        d = np.diff(self.closed_points(), axis=0)
        return float(np.hypot(d[:, 0], d[:, 1]).sum())

    def with_points(self, points: np.ndarray) -> MapElement:
        return replace(self, points=points)


@dataclass(frozen=True)
class GeoOrigin:
    """Geodetic origin of a map frame (WGS84 degrees, metres)."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        if not (-90.0 <= self.lat_deg <= 90.0 and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"origin out of range: lat {self.lat_deg}, lon {self.lon_deg}")


@dataclass(frozen=True)
class VectorMap:
    """A set of elements in one frame ("map" or "ego")."""

    elements: tuple[MapElement, ...]
    frame: str = "map"
    origin: GeoOrigin | None = None

    def __iter__(self) -> Iterator[MapElement]:
        return iter(self.elements)

    def __len__(self) -> int:
        return len(self.elements)

    def of_class(self, class_id: int) -> list[MapElement]:
        return [e for e in self.elements if e.class_id == class_id]

    def counts(self) -> dict[str, int]:
        return {name: len(self.of_class(i)) for i, name in enumerate(CLASSES)}


def _quat_to_matrix(qw: float, qx: float, qy: float, qz: float) -> np.ndarray:
    q = np.array([qw, qx, qy, qz], dtype=np.float64)
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < 1e-9:
        raise ValueError(f"invalid quaternion {q.tolist()}")
    w, x, y, z = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True, eq=False)
class Pose:
    """A rigid transform child -> parent (e.g. base_link -> map) at `timestamp_ns`.

    `rotation` [3, 3], `translation` [3]. Applying it maps child-frame points to the parent.
    """

    rotation: np.ndarray
    translation: np.ndarray
    timestamp_ns: int = 0

    @staticmethod
    def from_quaternion(
        translation: Iterable[float],
        qw: float,
        qx: float,
        qy: float,
        qz: float,
        timestamp_ns: int = 0,
    ) -> Pose:
        return Pose(
            _quat_to_matrix(qw, qx, qy, qz), np.asarray(list(translation), float), timestamp_ns
        )

    @staticmethod
    def from_xy_yaw(
        x: float, y: float, yaw_rad: float, z: float = 0.0, timestamp_ns: int = 0
    ) -> Pose:
        c, s = np.cos(yaw_rad), np.sin(yaw_rad)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return Pose(rot, np.array([x, y, z], float), timestamp_ns)

    @staticmethod
    def identity(timestamp_ns: int = 0) -> Pose:
        return Pose(np.eye(3), np.zeros(3), timestamp_ns)

    @property
    def yaw_rad(self) -> float:
        return float(np.arctan2(self.rotation[1, 0], self.rotation[0, 0]))

    def quaternion(self) -> tuple[float, float, float, float]:
        """(w, x, y, z) of the rotation."""
        m = self.rotation
        w = np.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
        x = np.copysign(np.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
        y = np.copysign(np.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
        z = np.copysign(np.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
        return float(w), float(x), float(y), float(z)

    def matrix(self) -> np.ndarray:
        out = np.eye(4)
        out[:3, :3] = self.rotation
        out[:3, 3] = self.translation
        return out

    def inverse(self) -> Pose:
        rt = self.rotation.T
        return Pose(rt, -rt @ self.translation, self.timestamp_ns)

    def compose(self, other: Pose) -> Pose:
        """self ∘ other: apply `other` first (other: a->b, self: b->c gives a->c)."""
        return Pose(
            self.rotation @ other.rotation,
            self.rotation @ other.translation + self.translation,
            self.timestamp_ns,
        )

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform [N, 3] points (or [N, 2], taken at z = 0, returning [N, 2])."""
        pts = np.asarray(points, dtype=np.float64)
        if pts.shape[-1] == 2:
            return pts @ self.rotation[:2, :2].T + self.translation[:2]
        return pts @ self.rotation.T + self.translation

    def inverse_apply_2d(self, points: np.ndarray) -> np.ndarray:
        """Target-frame points [N, 2] -> the source-frame points at z = 0 [N, 2] that the 2D
        `apply` takes to them: its exact inverse.

        This is how map-frame ground points (GT vectors) come into an ego frame whose z = 0 is
        the ground under the car. It is NOT `inverse().apply(points)` for a tilted pose: that
        takes the points at map z = 0, so a car pitched by 1.5 deg at z = 67 m (AV2 city
        frames) would see the map shifted by 1.8 m.
        """
        pts = np.asarray(points, dtype=np.float64)
        return np.linalg.solve(self.rotation[:2, :2], (pts - self.translation[:2]).T).T


def _line_pieces(geom: shapely.Geometry) -> list[np.ndarray]:
    out = []
    for part in shapely.get_parts(shapely.line_merge(geom) if not geom.is_empty else geom):
        if isinstance(part, LineString) and part.length > 0:
            out.append(np.asarray(part.coords)[:, :2])
    return out


def _polygon_rings(geom: shapely.Geometry) -> list[np.ndarray]:
    out = []
    for part in shapely.get_parts(geom):
        if isinstance(part, Polygon) and part.area > 0:
            ring = np.asarray(part.exterior.coords)[:-1, :2]
            out.append(ring)
    return out


def clip_to_patch(vector_map: VectorMap, ego_pose: Pose | None, grid: BevGrid) -> VectorMap:
    """The elements of a map-frame map inside the ego patch, in the ego frame.

    `ego_pose` is base_link -> map (None when the map is already in the ego frame). As
    MapTR/StreamMapNet build per-sample GT: a polyline cut by the patch becomes several pieces,
    crossings become the clipped polygons, boundaries the clipped lines.
    """
    patch = box(*grid.bounds_m)
    out: list[MapElement] = []
    for el in vector_map:
        pts = ego_pose.inverse_apply_2d(el.points) if ego_pose is not None else el.points
        if el.is_polygon:
            geom = shapely.make_valid(Polygon(pts))
            pieces = _polygon_rings(shapely.intersection(geom, patch))
        else:
            pieces = _line_pieces(shapely.intersection(LineString(pts), patch))
        for k, piece in enumerate(pieces):
            if len(piece) < (3 if el.is_polygon else 2):
                continue
            eid = (
                el.element_id
                if len(pieces) == 1 or el.element_id is None
                else f"{el.element_id}:{k}"
            )
            out.append(replace(el, points=piece, element_id=eid))
    return VectorMap(tuple(out), frame="ego", origin=vector_map.origin)
