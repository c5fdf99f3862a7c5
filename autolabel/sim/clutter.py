"""What stands beside and on the road that a map source does not describe.

Real urban sweeps are mostly buildings, trees, poles and other vehicles (in the real 7fab2350
sweeps 80 % of the ~99k points lie more than 0.3 m above the ground, docs/SIMULATOR.md): without
them a simulated sweep has the wrong point count, no occlusion and no shadows. `scatter_clutter`
lines the road with building facades set back behind the sidewalk, street trees and poles.
Road users (parked, queued and moving vehicles, pedestrians) are autolabel.sim.traffic's.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import Point, Polygon
from shapely.prepared import prep

from autolabel.world import Obstacle, World


def oriented_box(center_xy: np.ndarray, yaw_rad: float, length_m: float, width_m: float) -> Polygon:
    """A rectangle footprint centred at `center_xy` with its length along `yaw_rad`."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    hl, hw = length_m / 2, width_m / 2
    corners = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
    rot = np.array([[c, -s], [s, c]])
    return Polygon(corners @ rot.T + np.asarray(center_xy)[:2])


def _edge_samples(outline: shapely.Geometry, spacing_m: float, rng: np.random.Generator):
    """Points along `outline`'s boundary every ~spacing (jittered), with outward tangents."""
    for ring in shapely.get_parts(shapely.boundary(outline)):
        length = ring.length
        if length < spacing_m:
            continue
        s = np.arange(rng.uniform(0, spacing_m), length, spacing_m)
        s = s + rng.uniform(-0.2, 0.2, len(s)) * spacing_m
        for si in np.clip(s, 0, length):
            p = np.asarray(ring.interpolate(si).coords[0][:2])
            q = np.asarray(ring.interpolate(min(si + 0.5, length)).coords[0][:2])
            yield p, np.arctan2(q[1] - p[1], q[0] - p[0])


def scatter_clutter(
    world: World,
    *,
    seed: int,
    region: shapely.Geometry | None = None,
    building_setback_m: tuple[float, float] = (0.5, 4.0),
) -> tuple[Obstacle, ...]:
    """Buildings, street trees and poles off the road surface (within `region` when given)."""
    rng = np.random.default_rng(seed)
    surface = shapely.union_all([world.surface.drivable, world.surface.raised])
    if region is not None:
        surface = shapely.intersection(surface, region.buffer(30.0))
    if surface.is_empty:
        return ()
    road = shapely.make_valid(world.surface.drivable)
    keep_off = prep(surface.buffer(0.3))
    out: list[Obstacle] = []
    # street furniture just off the drivable edge: poles and trees
    road_prep = prep(road)
    for p, heading in _edge_samples(road, 9.0, rng):
        normal = np.array([np.sin(heading), -np.cos(heading)])
        u = rng.random()
        if u >= 0.6:
            continue
        pole = u < 0.15
        radius = 0.12 if pole else float(rng.uniform(0.6, 1.6))
        offset = radius + rng.uniform(0.4, 1.5)
        for side in (1.0, -1.0):
            footprint = Point(p + side * normal * offset).buffer(radius, quad_segs=2 if pole else 3)
            if road_prep.intersects(footprint):
                continue
            height = float(rng.uniform(5, 9) if pole else rng.uniform(4, 9))
            out.append(Obstacle(footprint, height, "pole" if pole else "tree"))
            break
    # building facades behind the sidewalks
    taken: list[Polygon] = []
    for p, heading in _edge_samples(surface, 14.0, rng):
        if rng.random() < 0.15:
            continue  # gaps: parking lots, side streets
        normal = np.array([np.sin(heading), -np.cos(heading)])
        front, depth = rng.uniform(8, 20), rng.uniform(8, 16)
        for side in (1.0, -1.0):
            setback = rng.uniform(*building_setback_m)
            center = p + side * normal * (setback + depth / 2)
            box = oriented_box(center, heading, front, depth)
            if keep_off.intersects(box) or any(box.intersects(t) for t in taken[-40:]):
                continue
            taken.append(box)
            out.append(Obstacle(box, float(rng.uniform(4, 20)), "building"))
            break
    return tuple(out)
