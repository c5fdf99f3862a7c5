"""LiDAR bird's-eye-view features: sweeps accumulated over time into the ego-centred grid.

A single sweep leaves rings 1-3 m apart at 10-30 m range and its paint is barely brighter than
asphalt (shared/data/README.md); accumulating the sweeps around a keyframe along the trajectory
is what makes markings and curbs visible. So the per-keyframe input is the union of the sweeps
within `window_s` of the keyframe, each moved into the keyframe's ego frame with its own pose.

Channels (all float32, roughly in [0, 1] or [-1, 1], 0 where nothing was observed):
  intensity_mean, intensity_max   log-scaled LiDAR intensity (0-255 sensor scale)
  density                         log-scaled point count per cell
  height_min, height_max, height_mean   z above the fitted road surface, / HEIGHT_SCALE_M
  height_spread                   z standard deviation within the cell, / HEIGHT_SCALE_M
  observed                        1 where the cell holds at least one point
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass

import numba
import numpy as np

from autolabel.elements import Pose
from autolabel.grid import BevGrid

BEV_CHANNELS: tuple[str, ...] = (
    "intensity_mean",
    "intensity_max",
    "density",
    "height_min",
    "height_max",
    "height_mean",
    "height_spread",
    "observed",
)
NUM_BEV_CHANNELS = len(BEV_CHANNELS)
HEIGHT_SCALE_M = 0.5  # a 0.15 m curb step becomes 0.3 in the height channels
_LOG_256 = float(np.log(256.0))
_DENSITY_REF = 64.0  # points per cell that saturate the density channel
# moving objects (BevConfig.drop_moving, _moving_cells): a point this far above the road
# stands in its cell; a cell is transient where it is seen free of standing points in at
# least MOVING_MIN_FREE sweeps and stood in at most MOVING_MAX_SHARE of the sweeps seeing it
MOVING_HEIGHT_M = 0.5
MOVING_LOW_M = 0.25  # in a transient cell, nothing above this is kept (curbs are 0.1-0.2 m)
MOVING_MIN_FREE = 2
MOVING_MAX_SHARE = 0.5


@dataclass(frozen=True)
class BevConfig:
    """How keyframe inputs are built."""

    # sweeps within +-window_s of the keyframe: polymap_v14, trained on +-1 s, scores per frame
    # 0.580 / 0.612 / 0.620 / 0.631 / 0.626 at +-1 / 1.5 / 2 / 3 / 4 s on the tuning drives and
    # its fused maps peak at 2 s (0.704; docs/experiments/2026-12-20-lidar-window-2s.md)
    window_s: float = 2.0
    max_height_m: float = 3.0  # points above the road surface by more than this are dropped
    # leave out the returns of objects that move through the window (_moving_cells): the tuning
    # drives gain per frame 0.620 -> 0.632 with polymap_v14 and 0.638 -> 0.652 with v23b, the
    # Lanelet2 drives too (docs/experiments/2026-12-20-moving-objects-dropped.md)
    drop_moving: bool = True

    def __post_init__(self) -> None:
        if self.window_s < 0:
            raise ValueError(f"window_s must be >= 0, got {self.window_s}")


def points_xyzi(points: np.ndarray) -> np.ndarray:
    """A POINT_DTYPE (or any x, y, z, intensity structured) array -> float32 [N, 4]."""
    if points.dtype.names is None:
        arr = np.asarray(points, dtype=np.float32)
        if arr.ndim != 2 or arr.shape[1] < 4:
            raise ValueError(f"points must be structured or [N, >=4], got shape {arr.shape}")
        return np.ascontiguousarray(arr[:, :4])
    missing = [f for f in ("x", "y", "z", "intensity") if f not in points.dtype.names]
    if missing:
        raise ValueError(f"points lack fields {missing}")
    out = np.empty((len(points), 4), dtype=np.float32)
    for i, name in enumerate(("x", "y", "z", "intensity")):
        out[:, i] = points[name]
    return out


@numba.njit(cache=True, nogil=True, inline="always")
def _moved_cell(pts, i, rot, trans, x_max, y_max, res, h, w):  # pragma: no cover - jitted
    """Point i moved by (rot, trans) and its flat cell index (-1 outside the grid or not
    finite). The cell arithmetic is BevGrid.cell_of's, inlined for speed (tests check they agree)."""
    px, py, pz = pts[i, 0], pts[i, 1], pts[i, 2]
    x = rot[0, 0] * px + rot[0, 1] * py + rot[0, 2] * pz + trans[0]
    y = rot[1, 0] * px + rot[1, 1] * py + rot[1, 2] * pz + trans[1]
    z = rot[2, 0] * px + rot[2, 1] * py + rot[2, 2] * pz + trans[2]
    c = np.floor((y_max - y) / res)
    r = np.floor((x_max - x) / res)
    if not (0 <= r < h and 0 <= c < w) or not (np.isfinite(z) and np.isfinite(pts[i, 3])):
        return x, y, z, -1
    return x, y, z, int(r) * w + int(c)


@numba.njit(cache=True, nogil=True)
def _pass_min(pts, rot, trans, x_max, y_max, res, h, w, z_min):  # pragma: no cover - jitted
    """Per-cell minimum z of the points moved by (rot, trans)."""
    for i in range(pts.shape[0]):
        _, _, z, k = _moved_cell(pts, i, rot, trans, x_max, y_max, res, h, w)
        if k >= 0 and z < z_min[k]:
            z_min[k] = z


@numba.njit(cache=True, nogil=True)
def _gather(
    pts, pts_li, rot, trans, x_max, y_max, res, h, w, z_min, cell, xyz, li
):  # pragma: no cover
    """_pass_min that also keeps the points that land in the grid, in order: their cell, moved
    xyz and log intensity (`pts_li`, _log_intensity's) into `cell`, `xyz`, `li` (each sized
    len(pts)); returns how many. The statistics pass reads these instead of moving every
    point of the sweep again."""
    n = 0
    for i in range(pts.shape[0]):
        x, y, z, k = _moved_cell(pts, i, rot, trans, x_max, y_max, res, h, w)
        if k < 0:
            continue
        if z < z_min[k]:
            z_min[k] = z
        cell[n] = k
        xyz[n, 0], xyz[n, 1], xyz[n, 2] = x, y, z
        li[n] = pts_li[i]
        n += 1
    return n


@numba.njit(cache=True, nogil=True)
def _log_intensity(pts, out):  # pragma: no cover - jitted
    """The intensity channels' log scale of each point's intensity (0-255 clipped) -> [0, 1]."""
    for i in range(pts.shape[0]):
        out[i] = np.log1p(min(max(pts[i, 3], 0.0), 255.0)) / 5.545177444479562  # log(256)


def log_intensity(pts: np.ndarray) -> np.ndarray:
    """float64 [N] log-scaled intensity of float32 [N, 4] points (computed once per sweep: a
    sweep falls in the windows of several keyframes)."""
    out = np.empty(len(pts))
    _log_intensity(pts, out)
    return out


@numba.njit(cache=True, nogil=True)
def _rel_height(xyz, n, profile, x0, dx, lateral, out):  # pragma: no cover - jitted
    """Height of each of n gathered points above the road surface (RoadSurface's along-road
    profile, sampled every dx from x0, plus its lateral terms) into out."""
    last = profile.shape[0] - 1
    for j in range(n):
        f = (xyz[j, 0] - x0) / dx
        i = min(max(int(np.floor(f)), 0), last - 1)
        t = min(max(f - i, 0.0), 1.0)
        u, v = xyz[j, 0] / _SURF_U_M, xyz[j, 1] / _SURF_V_M
        ground = profile[i] + t * (profile[i + 1] - profile[i])
        out[j] = xyz[j, 2] - (ground + lateral[0] * v + lateral[1] * v * v + lateral[2] * u * v)


@numba.njit(cache=True, nogil=True)
def _occupancy(cell, rel, n, max_h, high_m, occupied, seen):  # pragma: no cover - jitted
    """One sweep's cells: `occupied` where a point stands more than high_m above the road
    (and not above max_h, the overhangs), `seen` where it has any kept point."""
    for j in range(n):
        if rel[j] > max_h:
            continue
        seen[cell[j]] = True
        if rel[j] > high_m:
            occupied[cell[j]] = True


@numba.njit(cache=True, nogil=True)
def _accumulate(cell, rel, li, n, max_h, skip, transient, low_m, st):  # pragma: no cover
    """Accumulate per-cell statistics st [H*W, 7] of n gathered points: count, sum and max of
    log intensity, min / max / sum / sum of squares of the height above the road surface
    (`rel`, _rel_height's). Left out: points above max_h, points in cells where `skip` is
    set, and points above low_m in cells where `transient` is set."""
    for j in range(n):
        k = cell[j]
        r = rel[j]
        if r > max_h or skip[k] or (transient[k] and r > low_m):
            continue  # overhangs: trees, signs, bridges; moving objects
        c = st[k]
        c[0] += 1.0
        c[1] += li[j]
        if li[j] > c[2]:
            c[2] = li[j]
        if r < c[3]:
            c[3] = r
        if r > c[4]:
            c[4] = r
        c[5] += r
        c[6] += r * r


# the road surface _surface_fit fits, which the height channels are measured from; sample
# caches record it (datagen) so that one cache never holds two; "quadratic", the fit before,
# lay 1-2 m under a street climbing away from a flat junction (7fab2350), and caches that
# record no surface are over it (docs/experiments/2026-12-21-road-surface.md)
ROAD_SURFACE = "spline"
_SURF_U_M, _SURF_V_M = 30.0, 15.0  # coordinate scales of the surface fit (the default patch)
_SURF_RIDGE = 0.001  # per kept cell: keeps the curvature terms near 0 where the data is thin
_SURF_KNOT_M = 15.0  # knot spacing of the along-road profile: a grade change within ~15 m
_SURF_BEND = 0.001  # per kept cell: weight of the profile's second differences
_SURF_STEP_M = 0.1  # the profile's sampling for _rel_height (linear between samples)


@dataclass(frozen=True)
class RoadSurface:
    """The LiDAR BEV's road surface under the patch: z = P(x) + a v + b v^2 + c u v with
    u = x / 30 m, v = y / 15 m, P a cubic spline along the ego's heading (knots every
    _SURF_KNOT_M) sampled every `dx` from `x0` (`profile`), (a, b, c) = `lateral`."""

    x0: float
    dx: float
    profile: np.ndarray
    lateral: np.ndarray

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Surface height at ego-frame points (float64, any shape)."""
        x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
        grid_x = self.x0 + self.dx * np.arange(len(self.profile))
        u, v = x / _SURF_U_M, y / _SURF_V_M
        a, b, c = self.lateral
        return np.interp(x, grid_x, self.profile) + a * v + b * v * v + c * u * v


def _spline_basis(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Cubic B-spline basis [N, K] over [lo, hi], uniform knots about _SURF_KNOT_M apart
    (x outside is clipped onto the ends)."""
    from scipy.interpolate import BSpline

    n_span = max(int(np.ceil((hi - lo) / _SURF_KNOT_M - 1e-9)), 1)
    inner = np.linspace(lo, hi, n_span + 1)
    step = inner[1] - inner[0]
    knots = np.concatenate([lo - step * np.arange(3, 0, -1), inner, hi + step * np.arange(1, 4)])
    return BSpline.design_matrix(np.clip(x, lo, hi), knots, 3).toarray()


_SLAB_M = 3.0  # the starting profile: a low percentile of the lowest points per 3 m along x


def _slab_profile(x: np.ndarray, z: np.ndarray, basis: np.ndarray, grid: BevGrid) -> np.ndarray:
    """Spline coefficients of the starting profile: the 20th percentile of the cells' lowest
    points in each _SLAB_M slab across the patch (the road where a slab sees it), fitted by
    least squares with a ridge toward the patch-wide percentile. A start at one height would
    keep the trimmed fit from ever reaching a street that climbs 1-2 m away from it."""
    edges = np.arange(grid.x_min_m, grid.x_max_m + _SLAB_M, _SLAB_M)
    slab = np.clip(np.digitize(x, edges) - 1, 0, len(edges) - 2)
    base = float(np.percentile(z, 20))
    target = np.full(len(z), base)
    for s in np.unique(slab):
        m = slab == s
        if m.sum() >= 10:
            target[m] = np.percentile(z[m], 20)
    k = basis.shape[1]
    lam = np.sqrt(1e-3 * len(z))
    coef = np.linalg.solve(basis.T @ basis + lam * lam * np.eye(k), basis.T @ (target - base))
    return coef + base


def _surface_fit(z_min: np.ndarray, grid: BevGrid) -> RoadSurface:
    """The road surface (RoadSurface) fitted to the per-cell lowest points `z_min` [H*W]
    (inf where unobserved): iteratively trimmed least squares to the low cells (the road),
    ignoring cars, walls and raised areas.

    Along the heading a cubic spline with knots every 15 m, across it a quadratic: real
    streets crest, sag and are crowned, and where a street climbs away from a flat junction
    a quadratic over the 60 m patch lies 1-2 m under the road (7fab2350; `experiments/ground_fit.py`),
    the road reads as raised and drop_moving sees no car pass. Still a smooth surface, not a
    local one, so curbs and sidewalks stay positive: the profile's second differences and the
    lateral curvature carry a ridge, which makes the surface a plane where the road seen is a
    strip or the data is thin.
    """
    w = grid.shape[1]
    xs = grid.x_min_m + _SURF_STEP_M * np.arange(
        int(round((grid.x_max_m - grid.x_min_m) / _SURF_STEP_M)) + 1
    )
    flat = np.nonzero(np.isfinite(z_min))[0]
    if len(flat) < 6:  # next to nothing seen: level at the lowest point
        low = float(z_min[flat].min()) if len(flat) else 0.0
        return RoadSurface(grid.x_min_m, _SURF_STEP_M, np.full(len(xs), low), np.zeros(3))
    rr, cc = np.divmod(flat, w)
    xy = grid.to_m(np.stack([cc + 0.5, rr + 0.5], axis=1))
    u, v = xy[:, 0] / _SURF_U_M, xy[:, 1] / _SURF_V_M
    basis = _spline_basis(xy[:, 0], grid.x_min_m, grid.x_max_m)
    k = basis.shape[1]
    a = np.column_stack([basis, v, v * v, u * v])
    z = z_min[flat].astype(np.float64)
    coef = np.zeros(k + 3)
    coef[:k] = _slab_profile(xy[:, 0], z, basis, grid)
    second = np.zeros((k - 2, k + 3))
    for i in range(k - 2):
        second[i, i : i + 3] = (1.0, -2.0, 1.0)
    curv = np.zeros((2, k + 3))
    curv[[0, 1], [k + 1, k + 2]] = 1.0
    for it in range(8):
        res = z - a @ coef
        # Trimmed to the low cells, the band narrowing as the fit settles: a wide band at first
        # lets the surface reach the whole road, the narrow one keeps sidewalks out of it.
        keep = (res < (0.1 if it < 3 else 0.04)) & (res > -0.5)
        if keep.sum() < 6:
            break
        # no lateral curvature until the band has narrowed: a few sidewalk cells far out
        # would lever it up, and the band then creeps onto the sidewalks (the quadratic
        # before did, on a plain 4 % grade: curbs read 0.035 m instead of 0.15 m)
        ridge = _SURF_RIDGE if it >= 4 else 1e3
        pen = np.vstack(
            [np.sqrt(_SURF_BEND * keep.sum()) * second, np.sqrt(ridge * keep.sum()) * curv]
        )
        ak = a[keep]
        # normal equations: 10 unknowns, the penalty rows keep them well posed
        coef = np.linalg.solve(ak.T @ ak + pen.T @ pen, ak.T @ z[keep])
    profile = _spline_basis(xs, grid.x_min_m, grid.x_max_m) @ coef[:k]
    return RoadSurface(grid.x_min_m, _SURF_STEP_M, profile, coef[k:].copy())


def road_ground(points_ego: np.ndarray, grid: BevGrid) -> np.ndarray:
    """The LiDAR BEV's road surface as a ground height per cell [H, W] (float64, the points'
    ego frame), from points (structured or [N, >=4]): the same trimmed fit to the per-cell
    lowest points that bev.py measures its height channels from."""
    pts = points_xyzi(points_ego)
    h, w = grid.shape
    z_min = np.full(h * w, np.inf)
    _pass_min(
        pts, np.eye(3), np.zeros(3), grid.x_max_m, grid.y_max_m, grid.resolution_m, h, w, z_min
    )
    cc, rr = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    xy = grid.to_m(np.stack([cc.ravel(), rr.ravel()], axis=1))
    return _surface_fit(z_min, grid).height(xy[:, 0], xy[:, 1]).reshape(h, w)


def _moving_cells(
    gathered: list[tuple[np.ndarray, np.ndarray, np.ndarray, int]],
    rels: list[np.ndarray],
    cells: int,
    cfg: BevConfig,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """The cells a moving object passed through (bool [cells]) and, per sweep, the cells it
    stood in then (bool [cells]); all False unless cfg.drop_moving.

    A cell is transient when something stands in it (a point more than
    MOVING_HEIGHT_M above the road) in some sweeps of the window while in at least
    MOVING_MIN_FREE others it is seen with nothing standing in it, and the occupied sweeps
    are at most MOVING_MAX_SHARE of those that see it. A car driving through the window is
    such a cell wherever it passed: in the accumulated BEV it leaves a trail of car-height
    returns along its lane (a "ladder" of one rung per sweep,
    docs/experiments/2026-12-20-moving-objects-dropped.md). A pole, wall or parked car stands in
    its cells in every sweep that sees them, and curbs (0.15 m) and sidewalks are never
    "standing". The occupied sweeps' points of a transient cell are
    dropped (all of them: the car's lower body too), and so are its other sweeps' points
    more than MOVING_LOW_M above the road (a bumper at the cell's edge); the ground stays.
    """
    if not cfg.drop_moving:
        none = np.zeros(cells, dtype=np.bool_)
        return none, [none] * len(gathered)
    occupied = np.zeros((len(gathered), cells), dtype=np.bool_)
    seen = np.zeros((len(gathered), cells), dtype=np.bool_)
    for s, ((cell, _xyz, _li, n), rel) in enumerate(zip(gathered, rels, strict=True)):
        _occupancy(cell, rel, n, cfg.max_height_m, MOVING_HEIGHT_M, occupied[s], seen[s])
    n_occ = occupied.sum(axis=0)
    n_free = (seen & ~occupied).sum(axis=0)
    moving = (
        (n_occ > 0) & (n_free >= MOVING_MIN_FREE) & (n_occ <= MOVING_MAX_SHARE * (n_occ + n_free))
    )
    return moving, list(occupied & moving)


def _features(
    sweeps: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
    grid: BevGrid,
    cfg: BevConfig,
) -> np.ndarray:
    """BEV [C, H, W] of point sets float32 [N, 4] (with their `log_intensity`), each moved into
    the ego frame by (rot, trans). Two passes: the lowest point per cell (for the road
    surface fit), keeping the points that land in the grid; then the statistics over those."""
    h, w = grid.shape
    args = (grid.x_max_m, grid.y_max_m, grid.resolution_m, h, w)
    z_min = np.full(h * w, np.inf)
    gathered = []
    for pts, pts_li, rot, trans in sweeps:
        cell = np.empty(len(pts), np.int64)
        xyz = np.empty((len(pts), 3))
        li = np.empty(len(pts))
        n = _gather(pts, pts_li, rot, trans, *args, z_min, cell, xyz, li)
        gathered.append((cell, xyz, li, n))
    surf = _surface_fit(z_min, grid)
    rels = []
    for _cell, xyz, _li, n in gathered:
        rel = np.empty(n)
        _rel_height(xyz, n, surf.profile, surf.x0, surf.dx, surf.lateral, rel)
        rels.append(rel)
    transient, skips = _moving_cells(gathered, rels, h * w, cfg)
    st = np.zeros((h * w, 7))
    st[:, 3], st[:, 4] = np.inf, -np.inf
    for (cell, _xyz, li, n), rel, skip in zip(gathered, rels, skips, strict=True):
        _accumulate(cell, rel, li, n, cfg.max_height_m, skip, transient, MOVING_LOW_M, st)
    st = st.T
    count = st[0]
    obs = count > 0
    safe = np.maximum(count, 1.0)
    mean = st[5] / safe
    spread = np.sqrt(np.maximum(st[6] / safe - mean * mean, 0.0))
    chans = [
        st[1] / safe,
        st[2],
        np.minimum(np.log1p(count) / np.log1p(_DENSITY_REF), 1.0),
        st[3] / HEIGHT_SCALE_M,
        st[4] / HEIGHT_SCALE_M,
        mean / HEIGHT_SCALE_M,
        spread / HEIGHT_SCALE_M,
        obs.astype(np.float64),
    ]
    feats = np.zeros((NUM_BEV_CHANNELS, h, w), dtype=np.float32)
    for k, ch in enumerate(chans):
        feats[k] = np.where(obs, ch, 0.0).reshape(h, w)
    np.clip(feats[3:7], -2.0, cfg.max_height_m / HEIGHT_SCALE_M, out=feats[3:7])
    return feats


def bev_features(points_ego: np.ndarray, grid: BevGrid, cfg: BevConfig | None = None) -> np.ndarray:
    """Rasterize ego-frame points (structured or float32 [N, 4] x, y, z, intensity) -> [C, H, W]."""
    pts = points_xyzi(points_ego)
    return _features([(pts, log_intensity(pts), np.eye(3), np.zeros(3))], grid, cfg or BevConfig())


def in_window(sweep_ns: int, keyframe_ns: int, window_ns: int) -> bool:
    """Whether the sweep at `sweep_ns` is part of the input of the keyframe at `keyframe_ns`
    with a +-`window_ns` window (SweepWindow's rule; datagen counts a keyframe's sweeps by it)."""
    return abs(sweep_ns - keyframe_ns) <= window_ns


class SweepWindow:
    """Streaming accumulation: push sweeps in time order, ask for keyframe point sets.

    Sweeps are moved once into a scene-local map frame (map minus the first pose's translation,
    so float32 keeps millimetres far from the map origin) and kept while they can still fall in
    a keyframe window; memory is bounded by the window, not the log length.
    """

    def __init__(self, *, window_s: float = 1.0, max_points_per_sweep: int | None = None) -> None:
        self.window_ns = int(window_s * 1e9)
        self.max_points_per_sweep = max_points_per_sweep
        self._offset: np.ndarray | None = None
        self._buf: deque[tuple[int, np.ndarray, np.ndarray]] = deque()  # (t, points, log int.)

    def push(self, timestamp_ns: int, ego_pose: Pose, points_ego: np.ndarray) -> None:
        """Add a sweep given in its own ego frame, with the ego pose (base_link -> map) at its time."""
        if self._buf and timestamp_ns < self._buf[-1][0]:
            raise ValueError(f"sweeps out of order: {timestamp_ns} after {self._buf[-1][0]}")
        if self._offset is None:
            self._offset = ego_pose.translation.copy()
        pts = points_xyzi(points_ego)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if self.max_points_per_sweep is not None and len(pts) > self.max_points_per_sweep:
            step = -(-len(pts) // self.max_points_per_sweep)
            pts = pts[::step]
        rot = ego_pose.rotation.astype(np.float32)
        trans = (ego_pose.translation - self._offset).astype(np.float32)
        moved = np.empty_like(pts)
        moved[:, :3] = pts[:, :3] @ rot.T + trans
        moved[:, 3] = pts[:, 3]
        self._buf.append((timestamp_ns, moved, log_intensity(moved)))

    def evict_before(self, timestamp_ns: int) -> None:
        """Drop sweeps that no keyframe at or after `timestamp_ns` can use."""
        while self._buf and self._buf[0][0] < timestamp_ns - self.window_ns:
            self._buf.popleft()

    def _in_window(
        self, timestamp_ns: int, window_s: float | None = None
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """The buffered sweeps within +-window_s of `timestamp_ns` (default: the buffer's
        window); a wider window than the buffer's is refused, its outer sweeps are gone."""
        window_ns = self.window_ns
        if window_s is not None:
            window_ns = int(window_s * 1e9)
            if not 0 <= window_ns <= self.window_ns:
                raise ValueError(
                    f"a keyframe window of {window_s} s must be 0 to the buffer's "
                    f"{self.window_ns / 1e9:g} s"
                )
        return [(p, li) for t, p, li in self._buf if in_window(t, timestamp_ns, window_ns)]

    def _to_ego(self, ego_pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """(rot, trans) taking buffered scene-local points into the frame of `ego_pose`."""
        assert self._offset is not None
        inv = ego_pose.inverse()
        # inv applied to (p + offset) = R^T p + (R^T offset + t_inv)
        return inv.rotation, inv.rotation @ self._offset + inv.translation

    def features_at(
        self,
        timestamp_ns: int,
        ego_pose: Pose,
        grid: BevGrid,
        cfg: BevConfig | None = None,
        *,
        window_s: float | None = None,
    ) -> np.ndarray:
        """The keyframe's BEV input [C, H, W]: every sweep within the window, in its ego frame.
        `window_s`: this keyframe's own window, at most the buffer's (default: the buffer's)."""
        sel = self._in_window(timestamp_ns, window_s)
        if not sel:
            return np.zeros((NUM_BEV_CHANNELS, *grid.shape), dtype=np.float32)
        rot, trans = self._to_ego(ego_pose)
        return _features([(p, li, rot, trans) for p, li in sel], grid, cfg or BevConfig())

    def points_at(self, timestamp_ns: int, ego_pose: Pose) -> np.ndarray:
        """All buffered points within the window of `timestamp_ns`, in that ego frame [N, 4]."""
        sel = self._in_window(timestamp_ns)
        if not sel:
            return np.zeros((0, 4), dtype=np.float32)
        pts = np.concatenate([p for p, _li in sel])
        rot, trans = self._to_ego(ego_pose)
        out = np.empty_like(pts)
        out[:, :3] = pts[:, :3] @ rot.T.astype(np.float32) + trans.astype(np.float32)
        out[:, 3] = pts[:, 3]
        return out


def stream_keyframe_features(
    sweeps: Iterable[tuple[int, Pose, np.ndarray]],
    keyframes: Sequence[tuple[int, Pose]] | None,
    grid: BevGrid,
    cfg: BevConfig | None = None,
    *,
    keyframe_every: int = 5,
    window_of: Callable[[int], float] | None = None,
) -> Iterator[tuple[int, int, Pose, np.ndarray]]:
    """Streaming: sweeps (timestamp_ns, ego pose, points in that ego frame) in time order ->
    (keyframe index, timestamp_ns, ego pose, BEV [C, H, W]) for each keyframe, in time order.

    Keyframes are given as (timestamp_ns, ego pose), or with `keyframes=None` every
    `keyframe_every`-th sweep is one (10 Hz sweeps -> 2 Hz keyframes). A keyframe is emitted as
    soon as a sweep past its window arrives, and sweeps no later keyframe can use are dropped:
    memory is bounded by the window, not the log length. This is the one path from sweeps to
    model input, for training data and labeling alike.

    `window_of(i)`: keyframe i's own window in seconds, at most cfg.window_s (which bounds
    what is buffered): training data with a window drawn per keyframe (datagen's
    WindowRange). None: cfg.window_s for every keyframe.
    """
    cfg = cfg or BevConfig()
    if keyframe_every < 1:
        raise ValueError(f"keyframe_every must be >= 1, got {keyframe_every}")
    window = SweepWindow(window_s=cfg.window_s)
    pending: deque[tuple[int, int, Pose]] = deque()
    if keyframes is not None:
        order = sorted(range(len(keyframes)), key=lambda i: keyframes[i][0])
        pending.extend((i, *keyframes[i]) for i in order)
    found = 0
    for n, (t, pose, pts) in enumerate(sweeps):
        while pending and t > pending[0][1] + window.window_ns:
            i, kt, kpose = pending.popleft()
            w = None if window_of is None else window_of(i)
            yield i, kt, kpose, window.features_at(kt, kpose, grid, cfg, window_s=w)
            window.evict_before(pending[0][1] if pending else t)
        window.push(t, pose, pts)
        if keyframes is None and n % keyframe_every == 0:
            pending.append((found, t, pose))
            found += 1
    for i, kt, kpose in pending:
        w = None if window_of is None else window_of(i)
        yield i, kt, kpose, window.features_at(kt, kpose, grid, cfg, window_s=w)
