"""Road users: parked cars beside the kerbs (gaps at driveways, hydrants and crossings), queues
and movers in the lanes, pedestrians on the crossings; deterministic per seed; bad
configuration refused."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import MultiPolygon, box

from autolabel.elements import MapElement, VectorMap
from autolabel.grid import BOUNDARY, PED_CROSSING
from autolabel.sim.traffic import CAR_L_M, TrafficConfig, place_traffic
from autolabel.world import Surface, World

HALF_W = 7.0  # a parking strip and a lane each way
CROSSING = box(20.0, -HALF_W, 24.0, HALF_W)


def _street() -> World:
    """A 300 m street along +x, kerbs at y = +-7, a crossing at x 20-24; each direction's lane
    is split at the crossing (the lane before it is a junction entry)."""
    drivable = box(-150, -HALF_W, 150, HALF_W)
    raised = MultiPolygon(
        [box(-150, HALF_W, 150, HALF_W + 3), box(-150, -HALF_W - 3, 150, -HALF_W)]
    )
    gt = VectorMap(
        (
            MapElement(BOUNDARY, np.array([[-150, HALF_W], [150, HALF_W]])),
            MapElement(BOUNDARY, np.array([[-150, -HALF_W], [150, -HALF_W]])),
            MapElement(PED_CROSSING, np.asarray(CROSSING.exterior.coords)[:4]),
        )
    )
    lanes = (
        np.array([[-150, -1.75], [18.0, -1.75]]),
        np.array([[18.0, -1.75], [150, -1.75]]),
        np.array([[150, 1.75], [26.0, 1.75]]),
        np.array([[26.0, 1.75], [-150, 1.75]]),
    )
    return World(
        name="street",
        gt=gt,
        surface=Surface(drivable=drivable, raised=raised),
        lanes=lanes,
        successors={0: (1,), 2: (3,)},
    )


EGO = box(-60.0, -2.0, -55.0, 0.0)  # the ego's swept body: a car at rest in lane 0


def _cars(traffic):
    """The full-length body boxes of the standing cars."""
    return [
        o
        for o in traffic.static
        if o.kind == "car"
        and abs(o.footprint.minimum_rotated_rectangle.length - 2 * (CAR_L_M + 1.9)) < 0.05
    ]


def _place(cfg=None, seed=1, world=None):
    return place_traffic(world or _street(), ego_path=EGO, seconds=10.0, seed=seed, cfg=cfg)


def test_parked_cars_stand_beside_the_kerbs_clear_of_crossings_and_hydrants():
    cfg = TrafficConfig(queue_share=0.0, moving_per_100m=0.0, pedestrians_per_crossing=0.0)
    traffic = _place(cfg)
    cars = _cars(traffic)
    assert len(cars) > 20
    kerbs = [shapely.LineString([(-150, s * HALF_W), (150, s * HALF_W)]) for s in (1, -1)]
    road = _street().surface.drivable
    hydrants = [o.footprint for o in traffic.static if o.kind == "hydrant"]
    assert hydrants and not any(h.intersects(road) for h in hydrants)
    sides = set()
    for car in cars:
        fp = car.footprint
        assert road.contains(fp)
        d = [k.distance(fp) for k in kerbs]
        assert min(d) < 0.5, "a parked car stands at a kerb"
        sides.add(int(np.argmin(d)))
        assert fp.distance(CROSSING) >= cfg.crossing_clear_m - 1e-6
        assert all(fp.distance(h) >= cfg.hydrant_clear_m - 0.7 for h in hydrants)
        assert not fp.intersects(EGO)
    assert sides == {0, 1}, "both kerbs"


def test_driveways_leave_gaps_in_the_parked_row():
    full = TrafficConfig(
        parked_fill=1.0,
        driveway_every_m=1e9,
        hydrant_every_m=1e9,
        queue_share=0.0,
        moving_per_100m=0.0,
        pedestrians_per_crossing=0.0,
    )

    def gaps(cfg):
        xs = sorted(c.footprint.bounds[0] for c in _cars(_place(cfg)) if c.footprint.bounds[1] > 0)
        return np.diff(xs) - CAR_L_M

    solid = gaps(full)
    # without driveways the row is only broken by the crossing's clearance and the ego
    assert (solid > 1.5).sum() <= 2
    with_drives = gaps(TrafficConfig(**{**full.__dict__, "driveway_every_m": 20.0}))
    # driveways every ~20 m over the ~130 m of kerb in range: gaps of at least 3 m, more of them
    assert (with_drives >= 3.0).sum() >= (solid >= 3.0).sum() + 2


def test_queues_wait_before_the_crossing_and_movers_move():
    cfg = TrafficConfig(
        parked_fill=0.0, queue_share=1.0, queue_mean=4.0, pedestrians_per_crossing=0.0
    )
    traffic = _place(cfg, seed=3)
    cars = _cars(traffic)
    assert cars
    for car in cars:
        fp = car.footprint
        assert not fp.intersects(CROSSING.buffer(1.0))
        assert not fp.intersects(EGO.buffer(0.5))
        assert abs(fp.centroid.y) == pytest.approx(1.75, abs=0.05), "queued in a lane"
    # the entry lanes end at the crossing, so the queue heads stand just before it
    assert any(17.0 - CAR_L_M <= c.footprint.centroid.x < 20.0 for c in cars)
    cars_moving = [m for m in traffic.movers if m.kind == "car"]
    assert cars_moving
    a, b = traffic.obstacles_at(0.0), traffic.obstacles_at(1.0)
    moved = [x.footprint.centroid.distance(y.footprint.centroid) for x, y in zip(a, b, strict=True)]
    lo, hi = cfg.speed_mps
    assert all(lo - 0.3 <= m <= hi + 0.3 for m in moved)


def test_pedestrians_are_on_the_crossings():
    cfg = TrafficConfig(
        parked_fill=0.0, queue_share=0.0, moving_per_100m=0.0, pedestrians_per_crossing=6.0
    )
    traffic = _place(cfg)
    standing = [o for o in traffic.static if o.kind == "pedestrian"]
    walking = [m for m in traffic.movers if m.kind == "pedestrian"]
    assert standing and walking
    assert all(CROSSING.contains(o.footprint) for o in standing)
    for m in walking:
        assert CROSSING.buffer(0.01).contains(shapely.LineString(m.route))
        for t in (0.0, 2.0, 5.0):
            (ob,) = [o for o in traffic.obstacles_at(t) if o.kind == "pedestrian"][:1] or [None]
            assert ob is None or CROSSING.buffer(0.31).contains(ob.footprint)


def test_no_one_walks_out_in_front_of_the_ego_on_its_crossing():
    cfg = TrafficConfig(
        parked_fill=0.0, queue_share=0.0, moving_per_100m=0.0, pedestrians_per_crossing=6.0
    )
    over = box(-60.0, -2.0, 40.0, 0.0)  # the ego drives over the crossing
    traffic = place_traffic(_street(), ego_path=over, seconds=10.0, seed=1, cfg=cfg)
    assert not [m for m in traffic.movers if m.kind == "pedestrian"]
    assert all(not o.footprint.intersects(over) for o in traffic.static)


def test_traffic_is_deterministic_per_seed_and_never_in_the_gt():
    world = _street()
    gt_before = [e.points.copy() for e in world.gt]
    a, b, c = _place(seed=5, world=world), _place(seed=5, world=world), _place(seed=6, world=world)
    fp = lambda t: [o.footprint.wkb for o in t.static] + [m.route.tobytes() for m in t.movers]  # noqa: E731
    assert fp(a) == fp(b)
    assert fp(a) != fp(c)
    assert len(world.gt) == 3
    assert all(np.array_equal(e.points, p) for e, p in zip(world.gt, gt_before, strict=True))


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("parked_fill", 1.5),
        ("queue_share", -0.1),
        ("walking_share", 2.0),
        ("driveway_every_m", 0.0),
        ("hydrant_clear_m", -1.0),
        ("moving_per_100m", -1.0),
        ("queue_mean", 0.5),
        ("speed_mps", (5.0, 2.0)),
        ("walk_mps", (0.0, 1.0)),
        ("range_m", -5.0),
    ],
)
def test_bad_traffic_config_is_refused_by_name(field, value):
    with pytest.raises(ValueError, match=f"TrafficConfig.{field}"):
        TrafficConfig(**{field: value})


def _poses(xs):
    from autolabel.elements import Pose

    return [Pose(np.eye(3), np.array([x, -1.75, 0.0]), int(k * 1e8)) for k, x in enumerate(xs)]


def test_the_ego_sets_the_lights_of_the_junction_it_passes():
    """Driving through, the ego has green: the lanes along it do not queue at that entry;
    standing before the crossing it has red, and they do."""
    cfg = TrafficConfig(
        parked_fill=0.0, queue_share=1.0, moving_per_100m=0.0, pedestrians_per_crossing=0.0
    )

    def queued(poses):
        from autolabel.sim.scene_sim import ego_body

        bodies = [ego_body(p) for p in poses]
        t = place_traffic(
            _street(), ego_path=bodies, seconds=10.0, seed=3, cfg=cfg, ego_poses=poses
        )
        return _cars(t)

    driving = queued(_poses(np.linspace(-40.0, 10.0, 101)))  # 5 m/s, through to the crossing
    waiting = queued(_poses(np.full(101, 10.0)))  # at rest 6 m short of the crossing
    assert not driving
    assert waiting and all(
        c.footprint.centroid.x < 20.0 for c in waiting if c.footprint.centroid.y < 0
    )
