"""Vectorized ray casting of one sweep against the ground, curbs and obstacles.

The ground is a height field: road and off-road at the bare ground height g(x, y) (flat when the
World has none), raised areas (sidewalks, medians) at g + curb height, with vertical curb faces
between them. A descending ray is below curb height only between the points A (where it crosses
g + curb) and B (where it reaches g): it hits the top of a raised area at A, a curb face at the
first raised point between A and B, or the ground at B. So each ray costs two plane
intersections and a few raster look-ups along A-B, instead of a march over its whole range.
Obstacles are vertical prisms (boxes for vehicles and buildings, polygons approximating cylinders
for poles and trees), intersected analytically (compiled, numba) only by the rays in their
azimuth window whose current range reaches the footprint, nearest prism first.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numba import njit

from autolabel.sim.materials import ASPHALT, kind_material_id, material_id
from autolabel.sim.surface_raster import RAISED, ROAD, SurfaceRaster, SurfaceWindow
from autolabel.world import Obstacle

GroundFn = Callable[[np.ndarray], np.ndarray]
_SAMPLES = 8  # raster look-ups along A-B (a 0.15 m curb at 20 m range: A-B ~1.6 m, 0.2 m apart)
_BISECT = 4  # refinement steps of a curb-face hit (-> 1/16 of a sample spacing)
_GROUND_ITERS = 3  # secant steps of the ray / height-field intersection on sloped ground


@dataclass(frozen=True, eq=False)
class Prism:
    """An obstacle as a vertical prism: closed footprint ring [E+1, 2], base and top z (map)."""

    ring_m: np.ndarray
    base_z_m: float
    top_z_m: float
    material: int

    @staticmethod
    def from_obstacle(obstacle: Obstacle, ground: GroundFn | None) -> Prism:
        poly = obstacle.footprint
        ring = np.asarray(poly.exterior.coords, dtype=np.float64)[:, :2]
        c = np.asarray(poly.centroid.coords, dtype=np.float64)[:, :2]
        base = float(ground(c)[0]) if ground is not None else 0.0
        return Prism(
            np.ascontiguousarray(ring),
            base,
            base + float(obstacle.height_m),
            kind_material_id(obstacle.kind),
        )


class PrismCache:
    """Prisms of obstacles, kept across sweeps and frames: static obstacles come back every time
    and the ground-height lookup of the base dominates. An entry holds its obstacle, so the id it
    is keyed by stays that obstacle's; the cache empties itself when it grows past max_entries.
    `static`: the World's own obstacles, which `near` always considers (their footprint bounds
    are computed once)."""

    def __init__(
        self,
        ground: GroundFn | None,
        *,
        static: Sequence[Obstacle] = (),
        max_entries: int = 20_000,
    ) -> None:
        self._ground = ground
        self._max = max_entries
        self._prisms: dict[int, tuple[Obstacle, Prism]] = {}
        self._static = tuple(static)
        self._static_bounds = footprint_bounds(self._static)

    def get(self, obstacle: Obstacle) -> Prism:
        hit = self._prisms.get(id(obstacle))
        if hit is not None and hit[0] is obstacle:
            return hit[1]
        if len(self._prisms) > self._max:
            self._prisms.clear()
        prism = Prism.from_obstacle(obstacle, self._ground)
        self._prisms[id(obstacle)] = (obstacle, prism)
        return prism

    def near(self, obstacles: Sequence[Obstacle], xy: np.ndarray, reach_m: float) -> list[Prism]:
        """Prisms of the static obstacles, then `obstacles`, whose footprint's bounding box comes
        within `reach_m` of `xy`, in that order."""
        every = self._static + tuple(obstacles)
        b = np.concatenate([self._static_bounds, footprint_bounds(obstacles)])
        x, y = float(xy[0]), float(xy[1])
        zero = np.zeros(len(b))
        dx = np.maximum(np.maximum(b[:, 0] - x, zero), x - b[:, 2])
        dy = np.maximum(np.maximum(b[:, 1] - y, zero), y - b[:, 3])
        return [self.get(every[i]) for i in np.flatnonzero(dx * dx + dy * dy < reach_m**2)]


def footprint_bounds(obstacles: Sequence[Obstacle]) -> np.ndarray:
    """[N, 4] (minx, miny, maxx, maxy) of the obstacles' footprints."""
    if not obstacles:
        return np.zeros((0, 4))
    return shapely.bounds(np.array([ob.footprint for ob in obstacles], dtype=object))


@dataclass(frozen=True, eq=False)
class RayHits:
    """Per-ray results, each [A, B]: range (inf = no return), material id, paint strength
    (0-255, 0 = none), |cos| of the incidence angle, and whether the ray hit the ground."""

    range_m: np.ndarray
    material: np.ndarray
    paint: np.ndarray
    cos_incidence: np.ndarray
    ground: np.ndarray


def _ground_z(ground: GroundFn | None, xy: np.ndarray) -> np.ndarray:
    if ground is None:
        return np.zeros(len(xy))
    return np.asarray(ground(xy), dtype=np.float64).reshape(-1)


def _plane_range(
    oz: np.ndarray, oxy: np.ndarray, d: np.ndarray, level_m: float, ground: GroundFn | None
) -> np.ndarray:
    """Range t where descending rays (dz < 0) reach g(x, y) + level_m (inf where none is found).

    Secant steps on f(t) = oz + t dz - g - level (a plain fixed point diverges where the ground
    rises almost as fast as a near-horizontal ray descends)."""
    g = _ground_z(ground, oxy)
    t = (g + level_m - oz) / d[:, 2]
    if ground is None:
        return t

    def f(tt: np.ndarray) -> np.ndarray:
        p = oxy + np.clip(tt, 0, 1e4)[:, None] * d[:, :2]
        return oz + tt * d[:, 2] - _ground_z(ground, p) - level_m

    t_prev, f_prev = t * 0.5, f(t * 0.5)
    f_t = f(t)
    for _ in range(_GROUND_ITERS):
        slope = (f_t - f_prev) / np.where(np.abs(t - t_prev) > 1e-9, t - t_prev, 1e-9)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_new = t - f_t / np.where(np.abs(slope) > 1e-9, slope, -1e-9)
        t_new = np.where(np.isfinite(t_new), np.clip(t_new, 0.0, 1e4), t)
        t_prev, f_prev, t = t, f_t, t_new
        f_t = f(t)
    return np.where(np.abs(f_t) < 0.01, t, np.inf)


def _cast_ground(
    o: np.ndarray,
    d: np.ndarray,
    surface: SurfaceRaster | SurfaceWindow,
    curb_m: float,
    ground: GroundFn | None,
    max_range_m: float,
):
    """Ground hits of rays o [N, 3] + t d [N, 3] (all descending): (t, kind, paint, is_face)."""
    n = len(d)
    t_hi = _plane_range(o[:, 2], o[:, :2], d, curb_m, ground)  # A: crossing g + curb
    t_lo = _plane_range(o[:, 2], o[:, :2], d, 0.0, ground)  # B: reaching g
    t_hi = np.maximum(t_hi, 0.0)
    live = (t_hi <= max_range_m) & np.isfinite(t_lo)
    t_end = np.minimum(t_lo, max_range_m)
    frac = np.linspace(0.0, 1.0, _SAMPLES + 1)
    s = t_hi[live, None] + frac[None, :] * (t_end[live] - t_hi[live])[:, None]  # [M, K+1]
    ol, dl = o[live], d[live]
    pts = ol[:, None, :2] + s[..., None] * dl[:, None, :2]
    kind, paint = surface.lookup(pts.reshape(-1, 2))
    kind = kind.reshape(s.shape)
    raised = kind == RAISED
    first = np.where(raised.any(axis=1), raised.argmax(axis=1), _SAMPLES)
    rows = np.arange(len(s))
    t_hit = s[rows, first]
    # reaching the last sample without a raised cell is only a hit when that sample is B itself
    reached = raised.any(axis=1) | (t_lo[live] <= max_range_m)
    face = first > 0
    face &= first < _SAMPLES
    # B itself may be raised (the curb face lies just before it): also a face hit
    face |= (first == _SAMPLES) & raised[:, -1]
    if face.any():
        lo = s[rows[face], first[face] - 1]
        hi = s[rows[face], first[face]]
        of, df = ol[face], dl[face]
        for _ in range(_BISECT):
            mid = 0.5 * (lo + hi)
            k, _p = surface.lookup(of[:, :2] + mid[:, None] * df[:, :2])
            up = k == RAISED
            hi = np.where(up, mid, hi)
            lo = np.where(up, lo, mid)
        t_hit[face] = hi
    k_hit, p_hit = surface.lookup(ol[:, :2] + t_hit[:, None] * dl[:, :2])
    t_out = np.full(n, np.inf)
    kind_out = np.zeros(n, np.uint8)
    paint_out = np.zeros(n, np.uint8)
    face_out = np.zeros(n, bool)
    idx = np.flatnonzero(live)[reached]
    t_out[idx] = t_hit[reached]
    kind_out[idx] = np.where(face[reached], RAISED, k_hit[reached])
    paint_out[idx] = np.where(face[reached], 0, p_hit[reached])
    face_out[idx] = face[reached]
    return t_out, kind_out, paint_out, face_out


@njit(cache=True, nogil=True)
def _inside_ring(ring: np.ndarray, x: float, y: float) -> bool:  # pragma: no cover - jitted
    """Whether (x, y) lies inside the closed ring [E+1, 2] (even-odd rule)."""
    inside = False
    for k in range(ring.shape[0] - 1):
        x0, y0, x1, y1 = ring[k, 0], ring[k, 1], ring[k + 1, 0], ring[k + 1, 1]
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


@njit(cache=True, nogil=True)
def _ray_prism(ox, oy, oz, dx, dy, dz, ring, base_z, top_z):  # pragma: no cover - jitted
    """Nearest entry range (inf = miss) and |cos incidence| of one ray against a prism: the
    nearest side face whose hit lies between base and top, or the roof where a descending ray
    crosses the top plane inside the footprint before any side."""
    t_side = np.inf
    j = 0
    for k in range(ring.shape[0] - 1):
        ex = ring[k + 1, 0] - ring[k, 0]
        ey = ring[k + 1, 1] - ring[k, 1]
        denom = dx * ey - dy * ex  # cross(d, e)
        if abs(denom) <= 1e-12:
            continue
        ax = ring[k, 0] - ox
        ay = ring[k, 1] - oy
        t = (ax * ey - ay * ex) / denom
        u = (ax * dy - ay * dx) / denom
        if u < 0 or u > 1 or t <= 0:
            continue
        z = oz + t * dz
        if z < base_z or z > top_z:
            continue
        if t < t_side:
            t_side = t
            j = k
    ex = ring[j + 1, 0] - ring[j, 0]
    ey = ring[j + 1, 1] - ring[j, 1]
    norm = max(np.sqrt(ex * ex + ey * ey), 1e-9)
    cos_side = abs(dx * (ey / norm) + dy * (-ex / norm))
    if dz < -1e-9:
        t_top = (top_z - oz) / dz
        if t_top > 0 and t_top < t_side and _inside_ring(ring, ox + t_top * dx, oy + t_top * dy):
            return t_top, abs(dz)
    return t_side, cos_side


@njit(cache=True, nogil=True)
def _cast_prism_rays(o, d, ring, base_z, top_z, t_out, cos_out):  # pragma: no cover - jitted
    for i in range(d.shape[0]):
        t_out[i], cos_out[i] = _ray_prism(
            o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2], ring, base_z, top_z
        )


def _cast_prism(o: np.ndarray, d: np.ndarray, prism: Prism) -> tuple[np.ndarray, np.ndarray]:
    """Nearest entry range [N] (inf = miss) and |cos incidence| [N] of rays against a prism."""
    t = np.empty(len(d))
    cos = np.empty(len(d))
    _cast_prism_rays(
        np.asarray(o, np.float64),
        np.asarray(d, np.float64),
        prism.ring_m,
        prism.base_z_m,
        prism.top_z_m,
        t,
        cos,
    )
    return t, cos


@njit(cache=True, nogil=True)
def _cast_prisms_sweep(
    o,
    d,
    n_b,
    az0,
    margin,
    rings,
    ring_start,
    base_z,
    top_z,
    material,
    rng,
    mat,
    paint,
    cos_inc,
    ground_hit,
):  # pragma: no cover - jitted
    """Every prism against the sweep's rays (azimuth-major, n_b beams per column), nearest
    first; a nearer hit overwrites a ray's results in place. Each prism is tested only by the
    columns of its azimuth window (`margin` extra columns each side: a pitched or rolled sensor
    moves the map-frame azimuth of steep beams), and only by the rays whose current range is
    beyond the horizontal distance to its footprint. Prisms that contain the sensor (the ego
    vehicle itself) are skipped."""
    n_p = len(base_z)
    n_az = d.shape[0] // n_b
    step = 2 * np.pi / n_az
    sx, sy = o[0, 0], o[0, 1]
    dist = np.empty(n_p)
    for q in range(n_p):
        ring = rings[ring_start[q] : ring_start[q + 1]]
        best = np.inf
        for k in range(ring.shape[0] - 1):
            ex = ring[k + 1, 0] - ring[k, 0]
            ey = ring[k + 1, 1] - ring[k, 1]
            px, py = sx - ring[k, 0], sy - ring[k, 1]
            ll = ex * ex + ey * ey
            f = min(max((px * ex + py * ey) / ll, 0.0), 1.0) if ll > 0 else 0.0
            best = min(best, np.hypot(px - f * ex, py - f * ey))
        dist[q] = -1.0 if _inside_ring(ring, sx, sy) else best
    for q in np.argsort(dist):
        if dist[q] < 0:
            continue
        ring = rings[ring_start[q] : ring_start[q + 1]]
        n_v = ring.shape[0] - 1
        mx, my = 0.0, 0.0
        for k in range(n_v + 1):
            mx += ring[k, 0] - sx
            my += ring[k, 1] - sy
        c = np.arctan2(my, mx)
        lo_d, hi_d = np.inf, -np.inf
        for k in range(n_v + 1):
            a = np.arctan2(ring[k, 1] - sy, ring[k, 0] - sx) - c
            a = np.arctan2(np.sin(a), np.cos(a))
            lo_d, hi_d = min(lo_d, a), max(hi_d, a)
        lo = int(np.floor((c + lo_d - az0) / step)) - margin
        hi = int(np.ceil((c + hi_d - az0) / step)) + margin
        for col in range(lo, min(hi, lo + n_az - 1) + 1):
            base = (col % n_az) * n_b
            for b in range(n_b):
                i = base + b
                hxy = np.hypot(d[i, 0], d[i, 1])
                if rng[i] * hxy < dist[q] - 1e-6:
                    continue  # something nearer than this footprint already blocks the ray
                t, cs = _ray_prism(
                    o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2], ring, base_z[q], top_z[q]
                )
                if t < rng[i]:
                    rng[i] = t
                    mat[i] = material[q]
                    paint[i] = 0
                    cos_inc[i] = cs
                    ground_hit[i] = False


def cast_sweep(
    *,
    origin_m: np.ndarray,
    beam_offsets_m: np.ndarray,
    dirs_m: np.ndarray,
    surface: SurfaceRaster | SurfaceWindow,
    curb_height_m: float,
    ground: GroundFn | None,
    prisms: Sequence[Prism],
    max_range_m: float,
    raised_material: str,
    offroad_material: str,
    ground_range_m: float | None = None,
) -> RayHits:
    """Cast one sweep in the map frame.

    `origin_m` [3] sensor origin, `beam_offsets_m` [B] vertical offset per beam, `dirs_m`
    [A, B, 3] unit directions (azimuth-major, column a at azimuth az0 + a * 2 pi / A). Obstacles
    that contain the sensor are ignored (the ego vehicle itself). Ground hits are cast up to
    `ground_range_m` (default `max_range_m`): grazing ground returns beyond ~100 m hardly ever
    come back, and the raster tiles they need dominate the cost.
    """
    n_az, n_b, _ = dirs_m.shape
    o = np.broadcast_to(origin_m[None, None, :], (n_az, n_b, 3)).copy()
    o[..., 2] += beam_offsets_m[None, :]
    o = o.reshape(-1, 3)
    d = dirs_m.reshape(-1, 3)
    rng = np.full(len(d), np.inf)
    mat = np.zeros(len(d), np.uint8)
    paint = np.zeros(len(d), np.uint8)
    cos_inc = np.zeros(len(d))
    ground_hit = np.zeros(len(d), bool)
    down = np.flatnonzero(d[:, 2] < -1e-6)
    if len(down):
        reach = max_range_m if ground_range_m is None else min(ground_range_m, max_range_m)
        t, kind, p, face = _cast_ground(o[down], d[down], surface, curb_height_m, ground, reach)
        rng[down] = t
        ground_mat = np.array(
            [material_id(offroad_material), material_id(ASPHALT), material_id(raised_material)],
            np.uint8,
        )
        mat[down] = ground_mat[kind]
        paint[down] = p
        # a curb face is vertical: incidence from the horizontal part of the ray
        cos_inc[down] = np.where(face, np.hypot(d[down, 0], d[down, 1]), -d[down, 2])
        ground_hit[down] = np.isfinite(t)
    assert ROAD == 1 and RAISED == 2  # the ground_mat table above relies on the kind codes
    az0 = float(np.arctan2(dirs_m[0, 0, 1], dirs_m[0, 0, 0]))
    # how far any ray's map azimuth strays from its column's nominal one (0 for a level sensor)
    az = np.arctan2(dirs_m[..., 1], dirs_m[..., 0])
    nominal = az0 + np.arange(n_az)[:, None] * (2 * np.pi / n_az)
    stray = np.abs(np.angle(np.exp(1j * (az - nominal)))).max()
    margin = 1 + int(np.ceil(stray / (2 * np.pi / n_az)))
    if prisms:
        rings = np.concatenate([p.ring_m for p in prisms]).astype(np.float64)
        ring_start = np.cumsum([0] + [len(p.ring_m) for p in prisms])
        _cast_prisms_sweep(
            o,
            d,
            n_b,
            az0,
            margin,
            rings,
            ring_start,
            np.array([p.base_z_m for p in prisms], np.float64),
            np.array([p.top_z_m for p in prisms], np.float64),
            np.array([p.material for p in prisms], np.uint8),
            rng,
            mat,
            paint,
            cos_inc,
            ground_hit,
        )
    rng[rng > max_range_m] = np.inf
    shape = (n_az, n_b)
    return RayHits(
        rng.reshape(shape),
        mat.reshape(shape),
        paint.reshape(shape),
        cos_inc.reshape(shape),
        ground_hit.reshape(shape),
    )
