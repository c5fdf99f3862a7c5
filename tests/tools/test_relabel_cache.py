"""tools/relabel_cache.py: a cache made with the old ego transform gets the GT a fresh datagen
gives, with its BEV kept; a shard the old transform does not reproduce is refused."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from autolabel.datagen import DatagenConfig, build_cache
from autolabel.dataset import TrainSample, load_shard, save_shard
from autolabel.grid import BevGrid
from autolabel.maps import load_world
from autolabel.raster import rasterize_instances
from autolabel.sim.drive import plan_drive
from autolabel.sim.terrain import TerrainConfig, with_terrain

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("relabel_cache", ROOT / "tools" / "relabel_cache.py")
relabel = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(relabel)

SECONDS = 1.2
SEED = 100


@pytest.fixture(scope="module")
def fresh(tmp_path_factory) -> Path:
    """A 1.2 s terrain scene on a hilly world (procedural:48, GT shifts ~0.3 m), made now."""
    out = tmp_path_factory.mktemp("fresh")
    world = load_world("procedural:48")
    cfg = DatagenConfig(seconds=SECONDS, terrain=True)
    (path,) = build_cache(
        [("procedural:48", world)],
        out,
        scenes_per_world=1,
        cfg=cfg,
        base_seed=SEED,
        progress=False,
    )
    return path


def _as_before_the_fix(path: Path, out: Path) -> Path:
    """The same shard with its GT made by the old transform (inverse().apply at map z = 0)."""
    samples = load_shard(path)
    world = with_terrain(load_world("procedural:48"), seed=SEED, cfg=TerrainConfig())
    rng = np.random.default_rng(SEED)
    drive = plan_drive(world, seconds=SECONDS, rate_hz=10.0, seed=int(rng.integers(2**31)))
    poses = {p.timestamp_ns: p for p in drive.poses}
    grid = BevGrid()
    old = []
    for s in samples:
        gt = relabel._old_clip(world.gt, poses[int(s.token.rsplit("/", 1)[1])], grid)
        inst = rasterize_instances(gt, grid)
        old.append(TrainSample(s.token, s.bev, inst.masks, inst.class_ids, elements=tuple(gt)))
    return save_shard(out / path.name, old)


def test_an_old_cache_gets_the_fresh_gt_and_keeps_its_bev(fresh: Path, tmp_path: Path) -> None:
    old_path = _as_before_the_fix(fresh, tmp_path)
    new, old = load_shard(fresh), load_shard(old_path)
    # the fix moved this world's GT: the old shard differs from the fresh one
    assert any(
        (a.masks.shape != b.masks.shape) or (a.masks != b.masks).any()
        for a, b in zip(new, old, strict=True)
    )
    redone = relabel.relabel_shard(old_path, [20.0, SECONDS], BevGrid())
    assert [s.token for s in redone] == [s.token for s in new]
    for r, n, o in zip(redone, new, old, strict=True):
        assert np.array_equal(r.bev, o.bev)  # the input is kept
        assert np.array_equal(r.class_ids, n.class_ids) and np.array_equal(r.masks, n.masks)


def test_a_shard_the_old_transform_does_not_reproduce_is_refused(fresh: Path) -> None:
    with pytest.raises(ValueError, match="reproduces its GT"):
        relabel.relabel_shard(fresh, [SECONDS], BevGrid())
