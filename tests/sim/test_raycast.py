"""The compiled obstacle casting against a brute-force reference: every prism tested by every
ray in plain numpy, nearest hit kept. The sweep kernel only tests a prism's azimuth window and
the rays its footprint can still shorten, nearest prism first; none of that may change a hit."""

from __future__ import annotations

import numpy as np
import shapely
from scipy.spatial.transform import Rotation
from shapely.affinity import rotate
from shapely.geometry import Point, box
from sim_worlds import straight_road

from autolabel.elements import Pose
from autolabel.sim.lidar import vlp32c
from autolabel.sim.raycast import Prism, _cast_prism, cast_sweep
from autolabel.sim.scene_sim import SweepSimulator
from autolabel.world import Obstacle


def _reference_prism(o: np.ndarray, d: np.ndarray, prism: Prism) -> tuple[np.ndarray, np.ndarray]:
    """Range and |cos incidence| of rays against one prism, in numpy (the simulator's
    implementation until it was compiled)."""
    a = prism.ring_m[:-1]
    e = prism.ring_m[1:] - a
    dx, dy = d[:, 0:1], d[:, 1:2]
    denom = dx * e[None, :, 1] - dy * e[None, :, 0]
    ax = a[None, :, 0] - o[:, 0:1]
    ay = a[None, :, 1] - o[:, 1:2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ax * e[None, :, 1] - ay * e[None, :, 0]) / denom
        u = (ax * dy - ay * dx) / denom
        z = o[:, 2:3] + t * d[:, 2:3]
    ok = (np.abs(denom) > 1e-12) & (u >= 0) & (u <= 1) & (t > 0)
    ok &= (z >= prism.base_z_m) & (z <= prism.top_z_m)
    t = np.where(ok, t, np.inf)
    j = np.argmin(t, axis=1)
    t_side = t[np.arange(len(d)), j]
    normal = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1, keepdims=True)
    cos_side = np.abs(dx[:, 0] * normal[j, 0] + dy[:, 0] * normal[j, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        t_top = (prism.top_z_m - o[:, 2]) / d[:, 2]
    t_top = np.where((d[:, 2] < -1e-9) & (t_top > 0) & (t_top < t_side), t_top, np.inf)
    p = o[:, :2] + np.where(np.isfinite(t_top), t_top, 0.0)[:, None] * d[:, :2]
    poly = shapely.Polygon(prism.ring_m)
    t_top[~shapely.contains_xy(poly, p[:, 0], p[:, 1])] = np.inf
    use_top = t_top < t_side
    return np.where(use_top, t_top, t_side), np.where(use_top, np.abs(d[:, 2]), cos_side)


def _clutter(rng: np.random.Generator, n: int) -> list[Obstacle]:
    """Boxes (rotated, some overlapping) and cylinders scattered within 40 m, some around the
    sensor (the ego car: ignored), of random heights."""
    out = [Obstacle(box(-2.0, -1.0, 2.0, 1.0), 1.6, "car")]
    for i in range(n):
        # a quarter within 6 m, where the steep beams of a tilted sensor stray from their column
        cx, cy = rng.uniform(-6, 6, 2) if i % 4 == 0 else rng.uniform(-40, 40, 2)
        if np.hypot(cx, cy) < 1.5:
            continue
        if rng.random() < 0.6:
            w, h = rng.uniform(0.5, 6.0, 2)
            shape = rotate(box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2), rng.uniform(0, 180))
        else:
            shape = Point(cx, cy).buffer(rng.uniform(0.1, 1.0), quad_segs=int(rng.integers(2, 6)))
        out.append(Obstacle(shape, float(rng.uniform(0.3, 8.0)), "building"))
    return out


def _sweep_args(sim: SweepSimulator, pose: Pose) -> dict:
    sensor = pose.compose(sim.lidar.extrinsic())
    s = sim.world.surface
    return dict(
        origin_m=sensor.translation,
        beam_offsets_m=sim.lidar.beam_offsets_m(),
        dirs_m=sim.lidar.ray_directions() @ sensor.rotation.T,
        surface=sim.surface.window(sensor.translation[:2], 100.0),
        curb_height_m=s.curb_height_m,
        ground=None,
        max_range_m=sim.lidar.max_range_m,
        raised_material=s.raised_material,
        offroad_material=s.offroad_material,
    )


def test_sweep_kernel_equals_every_prism_against_every_ray():
    world = straight_road(parked_car_x_m=None)
    sim = SweepSimulator(world, vlp32c())
    rng = np.random.default_rng(3)
    tilt = Rotation.from_euler("xyz", [3.0, -4.0, 30.0], degrees=True).as_matrix()
    hits_seen = 0
    for pose in (Pose.from_xy_yaw(0.0, -1.75, 0.0), Pose(tilt, np.array([5.0, 1.0, 0.2]))):
        prisms = [Prism.from_obstacle(ob, None) for ob in _clutter(rng, 60)]
        args = _sweep_args(sim, pose)
        got = cast_sweep(prisms=prisms, **args)
        ref = cast_sweep(prisms=[], **args)  # the ground alone, then every prism in numpy
        n_az, n_b, _ = args["dirs_m"].shape
        o = np.repeat(args["origin_m"][None], n_az * n_b, axis=0)
        o[:, 2] += np.tile(args["beam_offsets_m"], n_az)
        d = args["dirs_m"].reshape(-1, 3)
        rng_ref = ref.range_m.reshape(-1).copy()
        mat_ref = ref.material.reshape(-1).copy()
        cos_ref = ref.cos_incidence.reshape(-1).copy()
        for p in prisms:
            if shapely.Polygon(p.ring_m).contains(Point(*args["origin_m"][:2])):
                continue
            t, c = _reference_prism(o, d, p)
            closer = t < rng_ref
            rng_ref[closer], mat_ref[closer], cos_ref[closer] = t[closer], p.material, c[closer]
        rng_ref[rng_ref > args["max_range_m"]] = np.inf
        obstacle = np.isfinite(rng_ref) & ~ref.ground.reshape(-1)
        obstacle |= rng_ref < ref.range_m.reshape(-1)
        hits_seen += int(obstacle.sum())
        np.testing.assert_allclose(got.range_m.reshape(-1), rng_ref, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(got.material.reshape(-1), mat_ref)
        np.testing.assert_allclose(got.cos_incidence.reshape(-1), cos_ref, atol=1e-9)
        assert not got.ground.reshape(-1)[obstacle].any()
    assert hits_seen > 5_000  # the clutter is actually in view


def test_single_prism_casting_equals_the_reference():
    """The camera's entry point (`_cast_prism`, rays from one origin) on random rays, roofs and
    sides, some from inside the footprint."""
    rng = np.random.default_rng(4)
    for ob in _clutter(rng, 20):
        prism = Prism.from_obstacle(ob, None)
        o = np.column_stack([rng.uniform(-45, 45, (500, 2)), rng.uniform(0.5, 12.0, 500)])
        target = np.column_stack([rng.uniform(-45, 45, (500, 2)), rng.uniform(-1.0, 9.0, 500)])
        d = target - o
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        t, c = _cast_prism(o, d, prism)
        t_ref, c_ref = _reference_prism(o, d, prism)
        np.testing.assert_allclose(t, t_ref, rtol=0, atol=1e-9)
        hit = np.isfinite(t_ref)
        np.testing.assert_allclose(c[hit], c_ref[hit], atol=1e-9)
