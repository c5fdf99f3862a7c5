"""Off-road terrain for simulated worlds: ground that rises or falls away beside the road.

The procedural and Lanelet2 worlds are flat off the road (at most a gentle slope under the whole
map), so their BEV height channels are 0 everywhere but on sidewalks and obstacles. Real streets
are not: beside an Argoverse 2 road the bare ground is 0.6 m above the road surface at the
median 6 m past the curb and 1.1 m at the 90th percentile (the BEV height channels of the AV2
validation keyframes, docs/SIMULATOR.md). A model trained on flat worlds has never seen that.

`with_terrain(world, seed=...)` returns the world with an off-road height added to its ground:
past a flat shoulder beside the drivable area the ground climbs (embankments, lawns, hillside
lots) or falls (ditches, slopes down) at a slope that varies smoothly over the map, with short
bumps on top, up to a few metres. The drivable area keeps the world's own ground, so the GT and
the road surface are unchanged; sidewalks next to the curb stay at curb height.

Road relief (`TerrainConfig.road_relief_m`, off by default): a smooth height field under the
whole map, road included, so streets crest, sag and tilt within a patch. The BEV measures
heights above a smooth fit to the road (autolabel/bev.py). When this was added the fit was a
quadratic over the patch (now a spline along the heading), which follows a
gentle grade but not a real street's surface: on the AV2 validation geometry a quarter of the road cells lie
more than 5 cm above that fit (p90 0.19 m, about a curb's height), on the procedural worlds
none (p90 6 mm). The curbs ride on the relief, so they stay steps above the road beside them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
import shapely
from scipy import ndimage

from autolabel.maps.geometry import bilinear_sample
from autolabel.world import World

_SHIFT = 4  # cv2 sub-pixel bits


@dataclass(frozen=True)
class TerrainConfig:
    resolution_m: float = 1.0  # of the off-road height raster (bilinear in between)
    margin_m: float = 60.0  # raster extent beyond the world's bounds
    shoulder_m: tuple[float, float] = (1.0, 5.0)  # flat ground beside the road, per world
    slope: tuple[float, float] = (-0.12, 0.35)  # rise per metre past the shoulder (field range)
    wavelength_m: tuple[float, float] = (40.0, 160.0)  # how fast the slope field changes
    max_rise_m: float = 3.0  # |off-road height| cap
    bump_m: tuple[float, float] = (0.0, 0.15)  # amplitude of short undulations off the road
    bump_wavelength_m: float = 8.0
    road_relief_m: tuple[float, float] = (0.0, 0.0)  # amplitude of the relief under the road too
    road_relief_wavelength_m: tuple[float, float] = (20.0, 60.0)

    def __post_init__(self) -> None:
        if not 0.1 <= self.resolution_m <= 5.0:
            raise ValueError(f"resolution_m must be in [0.1, 5], got {self.resolution_m}")
        for name in ("shoulder_m", "slope", "wavelength_m", "bump_m", "road_relief_m"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"{name} must be (low, high) with low <= high, got {(lo, hi)}")
        if self.wavelength_m[0] <= 0 or self.max_rise_m < 0:
            raise ValueError("wavelength_m must be positive and max_rise_m non-negative")
        if (
            self.road_relief_m[0] < 0
            or not 0 < self.road_relief_wavelength_m[0] <= (self.road_relief_wavelength_m[1])
        ):
            raise ValueError(
                "road_relief_m must be non-negative and road_relief_wavelength_m (low, high) "
                f"positive, got {self.road_relief_m}, {self.road_relief_wavelength_m}"
            )


class OffroadHeight:
    """Bilinear lookup of an off-road height raster (map frame, row i = y_min + (i + 0.5) res)."""

    def __init__(self, height: np.ndarray, x_min: float, y_min: float, resolution_m: float):
        self.height = np.ascontiguousarray(height, dtype=np.float64)
        self.x_min, self.y_min, self.res = float(x_min), float(y_min), float(resolution_m)

    def __call__(self, xy_m: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy_m, np.float64).reshape(-1, 2)
        cols = (xy[:, 0] - self.x_min) / self.res - 0.5
        rows = (xy[:, 1] - self.y_min) / self.res - 0.5
        return bilinear_sample(self.height, cols, rows)


def offroad_height(world: World, *, seed: int, cfg: TerrainConfig | None = None) -> OffroadHeight:
    """The terrain height raster of `world`, drawn from `seed`: 0 on its drivable area unless
    `cfg.road_relief_m` adds relief under the whole map."""
    cfg = cfg or TerrainConfig()
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = world.bounds_m()
    x0, y0, x1, y1 = x0 - cfg.margin_m, y0 - cfg.margin_m, x1 + cfg.margin_m, y1 + cfg.margin_m
    res = cfg.resolution_m
    w, h = int(np.ceil((x1 - x0) / res)) + 1, int(np.ceil((y1 - y0) / res)) + 1
    road = np.zeros((h, w), np.uint8)
    scale = (1 << _SHIFT) / res
    for poly in shapely.get_parts(world.surface.drivable):
        if poly.is_empty or poly.geom_type != "Polygon":
            continue
        rings = [np.asarray(poly.exterior.coords)] + [np.asarray(r.coords) for r in poly.interiors]
        pts = [
            np.round((r[:, :2] - (x0, y0)) * scale - (1 << _SHIFT) / 2).astype(np.int32)
            for r in rings
        ]
        cv2.fillPoly(road, pts, 1, lineType=cv2.LINE_8, shift=_SHIFT)
    dist = ndimage.distance_transform_edt(road == 0) * res  # metres from the drivable area
    shoulder = rng.uniform(*cfg.shoulder_m)
    ramp = np.maximum(dist - shoulder, 0.0)

    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    xx, yy = x0 + (xx + 0.5) * res, y0 + (yy + 0.5) * res

    def wave(wavelength: float) -> np.ndarray:
        # a smooth field in [-1, 1]: two crossed sines at a random orientation and phase
        a = rng.uniform(0, np.pi)
        u = xx * np.cos(a) + yy * np.sin(a)
        v = -xx * np.sin(a) + yy * np.cos(a)
        ph = rng.uniform(0, 2 * np.pi, 2)
        return np.sin(2 * np.pi * u / wavelength + ph[0]) * np.cos(
            2 * np.pi * v / wavelength + ph[1]
        )

    lo, hi = cfg.slope
    slope = lo + (hi - lo) * 0.5 * (1.0 + wave(rng.uniform(*cfg.wavelength_m)))
    height = np.clip(slope * ramp, -cfg.max_rise_m, cfg.max_rise_m)
    bump = rng.uniform(*cfg.bump_m) * wave(cfg.bump_wavelength_m * rng.uniform(0.7, 1.4))
    height += bump * np.minimum(ramp, 1.0)  # bumps fade in over the first metre past the shoulder
    if cfg.road_relief_m[1] > 0:  # drawn last: worlds without relief are what they were
        amp = rng.uniform(*cfg.road_relief_m)
        lo_w, hi_w = cfg.road_relief_wavelength_m
        # a long swell and a shorter one across it, both through road and roadside alike
        height += amp * (
            0.7 * wave(rng.uniform(lo_w, hi_w)) + 0.3 * wave(rng.uniform(lo_w, hi_w) / 2)
        )
    return OffroadHeight(height, x0, y0, res)


def with_terrain(world: World, *, seed: int, cfg: TerrainConfig | None = None) -> World:
    """`world` with off-road terrain added to its ground (see the module docstring). A recorded
    world (one with a trajectory: AV2, whose ground raster is the real terrain) is returned as
    it is."""
    if world.trajectory is not None:
        return world
    offroad = offroad_height(world, seed=seed, cfg=cfg)
    base = world.ground_height

    def ground_height(xy_m: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy_m, np.float64).reshape(-1, 2)
        z = offroad(xy)
        if base is not None:
            z = z + np.asarray(base(xy), np.float64).reshape(-1)
        return z

    relief = "+relief" if cfg is not None and cfg.road_relief_m[1] > 0 else ""
    return replace(world, name=f"{world.name}+terrain{seed}{relief}", ground_height=ground_height)
