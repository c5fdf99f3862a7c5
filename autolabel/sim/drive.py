"""Ego drives: lane following along the road graph, or a recorded trajectory, sampled at 10 Hz.

A route chains lane centerlines through `World.successors`, choosing at random where a lane
branches (turns at intersections). The chained polyline is resampled and smoothed (the joints
between lanes are not tangent-continuous), a speed profile follows a target speed in 5-15 m/s
with curve (lateral acceleration) and acceleration limits, and the poses carry the path heading.
A drive may also stop on the way (`stop_prob`: brake to a standstill, wait, pull away), as a
car does at crossings and junctions: it stops short of the first pedestrian crossing on its way
when there is one, so it waits at the junction with the crossings around it, the scene a log
recorded in town is full of (the AV2 logs: median 3.3-6.3 m/s, two of the three at rest for a
while, 3.7 crossings per keyframe against 1.0 in our default procedural drives).
base_link sits on the ground (z = ground height), also when a recorded trajectory is followed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation, Slerp

from autolabel.elements import Pose
from autolabel.grid import PED_CROSSING
from autolabel.world import World

DEFAULT_START_NS = 1_700_000_000_000_000_000
_STEP_M = 0.25  # path resampling
_SMOOTH_M = 2.0  # Gaussian smoothing of the chained lanes (sigma)
_LAT_ACCEL = 2.5  # m/s^2, comfortable cornering
_ACCEL, _DECEL = 1.5, 2.5  # m/s^2
_STOP_SHORT_M = 4.0  # base_link comes to rest this far before a crossing (front bumper ~2 m)


@dataclass(frozen=True, eq=False)
class Drive:
    """Ego poses (base_link -> map) at `rate_hz`; `keyframes` indexes the 2 Hz samples."""

    poses: tuple[Pose, ...]
    keyframes: tuple[int, ...]
    rate_hz: float


def resample_by_step(points_m: np.ndarray, step_m: float) -> np.ndarray:
    """[N, 2] polyline -> [M, 2] points every `step_m` of arc length (ends kept)."""
    pts = np.asarray(points_m, dtype=np.float64)[:, :2]
    seg = np.hypot(*np.diff(pts, axis=0).T)
    pts = pts[np.concatenate([[True], seg > 1e-9])]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    n = max(2, int(np.ceil(s[-1] / step_m)) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(t, s, pts[:, 0]), np.interp(t, s, pts[:, 1])], axis=1)


def _interior_lanes(world: World, margin_m: float) -> set[int]:
    """Lanes lying wholly at least `margin_m` inside the map's extent.

    Map sources end somewhere (a generated layout at its frame, a Lanelet2 file at its edge):
    there, roads stop and curbs end in open space, which real logs never show. Drives keep a
    patch's half-length away from it when the map is big enough to allow it.
    """
    x0, y0, x1, y1 = world.bounds_m()
    out = set()
    for i, ln in enumerate(world.lanes):
        xy = np.asarray(ln)[:, :2]
        if (
            (xy[:, 0] >= x0 + margin_m).all()
            and (xy[:, 0] <= x1 - margin_m).all()
            and (xy[:, 1] >= y0 + margin_m).all()
            and (xy[:, 1] <= y1 - margin_m).all()
        ):
            out.add(i)
    return out


def lane_route(
    world: World,
    *,
    length_m: float,
    rng: np.random.Generator,
    tries: int = 16,
    edge_margin_m: float = 30.0,
) -> np.ndarray:
    """A random route [N, 2] along the lane graph, about `length_m` long (shorter at a dead end:
    the longest of `tries` random starts is kept). Routes stay on lanes `edge_margin_m` inside
    the map's extent when there are any (see _interior_lanes)."""
    if not world.lanes:
        raise ValueError(f"world {world.name!r} has no lanes and no trajectory to drive along")
    lengths = np.array(
        [np.hypot(*np.diff(np.asarray(ln)[:, :2], axis=0).T).sum() for ln in world.lanes]
    )
    interior = _interior_lanes(world, edge_margin_m)
    allowed = interior or set(range(len(world.lanes)))
    weight = np.array([lengths[i] + 1.0 if i in allowed else 0.0 for i in range(len(lengths))])
    p = weight / weight.sum()
    best = None
    for _ in range(tries):
        lane = int(rng.choice(len(world.lanes), p=p))
        first = resample_by_step(world.lanes[lane], _STEP_M)
        start = int(rng.integers(0, max(1, len(first) // 2)))
        parts, total = [first[start:]], (len(first) - start) * _STEP_M
        visited = {lane}
        while total < length_m:
            nxt = [j for j in world.successors.get(lane, ()) if j in allowed]
            if not nxt:
                break
            fresh = [j for j in nxt if j not in visited] or nxt
            lane = int(rng.choice(fresh))
            visited.add(lane)
            piece = resample_by_step(world.lanes[lane], _STEP_M)
            parts.append(piece)
            total += len(piece) * _STEP_M
        route = np.vstack(parts)
        if best is None or total > best[0]:
            best = (total, route)
        if total >= length_m:
            break
    assert best is not None
    return best[1]


def speed_profile(
    path_m: np.ndarray, *, target_mps: float, dead_end: bool, stops: Sequence[int] = ()
) -> np.ndarray:
    """Speeds [N] along an evenly spaced path: target, curve-limited, acceleration-limited,
    0 at the path indices `stops` (and at the end of a dead end)."""
    d1 = np.gradient(path_m, axis=0)
    d2 = np.gradient(d1, axis=0)
    denom = np.maximum(np.hypot(d1[:, 0], d1[:, 1]) ** 3, 1e-12)
    kappa = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / denom
    v = np.minimum(target_mps, np.sqrt(_LAT_ACCEL / np.maximum(kappa, 1e-6)))
    ds = np.hypot(*np.diff(path_m, axis=0).T)
    if dead_end:
        v[-1] = 0.0
    v[list(stops)] = 0.0
    for i in range(1, len(v)):
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2 * _ACCEL * ds[i - 1]))
    for i in range(len(v) - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * _DECEL * ds[i]))
    return v


def _ground_z(world: World, xy: np.ndarray) -> np.ndarray:
    if world.ground_height is None:
        return np.zeros(len(xy))
    return np.asarray(world.ground_height(xy), dtype=np.float64).reshape(-1)


WHEELBASE_M, TRACK_M = 2.8, 1.6  # where the body rests on the ground: wheel contact points


def body_rotations(world: World, xy: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Rotations [N, 3, 3] (base_link -> map) of a car at `xy` [N, 2] heading `yaw` [N] that
    rests on the ground under its wheels: pitched and rolled with the ground (a car's body
    follows the road; a level base_link on a 3 % grade would put the road 0.45 m off at 15 m
    ahead). Flat ground (no `ground_height`): yaw only."""
    c, s = np.cos(yaw), np.sin(yaw)
    n = len(xy)
    rot = np.zeros((n, 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1.0
    if world.ground_height is None or n == 0:
        return rot
    fwd = np.stack([c, s], axis=1)
    left = np.stack([-s, c], axis=1)
    hl, ht = WHEELBASE_M / 2, TRACK_M / 2
    dz_fwd = (_ground_z(world, xy + hl * fwd) - _ground_z(world, xy - hl * fwd)) / WHEELBASE_M
    dz_left = (_ground_z(world, xy + ht * left) - _ground_z(world, xy - ht * left)) / TRACK_M
    # axes of the body in the map frame: x along the ground ahead, y along it to the left,
    # z their cross product (the ground normal)
    x_ax = np.column_stack([fwd, dz_fwd])
    y_ax = np.column_stack([left, dz_left])
    x_ax /= np.linalg.norm(x_ax, axis=1, keepdims=True)
    z_ax = np.cross(x_ax, y_ax)
    z_ax /= np.linalg.norm(z_ax, axis=1, keepdims=True)
    y_ax = np.cross(z_ax, x_ax)
    return np.stack([x_ax, y_ax, z_ax], axis=2)


def follow_trajectory(
    trajectory: tuple[Pose, ...], *, seconds: float, rate_hz: float, start_ns: int | None = None
) -> list[Pose]:
    """Recorded poses resampled at `rate_hz` (linear position, slerp rotation) for up to
    `seconds` from `start_ns` (default: the first recorded pose)."""
    traj = sorted(trajectory, key=lambda p: p.timestamp_ns)
    ts = np.array([p.timestamp_ns for p in traj], dtype=np.int64)
    if len(traj) < 2 or ts[-1] <= ts[0]:
        raise ValueError("a trajectory needs at least two poses with increasing timestamps")
    t0 = int(ts[0] if start_ns is None else start_ns)
    period_ns = int(round(1e9 / rate_hz))
    n = int(np.floor(min(seconds * 1e9, ts[-1] - t0) / period_ns)) + 1
    if n < 1 or t0 < ts[0]:
        raise ValueError(f"start_ns {t0} is outside the trajectory [{ts[0]}, {ts[-1]}]")
    q = np.array([traj[i].rotation for i in range(len(traj))])
    slerp = Slerp((ts - ts[0]) * 1e-9, Rotation.from_matrix(q))
    sample = t0 + period_ns * np.arange(n, dtype=np.int64)
    rel = (sample - ts[0]) * 1e-9
    rots = slerp(rel).as_matrix()
    trans = np.stack(
        [np.interp(rel, (ts - ts[0]) * 1e-9, [p.translation[k] for p in traj]) for k in range(3)],
        axis=1,
    )
    return [Pose(rots[i], trans[i], int(sample[i])) for i in range(n)]


def _stop_before_crossing(
    world: World, path: np.ndarray, lo_m: float, hi_m: float, fallback_m: float
) -> int:
    """The path index `_STOP_SHORT_M` before the first point of `path` inside a pedestrian
    crossing of `world.gt` between `lo_m` and `hi_m` along it; else the index at `fallback_m`."""
    s = np.arange(len(path)) * _STEP_M
    crossings = [e.geometry() for e in world.gt if e.class_id == PED_CROSSING]
    if crossings:
        area = shapely.union_all([shapely.make_valid(g) for g in crossings])
        inside = shapely.contains_xy(area, path[:, 0], path[:, 1])
        hit = np.flatnonzero(inside & (s >= lo_m + _STOP_SHORT_M) & (s <= hi_m))
        if len(hit):
            return int(hit[0] - round(_STOP_SHORT_M / _STEP_M))
    return min(int(fallback_m / _STEP_M), len(path) - 1)


def plan_drive(
    world: World,
    *,
    seconds: float = 20.0,
    rate_hz: float = 10.0,
    keyframe_hz: float = 2.0,
    seed: int = 0,
    speed_mps: tuple[float, float] = (5.0, 15.0),
    stop_prob: float = 0.0,
    stop_s: tuple[float, float] = (2.0, 8.0),
    start_ns: int = DEFAULT_START_NS,
) -> Drive:
    """A drive through `world`: its recorded trajectory when it has one, else lane following
    at a target speed drawn from `speed_mps`; with probability `stop_prob` it comes to rest
    once for a time drawn from `stop_s` seconds: short of the first pedestrian crossing it
    meets in the first 10-80 % of its way, or, with none there, at a random point of the
    first 10-60 %."""
    if seconds <= 0 or rate_hz <= 0:
        raise ValueError(f"seconds and rate_hz must be positive, got {seconds}, {rate_hz}")
    if not 0 < speed_mps[0] <= speed_mps[1]:
        raise ValueError(f"speed_mps must be (low, high) with 0 < low <= high, got {speed_mps}")
    if not 0.0 <= stop_prob <= 1.0:
        raise ValueError(f"stop_prob must be in [0, 1], got {stop_prob}")
    if not 0 <= stop_s[0] <= stop_s[1]:
        raise ValueError(f"stop_s must be (low, high) with 0 <= low <= high, got {stop_s}")
    ratio = rate_hz / keyframe_hz
    if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
        raise ValueError(f"rate_hz {rate_hz} must be a whole multiple of keyframe_hz {keyframe_hz}")
    if world.trajectory:
        poses = follow_trajectory(world.trajectory, seconds=seconds, rate_hz=rate_hz)
        if world.ground_height is not None:
            # recorded ego origins need not be on the ground (AV2's is the rear axle, 0.26 m
            # above its ground raster); simulated base_link is, so the sensor mount stays true
            xy = np.array([p.translation[:2] for p in poses])
            z = _ground_z(world, xy)
            poses = [
                Pose(p.rotation, np.array([p.translation[0], p.translation[1], zi]), p.timestamp_ns)
                for p, zi in zip(poses, z, strict=True)
            ]
    else:
        rng = np.random.default_rng(seed)
        target = float(rng.uniform(*speed_mps))
        raw = lane_route(world, length_m=target * seconds + 20.0, rng=rng)
        path = resample_by_step(raw, _STEP_M)
        sigma = _SMOOTH_M / _STEP_M
        path = np.stack([gaussian_filter1d(path[:, k], sigma, mode="nearest") for k in range(2)], 1)
        path = resample_by_step(path, _STEP_M)
        dead_end = len(path) * _STEP_M < target * seconds
        stops: list[int] = []
        # drawn only when asked for, so drives without stops stay what they were
        if stop_prob > 0 and rng.random() < stop_prob:
            way_m = min(target * seconds, len(path) * _STEP_M)
            at_m = rng.uniform(0.1, 0.6) * way_m
            stops = [_stop_before_crossing(world, path, 0.1 * way_m, 0.8 * way_m, at_m)]
            dwell = float(rng.uniform(*stop_s))
        v = speed_profile(path, target_mps=target, dead_end=dead_end, stops=stops)
        ds = np.hypot(*np.diff(path, axis=0).T)
        dt = ds / np.maximum(0.5 * (v[1:] + v[:-1]), 0.05)
        t_path = np.concatenate([[0.0], np.cumsum(dt)])
        s_path = np.concatenate([[0.0], np.cumsum(ds)])
        t_knots, s_knots = t_path, s_path  # time -> distance along the path
        if stops:  # at rest at path[i] from t_path[i] for `dwell` seconds
            i = stops[0]
            t_knots = np.concatenate(
                [t_path[: i + 1], [t_path[i] + dwell], t_path[i + 1 :] + dwell]
            )
            s_knots = np.concatenate([s_path[: i + 1], [s_path[i]], s_path[i + 1 :]])
        n = int(np.floor(seconds * rate_hz + 1e-9)) + 1
        t = np.arange(n) / rate_hz
        s = np.interp(t, t_knots, s_knots)  # holds the last point after a dead end
        xy = np.stack([np.interp(s, s_path, path[:, 0]), np.interp(s, s_path, path[:, 1])], 1)
        d = np.gradient(path, axis=0)
        heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        yaw = np.interp(s, s_path, heading)
        z = _ground_z(world, xy)
        period_ns = int(round(1e9 / rate_hz))
        rot = body_rotations(world, xy, yaw)
        poses = [
            Pose(rot[i], np.array([xy[i, 0], xy[i, 1], z[i]], float), start_ns + i * period_ns)
            for i in range(n)
        ]
    keyframes = tuple(range(0, len(poses), int(round(ratio))))
    return Drive(poses=tuple(poses), keyframes=keyframes, rate_hz=rate_hz)
