"""The procedural worlds are pinned: for each style and two seeds, a digest of what the
generator draws (GT elements, lanes and road graph, obstacles, paint, origin, ground) must
stay what it was when the digests were recorded. A change to the generator that moves any
element, or changes the draw order of its random streams, changes a digest."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from autolabel.maps import load_world
from autolabel.world import World

# sha256 of `_digest_text(load_world(f"{style}:{seed}"))`, recorded from the generator.
PINNED: dict[tuple[str, int], str] = {
    ("procedural", 3): "55e3a3cfb68275d3f2e491b0efd02c163025ec6e58f27dc67e40d36822589010",
    ("procedural", 11): "ce951061b2442ccaffc05574b39f5214822b4cc5c636fd3f3488015fd2124f96",
    ("urban", 3): "32df59ff43d7f9696b4d034f0ccfa780bc31bcfaab184fa4d9e42ba192cd0b90",
    ("urban", 11): "2f78559ad9630e1c97151baf6cae63973c0eae8c52d8d7888b7571c85cb1ebaa",
    ("skewed", 3): "8984b9c5d07e5a554a866b8e7e77011cee37285fd4019491843d55914e7dfed3",
    ("skewed", 11): "533e4649b9e2f9ce2eae7dc0c716ae1d626d618516a9a8bd2253457f9bfbac9c",
    ("bikelane", 3): "1faae7e02202da9cb756a5ac4ee8c081b41367f4e4c356fe622872fd8402689d",
    ("bikelane", 11): "367dac9e665d4b59398de0101f34ed814458e3cadd4af5f7d0c0dde27716a512",
    ("sheared", 3): "d7952cfac4cfc401ef2331eda2870cebbace96fe0646a088526d98757fa2436b",
    ("sheared", 11): "63613387b1e73b4a44c59657e947f0d248a62a03fc59df67da4d889ff3756a42",
    ("unmarked", 3): "5950ecd028abf7b1d1422ac4b26051180019235b87f0c667d1682c0bff0e48ca",
    ("unmarked", 11): "ec1599f80b64e9dbbaa2b52404378bd2ce8ac9c99a652506a206fa6683081c18",
    ("wide", 3): "7ddf82eb62f06625147fa310f59f7aef80757daba0cf97ba5f39a31313d45beb",
    ("wide", 11): "14b84ead1c9b605cf3e9fc9778149e462738386b14ce0ac755e205fcf8b0bd16",
    ("median", 3): "f17834ec12c59f0b63a12478e931d94d1d467102ea659a5afff6329889c63c0f",
    ("median", 11): "9ec8dbe5a8f039d6815c7554b1ae59b03634c28322bdc5c67958ef88d9e8c1f4",
}


def _fmt(values: object, decimals: int = 3) -> str:
    arr = np.round(np.asarray(values, np.float64), decimals) + 0.0  # -0.0 prints as 0.0
    return ",".join(f"{v:.{decimals}f}" for v in arr.ravel())


def _digest_text(world: World) -> str:
    """Rounded (mm) coordinates and classes of everything the world holds, one line each."""
    lines = [world.name]
    for e in world.gt:
        lines.append(f"gt {e.class_id} {e.element_id} {_fmt(e.points)}")
    lines.append(f"origin {_fmt([world.gt.origin.lat_deg, world.gt.origin.lon_deg], 6)}")
    for k, lane in enumerate(world.lanes):
        lines.append(f"lane {k} {_fmt(lane)} -> {world.successors.get(k, ())}")
    for o in world.obstacles:
        bounds = o.footprint.bounds
        lines.append(f"obstacle {o.kind} {_fmt([o.height_m, o.footprint.area, *bounds])}")
    s = world.surface
    lines.append(f"surface {_fmt([s.drivable.area, s.raised.area, s.curb_height_m])}")
    for m in s.paint:
        lines.append(f"paint {_fmt([m.wear, m.polygon.area, *m.polygon.bounds])}")
    probe = np.array([[0.0, 0.0], [37.5, -12.25], [-80.0, 140.0]])
    ground = "flat" if world.ground_height is None else _fmt(world.ground_height(probe), 4)
    lines.append(f"ground {ground}")
    return "\n".join(lines)


def digest(world: World) -> str:
    return hashlib.sha256(_digest_text(world).encode()).hexdigest()


@pytest.mark.parametrize(("style", "seed"), sorted(PINNED))
def test_world_is_the_pinned_one(style: str, seed: int) -> None:
    assert digest(load_world(f"{style}:{seed}")) == PINNED[(style, seed)]
