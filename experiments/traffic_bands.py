"""How much of the road is covered by traffic, real against simulated: per distance band from
the ego, the share of drivable-area cells (inside the map's drivable area, whose outline is the
GT road boundary) holding a point 0.3-2.5 m above the road surface (cars, vans, people; curbs
are 0.1-0.2 m, and overhangs sit higher). The road surface is the LiDAR BEV's own
(`autolabel.bev.road_ground`), so "above the road" means what the model's height channels say.

    python experiments/traffic_bands.py --real runs/real/7fab2350.mcap \
        --map av2:../shared/data/av2/7fab2350-7eaf-3b7e-a39d-6937a4c1bede \
        --seed 900 --seed 901 --seed 902 [--sweeps 1 --sweeps 2] [--sim-log LOG ...]

The keyframe is the real log's first sweep; `--sweeps N` accumulates it with the next N-1
sweeps (moved into the keyframe's ego frame by their poses). The simulated side is the same
pose with the same sweep count: each `--seed` simulates the drive in-process with the current
SimConfig (the recorded trajectory from its first pose, as `autolabel simulate --seconds 14`
does) and takes its sweep nearest the real keyframe in time; `--sim-log` reads a simulated
scene log instead. Prints per band the real share, the simulated shares (mean over seeds and
their range) and sim / real.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import shapely

BANDS_M = (0.0, 10.0, 20.0, 30.0, np.inf)
LOW_M, HIGH_M = 0.3, 2.5


def standing_cells(points_ego: np.ndarray, grid) -> np.ndarray:
    """bool [H, W]: cells holding a point LOW_M-HIGH_M above the BEV's road surface."""
    from autolabel.bev import points_xyzi, road_ground

    pts = points_xyzi(points_ego)
    ground = road_ground(pts, grid)
    rows, cols, inside = grid.cell_of(pts[:, :2].astype(np.float64))
    rows, cols = rows[inside], cols[inside]
    rel = pts[inside, 2] - ground[rows, cols]
    up = (rel >= LOW_M) & (rel <= HIGH_M)
    out = np.zeros(grid.shape, dtype=bool)
    out[rows[up], cols[up]] = True
    return out


def cell_centres(grid) -> np.ndarray:
    """Ego-frame centres [H, W, 2] of the grid's cells."""
    h, w = grid.shape
    cc, rr = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    return grid.to_m(np.stack([cc.ravel(), rr.ravel()], axis=1)).reshape(h, w, 2)


def drivable_cells(world, pose, grid) -> np.ndarray:
    """bool [H, W]: cells whose centre lies in the World's drivable area at ego `pose`."""
    xy = cell_centres(grid).reshape(-1, 2)
    m = pose.apply(xy)
    area = shapely.make_valid(world.surface.drivable)
    return shapely.contains_xy(area, m[:, 0], m[:, 1]).reshape(grid.shape)


def band_shares(
    standing: np.ndarray, drivable: np.ndarray, grid, side: str = "all"
) -> list[tuple[float, int]]:
    """(share of drivable cells standing, drivable cells) per BANDS_M band and, last, over the
    whole patch; `side` "ahead" or "behind" keeps only the cells in front of / behind the ego."""
    xy = np.moveaxis(cell_centres(grid), -1, 0)
    d = np.hypot(*xy)
    keep = {"all": np.ones(grid.shape, bool), "ahead": xy[0] > 0, "behind": xy[0] <= 0}[side]
    out = []
    for lo, hi in zip(BANDS_M[:-1], BANDS_M[1:], strict=True):
        m = drivable & keep & (d >= lo) & (d < hi)
        out.append((float(standing[m].mean()) if m.any() else float("nan"), int(m.sum())))
    m = drivable & keep  # the whole patch
    out.append((float(standing[m].mean()) if m.any() else float("nan"), int(m.sum())))
    return out


def accumulate(sweeps: list[tuple[int, object, np.ndarray]], key_pose) -> np.ndarray:
    """Sweeps (t, ego pose, points in base_link) moved into `key_pose`'s ego frame [N, 4]."""
    from autolabel.bev import SweepWindow

    win = SweepWindow(window_s=3600.0)
    for t, pose, pts in sweeps:
        win.push(t, pose, pts)
    return win.points_at(sweeps[0][0], key_pose)


def log_keyframe(
    path: Path, n: int, t_target: int | None
) -> tuple[int, object, list[tuple[int, object, np.ndarray]]]:
    """(keyframe time, its pose, the keyframe's and the next n-1 sweeps) of a scene log: the
    sweep nearest `t_target` (the first when None)."""
    from autolabel.io.mcap_reader import SceneLogReader

    with SceneLogReader(path, require_lidar=True) as reader:
        times = np.asarray(reader.sweep_times_ns())
        i = 0 if t_target is None else int(np.argmin(np.abs(times - t_target)))
        keep = set(int(t) for t in times[i : i + n])
        if len(keep) < n:
            sys.exit(f"{path}: only {len(keep)} sweeps from the keyframe on, asked for {n}")
        sweeps = [
            (sw.timestamp_ns, reader.pose_at(sw.timestamp_ns), sw.points)
            for sw in reader.iter_sweeps()
            if sw.timestamp_ns in keep
        ]
    return sweeps[0][0], sweeps[0][1], sweeps


def simulated_sweeps(
    world, seed: int, seconds: float, sim
) -> Iterator[tuple[int, object, np.ndarray]]:
    """The simulated drive's sweeps (t, ego pose, points in base_link) under SimConfig `sim`,
    lazily."""
    from autolabel.scene import POINT_DTYPE
    from autolabel.sim.lidar import build_lidar
    from autolabel.sim.scene_sim import iter_scene

    lidar = build_lidar("av2")
    ext = lidar.extrinsic()
    for pose, sweep, _obs in iter_scene(world, seconds=seconds, lidar=lidar, seed=seed, config=sim):
        p = sweep.points
        xyz = np.stack([p["x"], p["y"], p["z"]], axis=1).astype(np.float64)
        base = ext.apply(xyz)
        out = np.empty(len(p), POINT_DTYPE)
        out["x"], out["y"], out["z"] = base[:, 0], base[:, 1], base[:, 2]
        out["intensity"], out["ring"] = p["intensity"], p["ring"]
        yield sweep.timestamp_ns, pose, out


def sim_keyframe(world, seed: int, n: int, t_target: int, seconds: float, sim):
    """(keyframe time, pose, sweeps) of an in-process simulated drive: its sweep nearest
    `t_target` and the next n-1 (the scene is cast only up to there)."""
    got: list[tuple[int, object, np.ndarray]] = []
    best = None
    for t, pose, pts in simulated_sweeps(world, seed, seconds, sim):
        if best is None or abs(t - t_target) < best:
            best = abs(t - t_target)
            got = [(t, pose, pts)]
        elif len(got) < n:
            got.append((t, pose, pts))
        else:
            break
        if t > t_target + 1e9 and len(got) >= n:
            break
    return got[0][0], got[0][1], got[:n]


def sim_config(overrides: list[str]):
    """SimConfig with TrafficConfig fields replaced by 'FIELD=VALUE' (a range as LOW:HIGH), or
    without traffic for 'none'."""
    from dataclasses import fields, replace

    from autolabel.sim.scene_sim import SimConfig
    from autolabel.sim.traffic import TrafficConfig

    if overrides == ["none"]:
        return SimConfig(traffic=None)
    known = {f.name for f in fields(TrafficConfig)}
    kw: dict[str, object] = {}
    for item in overrides:
        name, _, value = item.partition("=")
        if name not in known or not value:
            sys.exit(f"--traffic {item!r}: expected FIELD=VALUE with FIELD one of {sorted(known)}")
        kw[name] = tuple(float(v) for v in value.split(":")) if ":" in value else float(value)
    return SimConfig(traffic=replace(TrafficConfig(), **kw))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--real", type=Path, required=True, help="real scene log (autolabel import av2)"
    )
    ap.add_argument("--map", required=True, help="the log's map, av2:LOGDIR (drivable area)")
    ap.add_argument("--seed", type=int, action="append", default=[], help="simulate (repeatable)")
    ap.add_argument("--sim-log", type=Path, action="append", default=[], help="simulated log")
    ap.add_argument("--sweeps", type=int, action="append", help="sweep counts (default 1 and 2)")
    ap.add_argument("--seconds", type=float, default=14.0, help="simulated drive length")
    ap.add_argument(
        "--traffic",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a TrafficConfig field for the --seed drives (repeatable; 'none': no traffic)",
    )
    ap.add_argument("--split", action="store_true", help="also the cells ahead and behind apart")
    args = ap.parse_args()
    sim = sim_config(args.traffic)

    from autolabel.grid import BevGrid
    from autolabel.maps import load_world

    grid = BevGrid()
    counts = args.sweeps or [1, 2]
    if min(counts) < 1:
        sys.exit(f"--sweeps must be >= 1, got {counts}")
    bands = [
        f"{lo:g}-{hi:g}" if np.isfinite(hi) else f"{lo:g}+"
        for lo, hi in zip(BANDS_M[:-1], BANDS_M[1:], strict=True)
    ] + ["patch"]
    print(f"share of drivable cells with a point {LOW_M}-{HIGH_M} m above the road, per band (m)")
    print(f"simulated traffic: {sim.traffic}")
    most = max(counts)
    t_real, pose, real_sw = log_keyframe(args.real, most, None)
    world0 = load_world(args.map, seed=0)
    real_drivable = drivable_cells(world0, pose, grid)
    drives = []  # (keyframe pose, sweeps, drivable cells) per simulated drive
    for path in args.sim_log:
        _t, p, s = log_keyframe(path, most, t_real)
        drives.append((p, s, drivable_cells(world0, p, grid)))
    for seed in args.seed:
        world = load_world(args.map, seed=seed)
        _t, p, s = sim_keyframe(world, seed, most, t_real, args.seconds, sim)
        drives.append((p, s, drivable_cells(world, p, grid)))
    for n, side in [
        (n, side) for n in counts for side in ("all", *(("ahead", "behind") if args.split else ()))
    ]:
        real_st = standing_cells(accumulate(real_sw[:n], pose), grid)
        real = band_shares(real_st, real_drivable, grid, side)
        sims = [
            band_shares(standing_cells(accumulate(s[:n], p), grid), dr, grid, side)
            for p, s, dr in drives
        ]
        print(f"\n{n} sweep(s), {side} cells; simulated: {len(sims)} drives")
        print(
            f"{'band':>8}{'cells':>7}{'real':>8}{'sim mean':>10}{'sim range':>15}{'sim/real':>10}"
        )
        for b, name in enumerate(bands):
            r, cells = real[b]
            v = np.array([s[b][0] for s in sims]) if sims else np.array([np.nan])
            ratio = v.mean() / r if r > 0 else float("nan")
            print(
                f"{name:>8}{cells:>7}{r:>8.3f}{v.mean():>10.3f}"
                f"{f'{v.min():.3f}-{v.max():.3f}':>15}{ratio:>10.2f}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
