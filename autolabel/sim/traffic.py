"""Road users a map source does not describe: cars parked along the kerbs, vehicles queued and
moving in the lanes, pedestrians on the crossings.

A real street is full of them: in the real 7fab2350 sweeps a vehicle stands in most lanes and
parked cars line both kerbs, and v31 (trained on near-empty streets) draws curbs around them
(docs/experiments/2026-12-24-real-traffic.md). `place_traffic` puts them near the ego's drive
at the densities of a `TrafficConfig`, deterministically per seed:

- parked cars along the kerbs (the drivable area's outline), on straight stretches only, with
  gaps at driveways and either side of hydrants (small posts on the sidewalk), clear of the
  pedestrian crossings;
- queued vehicles standing in a lane short of its end (the junction), clear of the crossings;
  moving vehicles along the lane graph;
- pedestrians walking across a crossing or standing on it.

Parked and queued cars and standing pedestrians are static obstacles; moving vehicles and
walking pedestrians are `Traffic.movers`, whose boxes change with time. Nothing here marks
them: the LiDAR input tells a moving object from a standing one by its returns
(autolabel.bev's drop_moving: a cell occupied in some sweeps of the window and free in
others), as it must on a real log. None of them is ever part of the World's GT map.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Point, Polygon
from shapely.prepared import prep

from autolabel.elements import Pose
from autolabel.grid import PED_CROSSING
from autolabel.sim.clutter import oriented_box
from autolabel.sim.drive import resample_by_step
from autolabel.world import Obstacle, World

CAR_L_M, CAR_W_M = 4.6, 1.9
_STEP_M = 0.25  # movers' route sampling
_PED_RADIUS_M = 0.3
_HYDRANT_RADIUS_M, _HYDRANT_H_M = 0.2, 0.8
# a car's profile: (share of its length, width inset m, top: m above the ground, or <= 0 for
# m below its roof); the tiers shift rearward with their shortening (the cabin sits back)
_CAR_TIERS = ((1.0, 0.0, 0.75), (0.9, 0.05, 0.95), (0.65, 0.15, -0.25), (0.45, 0.25, 0.0))
_EGO_JUNCTION_M = 30.0  # a junction entry this close to the ego's track has its lights
_LANE_FREE_M = 0.6  # a parked car keeps this far from every lane centreline
_KERB_GAP_M = 0.25  # a parked car's side stands this far in from the kerb
_STRAIGHT_DEG = 10.0  # a kerb is straight where its heading turns less than this


@dataclass(frozen=True)
class TrafficConfig:
    """How much traffic a simulated street holds, near the ego's drive (within `range_m`).

    Measured against the real 7fab2350 keyframe (`experiments/traffic_bands.py`,
    docs/experiments/2026-12-24-real-traffic.md): the share of drivable cells with a point
    0.3-2.5 m above the road, one sweep, at 0-10 / 10-20 / 20-30 m from the ego, is real
    0.087 / 0.016 / 0.090, with these defaults 0.065 / 0.045 / 0.040 (mean of 8 seeds), and
    0.000 / 0.006 / 0.021 with the six moving vehicles the simulator had before. The
    densities are a busy US street's (the AV2 logs' cities): most kerb space taken, a queue
    at half the red lights, a pedestrian or so per crossing.
    """

    # share of the kerb's parking slots (one car length plus 1 m each) with a car in them,
    # where parking is allowed (straight kerb, no driveway, hydrant or crossing)
    parked_fill: float = 0.6
    driveway_every_m: float = 30.0  # mean kerb length between driveway gaps
    driveway_width_m: tuple[float, float] = (3.0, 6.0)
    hydrant_every_m: float = 80.0  # mean kerb length between hydrants
    hydrant_clear_m: float = 3.0  # no parking this close to a hydrant, either side
    # no parking within 20 ft (6.1 m) of a crosswalk or an intersection, the usual US rule (the
    # AV2 logs are US cities); queued cars stop 1 m short of a crossing
    crossing_clear_m: float = 6.0
    corner_clear_m: float = 6.0  # the kerb must run straight this far beyond a parked car
    # vehicles moving along the lane graph, per 100 m of lane centreline
    moving_per_100m: float = 1.5
    # queues standing at junction entries: the share of entries with one, and its mean length
    # (vehicles; it runs back through the lanes before the entry)
    queue_share: float = 0.5
    queue_mean: float = 3.0
    speed_mps: tuple[float, float] = (4.0, 12.0)
    pedestrians_per_crossing: float = 1.0  # mean (Poisson) per crossing
    walking_share: float = 0.7  # of them walk across at walk_mps, the rest stand
    walk_mps: tuple[float, float] = (1.0, 1.6)
    range_m: float = 80.0  # traffic within this of the ego's path (the BEV patch reaches 34 m)

    def __post_init__(self) -> None:
        for name in ("parked_fill", "queue_share", "walking_share"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"TrafficConfig.{name} must be in [0, 1], got {v}")
        for name in ("driveway_every_m", "hydrant_every_m", "range_m"):
            v = getattr(self, name)
            if not v > 0:
                raise ValueError(f"TrafficConfig.{name} must be positive, got {v}")
        for name in ("hydrant_clear_m", "crossing_clear_m", "corner_clear_m"):
            v = getattr(self, name)
            if not v >= 0:
                raise ValueError(f"TrafficConfig.{name} must be >= 0, got {v}")
        for name in ("moving_per_100m", "pedestrians_per_crossing"):
            v = getattr(self, name)
            if not v >= 0:
                raise ValueError(f"TrafficConfig.{name} must be >= 0, got {v}")
        if not self.queue_mean >= 1:
            raise ValueError(
                f"TrafficConfig.queue_mean must be >= 1 vehicle, got {self.queue_mean}"
            )
        for name in ("driveway_width_m", "speed_mps", "walk_mps"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(
                    f"TrafficConfig.{name} must be (low, high) with 0 < low <= high, got {(lo, hi)}"
                )


@dataclass(frozen=True, eq=False)
class Mover:
    """A road user moving along `route` [N, 2] (at _STEP_M steps) at `speed_mps` from `start_m`
    along it; it stops at the route's end."""

    route: np.ndarray
    speed_mps: float
    start_m: float
    width_m: float  # a pedestrian's body (a car is `vehicle`'s)
    height_m: float
    kind: str


@dataclass(frozen=True, eq=False)
class Traffic:
    """Standing road users (`static`) and moving ones (`movers`)."""

    static: tuple[Obstacle, ...] = ()
    movers: tuple[Mover, ...] = ()

    def obstacles_at(self, t_s: float, *, ego: Polygon | None = None) -> tuple[Obstacle, ...]:
        """The movers' footprints at time `t_s`; those overlapping `ego` (the ego's body, map
        frame) are left out, as nobody drives or walks through the ego."""
        out = []
        for m in self.movers:
            s = m.start_m + m.speed_mps * t_s
            i = int(np.clip(s / _STEP_M, 0, len(m.route) - 2))
            p, q = m.route[i], m.route[i + 1]
            if m.kind == "pedestrian":
                parts: tuple[Obstacle, ...] = (
                    Obstacle(Point(p).buffer(m.width_m / 2, quad_segs=2), m.height_m, m.kind),
                )
            else:
                parts = vehicle(p, float(np.arctan2(q[1] - p[1], q[0] - p[0])), m.height_m)
            if ego is not None and parts[0].footprint.intersects(ego):
                continue
            out.extend(parts)
        return tuple(out)


def vehicle(center_xy: np.ndarray, yaw_rad: float, height_m: float) -> tuple[Obstacle, ...]:
    """A car as stacked boxes (_CAR_TIERS): body, hood and boot, the cabin's lower part, the
    roof up to `height_m`. One box shows a roof-height LiDAR its facing wall and a line of its
    roof; tops at four heights catch the beams a real car's sloped hood, windows and roof do:
    20.5 m from an av2 sensor a single box fills 22 of its ~97 footprint cells with points
    0.3-2.5 m up, the stacked car 54 (experiments/car_cells.py)."""
    c = np.asarray(center_xy, dtype=np.float64)[:2]
    fwd = np.array([np.cos(yaw_rad), np.sin(yaw_rad)])
    out = []
    for frac_l, inset_w, top in _CAR_TIERS:
        h = height_m + top if top <= 0 else min(top, height_m)
        box = oriented_box(
            c - 0.1 * (1 - frac_l) * CAR_L_M * fwd, yaw_rad, frac_l * CAR_L_M, CAR_W_M - inset_w
        )
        out.append(Obstacle(box, h, "car"))
    return tuple(out)


def _crossings(world: World) -> shapely.Geometry:
    polys = [shapely.make_valid(e.geometry()) for e in world.gt if e.class_id == PED_CROSSING]
    return shapely.union_all(polys) if polys else shapely.Polygon()


def _gaps(
    length_m: float, every_m: float, width: tuple[float, float], rng
) -> list[tuple[float, float]]:
    """Intervals (start, end) along a kerb `length_m` long, a Poisson process `every_m` apart."""
    out = []
    s = rng.exponential(every_m)
    while s < length_m:
        w = rng.uniform(*width)
        out.append((s - w / 2, s + w / 2))
        s += w / 2 + rng.exponential(every_m)
    return out


def _parked(
    world: World,
    region: shapely.Geometry,
    keep_clear: shapely.Geometry,
    crossings: shapely.Geometry,
    cfg: TrafficConfig,
    rng: np.random.Generator,
) -> list[Obstacle]:
    """Cars parked along the kerbs in `region` and the hydrants between them."""
    road = shapely.make_valid(world.surface.drivable)
    road_in = prep(road.buffer(-0.05))
    # a parked car leaves the travel lanes' centres free: a kerb lane wide enough to park in
    # (AV2's run 2.8-2.9 m from the kerb in 7fab2350) takes cars, a narrow one (1.75 m) none
    lanes = shapely.union_all([shapely.LineString(np.asarray(ln)[:, :2]) for ln in world.lanes])
    no_park = prep(
        shapely.union_all(
            [keep_clear, crossings.buffer(cfg.crossing_clear_m), lanes.buffer(_LANE_FREE_M)]
        )
    )
    region_p = prep(region)
    slot = CAR_L_M + 1.0
    out: list[Obstacle] = []
    # the kerbs: every ring of the drivable area (in a street grid the blocks are its holes)
    rings = [
        shapely.LineString(r.coords)
        for g in shapely.get_parts(road)
        if isinstance(g, Polygon)
        for r in (g.exterior, *g.interiors)
    ]
    for ring in rings:
        n = int(ring.length // slot)
        if n < 1 or not region_p.intersects(ring):
            continue
        blocked = _gaps(ring.length, cfg.driveway_every_m, cfg.driveway_width_m, rng)
        half = CAR_L_M / 2
        for s_h, _ in _gaps(ring.length, cfg.hydrant_every_m, (0.0, 0.0), rng):
            p, heading = _along(ring, s_h)
            outward = _outward(road, p, heading)
            if outward is not None:
                q = p + outward * (_HYDRANT_RADIUS_M + 0.4)
                out.append(
                    Obstacle(
                        Point(q).buffer(_HYDRANT_RADIUS_M, quad_segs=2), _HYDRANT_H_M, "hydrant"
                    )
                )
            blocked.append((s_h - cfg.hydrant_clear_m, s_h + cfg.hydrant_clear_m))
        fill = rng.random(n)
        for k in range(n):
            s = (k + 0.5) * slot
            if fill[k] >= cfg.parked_fill:
                continue
            if any(a - half < s < b + half for a, b in blocked):
                continue
            p, heading = _along(ring, s)
            if not region_p.contains(Point(p)):
                continue
            reach = half + cfg.corner_clear_m
            turns = [
                abs((_along(ring, s + d)[1] - heading + np.pi) % (2 * np.pi) - np.pi)
                for d in (-reach, -half, half, reach)
            ]
            if np.degrees(max(turns)) > _STRAIGHT_DEG:
                continue  # at or near a corner: a junction mouth
            outward = _outward(road, p, heading)
            if outward is None:
                continue
            c = p - outward * (_KERB_GAP_M + CAR_W_M / 2)
            car = oriented_box(c, heading, CAR_L_M, CAR_W_M)
            if not road_in.contains(car) or no_park.intersects(car):
                continue
            out.extend(vehicle(c, heading, float(rng.uniform(1.4, 1.9))))
    return out


def _along(ring: shapely.LineString, s: float) -> tuple[np.ndarray, float]:
    """The point of `ring` at arc length `s` (wrapped) and the ring's heading there."""
    length = ring.length
    a = np.asarray(ring.interpolate((s - 0.5) % length).coords[0][:2])
    b = np.asarray(ring.interpolate((s + 0.5) % length).coords[0][:2])
    p = np.asarray(ring.interpolate(s % length).coords[0][:2])
    return p, float(np.arctan2(b[1] - a[1], b[0] - a[0]))


def _outward(road: shapely.Geometry, p: np.ndarray, heading: float) -> np.ndarray | None:
    """The unit normal at kerb point `p` pointing out of the drivable area (None where both or
    neither side is road: a sliver)."""
    n = np.array([np.sin(heading), -np.cos(heading)])
    a = shapely.contains_xy(road, *(p + 0.5 * n))
    b = shapely.contains_xy(road, *(p - 0.5 * n))
    if a == b:
        return None
    return -n if a else n


def _lane_vehicles(
    world: World,
    region: shapely.Geometry,
    keep_clear: shapely.Geometry,
    crossings: shapely.Geometry,
    parked: Sequence[Obstacle],
    cfg: TrafficConfig,
    seconds: float,
    rng: np.random.Generator,
    ego_poses: Sequence[Pose] = (),
) -> tuple[list[Obstacle], list[Mover]]:
    """Vehicles queued at junction entries and moving along the lane graph, in `region`;
    queued ones keep clear of the parked cars."""
    static: list[Obstacle] = []
    movers: list[Mover] = []
    cars = [o.footprint for o in parked if o.kind == "car"]
    parked_fp = shapely.union_all(cars) if cars else Polygon()
    no_stand = prep(shapely.union_all([keep_clear, crossings.buffer(1.0), parked_fp.buffer(0.3)]))
    region_p = prep(region)
    paths = [resample_by_step(np.asarray(ln)[:, :2], _STEP_M) for ln in world.lanes]
    lengths = [len(p) * _STEP_M for p in paths]
    for i, path in enumerate(paths):
        inside = shapely.contains_xy(region, path[:, 0], path[:, 1])
        for s0 in np.sort(
            rng.uniform(
                0.0, lengths[i], rng.poisson(cfg.moving_per_100m * inside.sum() * _STEP_M / 100.0)
            )
        ):
            v = float(rng.uniform(*cfg.speed_mps))
            route = _route_from(world, paths, i, s0, v * seconds + 10.0, rng)
            movers.append(Mover(route, v, 0.0, CAR_W_M, float(rng.uniform(1.4, 2.4)), "car"))
    # queues: at the lanes entering a junction (more than one way on, or a crossing at the
    # end), back through the lanes before; whoever would stand on a crossing or in the ego's
    # way waits behind it
    preds: dict[int, list[int]] = {}
    for i, nxt in sorted(world.successors.items()):
        for j in nxt:
            preds.setdefault(j, []).append(i)
    near_crossing = prep(crossings.buffer(8.0))
    ego = _ego_track(ego_poses)
    taken: list[Polygon] = []
    for i, path in enumerate(paths):
        if not region_p.contains(Point(path[-1])):
            continue
        entry = len(world.successors.get(i, ())) > 1 or near_crossing.contains(Point(path[-1]))
        if not entry or rng.random() >= cfg.queue_share:
            continue
        if not _queues_here(path[-1], path[-1] - path[max(len(path) - 9, 0)], ego):
            continue
        count = 1 + int(rng.poisson(max(cfg.queue_mean - 1.0, 0.0)))
        lane, s = i, lengths[i] - CAR_L_M / 2 - 1.0
        placed = 0
        for _ in range(1000):  # 1 m steps at most: a queue never loops
            if placed >= count:
                break
            if s < 0:
                back = preds.get(lane, [])
                if not back:
                    break
                lane = int(rng.choice(back))
                s += lengths[lane]
                continue
            lp = paths[lane]
            j = min(int(s / _STEP_M), len(lp) - 1)
            p, q = lp[max(j - 1, 0)], lp[min(j + 1, len(lp) - 1)]
            yaw = float(np.arctan2(q[1] - p[1], q[0] - p[0]))
            car = oriented_box(lp[j], yaw, CAR_L_M, CAR_W_M)
            if no_stand.intersects(car) or any(car.intersects(t) for t in taken[-50:]):
                s -= 1.0
                continue
            if not region_p.contains(Point(lp[j])):
                break
            taken.append(car.buffer(0.5))
            static.extend(vehicle(lp[j], yaw, float(rng.uniform(1.4, 2.4))))
            placed += 1
            s -= CAR_L_M + float(rng.uniform(1.0, 3.0))
    return static, movers


def _ego_track(poses: Sequence[Pose]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ego's positions [N, 2], unit headings [N, 2] and speeds [N] (m/s) along its drive."""
    if len(poses) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)
    xy = np.array([p.translation[:2] for p in poses])
    t = np.array([p.timestamp_ns for p in poses], dtype=np.float64) * 1e-9
    heading = np.array([p.rotation[:2, 0] for p in poses])
    heading /= np.maximum(np.linalg.norm(heading, axis=1, keepdims=True), 1e-9)
    step = np.hypot(*np.diff(xy, axis=0).T) / np.maximum(np.diff(t), 1e-6)
    return xy, heading, np.concatenate([step, step[-1:]])


def _queues_here(
    end_xy: np.ndarray, direction: np.ndarray, ego: tuple[np.ndarray, np.ndarray, np.ndarray]
) -> bool:
    """Whether a junction entry ending at `end_xy` (heading `direction`) has red: at a junction
    the ego passes (within _EGO_JUNCTION_M of its track) the ego's own direction has green
    while it drives through, and red while it stands there; the crossing direction the
    opposite. Away from the ego nobody knows the lights: red."""
    xy, heading, speed = ego
    if not len(xy):
        return True
    d = np.hypot(*(xy - end_xy).T)
    near = d < _EGO_JUNCTION_M
    if not near.any():
        return True
    k = int(np.argmin(d))
    u = direction / max(float(np.hypot(*direction)), 1e-9)
    parallel = abs(float(u @ heading[k])) > np.cos(np.radians(45.0))
    ego_waits = bool((speed[near] < 0.5).any())
    return parallel == ego_waits


def _route_from(
    world: World,
    paths: Sequence[np.ndarray],
    lane: int,
    s0: float,
    length_m: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Lane `lane`'s path from `s0` on, continued through random successors for `length_m`."""
    parts = [paths[lane][int(s0 / _STEP_M) :]]
    total = len(parts[0]) * _STEP_M
    while total < length_m:
        nxt = world.successors.get(lane, ())
        if not nxt:
            break
        lane = int(rng.choice(nxt))
        piece = paths[lane]
        parts.append(piece)
        total += len(piece) * _STEP_M
    route = np.vstack(parts)
    return route if len(route) >= 2 else np.vstack([route, route + 1e-3])


def _pedestrians(
    world: World,
    region: shapely.Geometry,
    keep_clear: shapely.Geometry,
    cfg: TrafficConfig,
    rng: np.random.Generator,
) -> tuple[list[Obstacle], list[Mover]]:
    """Pedestrians on the crossings in `region`: walking across, or standing on them."""
    static: list[Obstacle] = []
    movers: list[Mover] = []
    clear = prep(keep_clear)
    for e in world.gt:
        if e.class_id != PED_CROSSING:
            continue
        poly = shapely.make_valid(e.geometry())
        if not region.intersects(poly):
            continue
        crosses_ego = clear.intersects(poly)
        for _ in range(int(rng.poisson(cfg.pedestrians_per_crossing))):
            height = float(rng.uniform(1.5, 1.9))
            walk = rng.random() < cfg.walking_share
            if crosses_ego:
                continue  # the ego has the way where it drives over a crossing: nobody on it
            if walk:
                a, b = _long_axis(poly)
                if rng.random() < 0.5:
                    a, b = b, a
                route = resample_by_step(np.stack([a, b]), _STEP_M)
                v = float(rng.uniform(*cfg.walk_mps))
                start = float(rng.uniform(0.0, 0.8)) * len(route) * _STEP_M
                movers.append(Mover(route, v, start, 2 * _PED_RADIUS_M, height, "pedestrian"))
                continue
            for _try in range(10):
                x0, y0, x1, y1 = poly.bounds
                p = rng.uniform((x0, y0), (x1, y1))
                body = Point(p).buffer(_PED_RADIUS_M, quad_segs=2)
                if poly.contains(body) and not clear.intersects(body):
                    static.append(Obstacle(body, height, "pedestrian"))
                    break
    return static, movers


def _long_axis(poly: shapely.Geometry) -> tuple[np.ndarray, np.ndarray]:
    """The ends of a crossing's long axis (its minimum rotated rectangle's), 0.3 m inside."""
    rect = np.asarray(shapely.minimum_rotated_rectangle(poly).exterior.coords)[:4, :2]
    e0, e1 = rect[1] - rect[0], rect[2] - rect[1]
    if np.hypot(*e0) >= np.hypot(
        *e1
    ):  # the long sides run along e0: the axis joins the short sides' middles
        a, b = (rect[0] + rect[3]) / 2, (rect[1] + rect[2]) / 2
    else:
        a, b = (rect[0] + rect[1]) / 2, (rect[2] + rect[3]) / 2
    d = (b - a) / max(np.hypot(*(b - a)), 1e-9)
    return a + 0.3 * d, b - 0.3 * d


def place_traffic(
    world: World,
    *,
    ego_path: Sequence[Polygon] | shapely.Geometry,
    seconds: float,
    seed: int,
    cfg: TrafficConfig | None = None,
    ego_poses: Sequence[Pose] = (),
) -> Traffic:
    """The road users of a scene around the ego's drive: `ego_path` is the area the ego's body
    sweeps (map frame), which standing road users keep clear of and within `cfg.range_m` of
    which they are placed; movers get routes for `seconds`. With the ego's `ego_poses` the
    junctions it passes get their lights from it (`_queues_here`)."""
    cfg = cfg or TrafficConfig()
    rng = np.random.default_rng(seed)
    swept = (
        ego_path if isinstance(ego_path, shapely.Geometry) else shapely.union_all(list(ego_path))
    )
    keep_clear = swept.buffer(0.5)
    region = swept.buffer(cfg.range_m)
    crossings = _crossings(world)
    # each kind draws from its own stream, so changing one density leaves the others in place
    r_park, r_lane, r_ped = (np.random.default_rng(int(x)) for x in rng.integers(2**31, size=3))
    parked = _parked(world, region, keep_clear, crossings, cfg, r_park)
    queued, vehicles = _lane_vehicles(
        world, region, keep_clear, crossings, parked, cfg, seconds, r_lane, ego_poses
    )
    standing, walking = _pedestrians(world, region, keep_clear, cfg, r_ped)
    return Traffic(static=tuple(parked + queued + standing), movers=tuple(vehicles + walking))
