"""Re-derive the GT of a LiDAR sample cache with the current GT code, without re-simulating.

A cache shard holds the model input (BEV) and the GT of each keyframe. The GT is a function of
the world, the keyframe's ego pose and the GT code (clip_to_patch, Algorithm 1); the BEV does
not depend on the GT code. When the GT code changes (as when map points started coming into
a tilted ego frame by the exact 2D inverse, 2026-12-17), this rebuilds every keyframe's pose
from the drive that made it and writes the shard again with new GT and the same BEV.

The drive is found, not assumed: for each candidate scene length it plans the drive as the
simulator does (seeded the same way) and keeps the one whose GT, computed with the OLD
transform, reproduces the cached GT vectors exactly. A shard no candidate reproduces is
reported and left out, so nothing is relabeled on a guess.

    .venv/bin/python tools/relabel_cache.py data/cache/SRC data/cache/DST [--seconds 20 10 30]
"""

from __future__ import annotations

import argparse
import shutil
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from autolabel.datagen import CHANNELS_FILE, scene_terrain
from autolabel.dataset import TrainSample, load_shard, save_shard, shard_paths
from autolabel.elements import MapElement, Pose, VectorMap, clip_to_patch
from autolabel.grid import BevGrid
from autolabel.maps import load_world
from autolabel.raster import rasterize_instances
from autolabel.sim.drive import plan_drive

_RELIEF_M = 0.3  # the --road-relief every relief cache here was made with
_LANELET2_DIR = Path("../shared/data/lanelet2")  # Lanelet2 worlds are named by file name
_AV2_DIR = Path("../shared/data/av2")  # AV2 worlds by log id


def _old_clip(vector_map: VectorMap, pose: Pose, grid: BevGrid) -> VectorMap:
    """clip_to_patch as it was before the fix: map points taken at z = 0 by inverse().apply."""
    inv = pose.inverse()
    moved = tuple(replace(e, points=inv.apply(e.points)) for e in vector_map)
    return clip_to_patch(VectorMap(moved, frame="ego", origin=vector_map.origin), None, grid)


def _world(token: str):
    name, seed, _ = token.rsplit("/", 2)
    seed = int(seed)
    base, _, terrain = name.partition("+terrain")
    kind, _, arg = base.partition(":")
    spec = {"lanelet2": f"lanelet2:{_LANELET2_DIR / arg}", "av2": f"av2:{_AV2_DIR / arg}"}.get(
        kind, base
    )
    world = load_world(spec, seed=seed)
    if terrain:
        relief = _RELIEF_M if terrain.endswith("+relief") else 0.0
        world = scene_terrain(world, seed=seed, road_relief_m=relief)
    if world.name != name:
        raise ValueError(f"rebuilt world {world.name!r}, the cache says {name!r}")
    return world, seed


def _same(a: list[MapElement], b: tuple[MapElement, ...]) -> bool:
    return len(a) == len(b) and all(
        x.class_id == y.class_id
        and x.points.shape == y.points.shape
        and np.allclose(x.points, y.points, atol=1e-6)
        for x, y in zip(a, b, strict=True)
    )


def relabel_shard(path: Path, seconds_options: list[float], grid: BevGrid) -> list[TrainSample]:
    """The samples of the shard at `path` with their GT re-derived (see relabel_samples)."""
    return relabel_samples(load_shard(path), seconds_options, grid, where=str(path))


def relabel_samples(
    samples: list[TrainSample], seconds_options: list[float], grid: BevGrid, *, where: str
) -> list[TrainSample]:
    """One scene's samples with the current GT and the same BEV; ValueError (naming `where`)
    when no drive of `seconds_options` seconds reproduces their GT under the old transform."""
    world, seed = _world(samples[0].token)
    ts = [int(s.token.rsplit("/", 1)[1]) for s in samples]
    for seconds in seconds_options:
        rng = np.random.default_rng(seed)  # seeded as sim.scene_sim.iter_scene seeds its drive
        drive = plan_drive(world, seconds=seconds, rate_hz=10.0, seed=int(rng.integers(2**31)))
        poses = {p.timestamp_ns: p for p in drive.poses}
        if not all(t in poses for t in ts):
            continue
        if all(
            _same(list(_old_clip(world.gt, poses[t], grid)), s.elements)
            for t, s in zip(ts, samples, strict=True)
        ):
            out = []
            for t, s in zip(ts, samples, strict=True):
                gt = clip_to_patch(world.gt, poses[t], grid)
                inst = rasterize_instances(gt, grid)
                out.append(
                    TrainSample(s.token, s.bev, inst.masks, inst.class_ids, elements=tuple(gt))
                )
            return out
    raise ValueError(f"{where}: no drive of {seconds_options} s reproduces its GT")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("src", type=Path)
    ap.add_argument("dst", type=Path)
    ap.add_argument("--seconds", type=float, nargs="+", default=[20.0, 10.0, 30.0])
    args = ap.parse_args()
    grid = BevGrid()
    args.dst.mkdir(parents=True, exist_ok=True)
    if (args.src / CHANNELS_FILE).exists():
        shutil.copy(args.src / CHANNELS_FILE, args.dst / CHANNELS_FILE)
    failed = 0
    changed = []  # per keyframe: did its masks change
    for path in shard_paths(args.src):
        target = args.dst / path.name
        if target.exists():
            continue
        old = load_shard(path)
        try:
            new = relabel_samples(old, args.seconds, grid, where=str(path.resolve()))
        except ValueError as exc:
            print(f"SKIPPED {exc}", file=sys.stderr)
            failed += 1
            continue
        changed += [
            a.masks.shape != b.masks.shape or bool((a.masks != b.masks).any())
            for a, b in zip(old, new, strict=True)
        ]
        save_shard(target, new)
        print(f"{path.name}: {len(new)} keyframes relabeled", flush=True)
    share = np.mean(changed) if changed else 0.0
    print(
        f"done: {len(changed)} keyframes, {share:.0%} with changed masks, {failed} shards skipped"
    )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
