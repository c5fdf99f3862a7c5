"""Simulated pinhole cameras: a nuScenes-like 6-camera rig rendering the World's ground.

Rendering is inverse projection, one ray per pixel, all pixels of a camera at once: the ray of
pixel (u, v) is K^-1 [u, v, 1] turned into the map frame by ego pose ∘ extrinsic. Descending
rays are cast against the same height field as the LiDAR (raycast._cast_ground: road and
off-road at the ground height, raised sidewalks / medians at curb height with vertical curb
faces between, materials and paint freshness from the SurfaceRaster); obstacles are the LiDAR's
prisms, tested only by the pixels inside each prism's projected bounding box. What a ray hits
gets an albedo (asphalt with value noise fixed in the map frame, so it stays put between frames;
white paint blended by its freshness, i.e. worn paint fades into the asphalt; concrete slabs;
vegetation; obstacle colours), a sun / sky light that varies per frame, distance haze, and sky
above the horizon. The sensor adds auto-exposure error, a per-camera white-balance tint,
vignetting, shot and read noise, gamma, 8-bit quantization and JPEG compression.

Left out: shadows, motion blur, lens distortion (images are rectified: D = 0), the ego body.
All paint is white (a World's PaintMark carries no colour).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from autolabel.elements import Pose
from autolabel.scene import CameraCalibration, CameraImage
from autolabel.sim.materials import BUILDING, CAR, METAL, VEGETATION, material_id
from autolabel.sim.raycast import Prism, PrismCache, _cast_ground, _cast_prism
from autolabel.sim.surface_raster import OFFROAD, RAISED, SurfaceRaster
from autolabel.world import Obstacle, World

# base_link axes (x forward, y left, z up) of the optical frame's axes (x right, y down, z fwd).
_BODY_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole camera: image size, intrinsics (pixel centres on integers) and mounting.

    `mount_xyz_m` is the optical centre in base_link; `yaw_rad` turns the viewing direction
    left of +x, `pitch_rad` > 0 tilts it down, `roll_rad` turns it about the viewing axis.
    """

    name: str
    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    mount_xyz_m: tuple[float, float, float] = (1.7, 0.0, 1.5)
    yaw_rad: float = 0.0
    pitch_rad: float = 0.0
    roll_rad: float = 0.0

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("camera name must not be empty")
        if not (8 <= self.width_px <= 8192 and 8 <= self.height_px <= 8192):
            raise ValueError(
                f"camera {self.name}: image size {self.width_px}x{self.height_px} outside 8..8192"
            )
        if not (self.fx_px > 0 and self.fy_px > 0):
            raise ValueError(f"camera {self.name}: focal lengths must be positive")

    def intrinsics(self) -> np.ndarray:
        """K [3, 3]."""
        return np.array(
            [[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]]
        )

    def extrinsic(self) -> Pose:
        """Optical frame -> base_link."""
        cy, sy = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        cp, sp = np.cos(self.pitch_rad), np.sin(self.pitch_rad)
        cr, sr = np.cos(self.roll_rad), np.sin(self.roll_rad)
        rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
        ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
        rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
        return Pose(rz @ ry @ rx @ _BODY_FROM_OPTICAL, np.array(self.mount_xyz_m, float))

    def calibration(self) -> CameraCalibration:
        return CameraCalibration(
            frame_id=self.name,
            width=self.width_px,
            height=self.height_px,
            K=self.intrinsics(),
            camera_to_ego=self.extrinsic(),
            D=(0.0, 0.0, 0.0, 0.0, 0.0),
            distortion_model="plumb_bob",
        )

    def pixel_rays(self) -> np.ndarray:
        """Unit ray directions [H, W, 3] in the optical frame, one per pixel centre."""
        u, v = np.meshgrid(np.arange(self.width_px), np.arange(self.height_px))
        d = np.stack(
            [(u - self.cx_px) / self.fx_px, (v - self.cy_px) / self.fy_px, np.ones(u.shape)],
            axis=-1,
        )
        return d / np.linalg.norm(d, axis=-1, keepdims=True)


# nuScenes' rig (scene-0061 calibration, rounded): name, mount (m, base_link), yaw (deg), focal
# length at 1600 px width. The back camera is wider (fx 809 px: ~90 degrees).
_NUSCENES_RIG: tuple[tuple[str, tuple[float, float, float], float, float], ...] = (
    ("CAM_FRONT", (1.70, 0.02, 1.51), 0.0, 1266.0),
    ("CAM_FRONT_LEFT", (1.52, 0.49, 1.51), 55.0, 1260.0),
    ("CAM_FRONT_RIGHT", (1.55, -0.49, 1.50), -55.0, 1260.0),
    ("CAM_BACK", (0.03, 0.00, 1.58), 180.0, 809.0),
    ("CAM_BACK_LEFT", (1.04, 0.48, 1.56), 110.0, 1256.0),
    ("CAM_BACK_RIGHT", (1.05, -0.49, 1.56), -110.0, 1256.0),
)


def nuscenes_rig(width_px: int = 480, height_px: int = 270) -> tuple[CameraSpec, ...]:
    """The six nuScenes cameras (360 degrees with overlaps), scaled from 1600 x 900 px.

    The default 480 x 270 (0.3 of nuScenes) keeps rendering a few hundred ms per frame here.
    """
    scale = width_px / 1600.0
    return tuple(
        CameraSpec(
            name=name,
            width_px=width_px,
            height_px=height_px,
            fx_px=f * scale,
            fy_px=f * scale,
            cx_px=(width_px - 1) / 2.0,
            cy_px=(height_px - 1) / 2.0,
            mount_xyz_m=xyz,
            yaw_rad=float(np.radians(yaw)),
        )
        for name, xyz, yaw, f in _NUSCENES_RIG
    )


# -- appearance ------------------------------------------------------------------------------
_ASPHALT_RGB = np.array([0.13, 0.13, 0.135])
_PAINT_RGB = np.array([0.78, 0.78, 0.76])
_CONCRETE_RGB = np.array([0.36, 0.35, 0.33])
_CURB_RGB = np.array([0.45, 0.44, 0.42])
_GRASS_RGB = np.array([0.07, 0.11, 0.045])
_OBSTACLE_RGB = {
    material_id(CAR): None,  # a colour per vehicle
    material_id(METAL): np.array([0.3, 0.3, 0.32]),
    material_id(BUILDING): np.array([0.42, 0.36, 0.3]),
    material_id(VEGETATION): np.array([0.05, 0.12, 0.04]),
}
_CAR_PALETTE = np.array(
    [[0.7, 0.7, 0.72], [0.05, 0.05, 0.06], [0.5, 0.06, 0.05], [0.1, 0.15, 0.4], [0.35, 0.36, 0.38]]
)
_HAZE_M = 350.0  # extinction distance of the distance haze


def _hash01(ix: np.ndarray, iy: np.ndarray, seed: int) -> np.ndarray:
    """A hash of integer lattice points -> [0, 1) (wrapping uint32 arithmetic)."""
    h = ix.astype(np.uint32) * np.uint32(0x8DA6B343) ^ iy.astype(np.uint32) * np.uint32(0xD8163841)
    h ^= np.uint32(seed * 0x9E3779B1 & 0xFFFFFFFF)
    h ^= h >> np.uint32(15)
    h *= np.uint32(0x2C1B3C6D)
    h ^= h >> np.uint32(12)
    h *= np.uint32(0x297A2D39)
    h ^= h >> np.uint32(15)
    return h.astype(np.float64) / 4294967296.0


def value_noise(xy_m: np.ndarray, cell_m: float, seed: int) -> np.ndarray:
    """Smooth noise in [-1, 1] at map points [N, 2]: bilinear (smoothstep) lattice values."""
    g = np.asarray(xy_m, dtype=np.float64) / cell_m
    i = np.floor(g)
    f = g - i
    f = f * f * (3.0 - 2.0 * f)
    ix, iy = i[:, 0].astype(np.int64), i[:, 1].astype(np.int64)
    a, b = _hash01(ix, iy, seed), _hash01(ix + 1, iy, seed)
    c, d = _hash01(ix, iy + 1, seed), _hash01(ix + 1, iy + 1, seed)
    top = a + (b - a) * f[:, 0]
    bot = c + (d - c) * f[:, 0]
    return 2.0 * (top + (bot - top) * f[:, 1]) - 1.0


def ground_albedo(
    xy_m: np.ndarray, kind: np.ndarray, paint: np.ndarray, face: np.ndarray
) -> np.ndarray:
    """RGB albedo [N, 3] of ground hits: map points [N, 2], SurfaceRaster kind and paint
    freshness (0-255), and whether the hit is a curb face."""
    n = len(xy_m)
    out = np.empty((n, 3))
    fine = value_noise(xy_m, 0.12, 1)
    coarse = value_noise(xy_m, 1.5, 2)
    blotch = value_noise(xy_m, 6.0, 3)
    tone = 1.0 + 0.22 * fine + 0.12 * coarse + 0.15 * blotch
    out[:] = _ASPHALT_RGB * tone[:, None]
    # paint: freshness blends white into the asphalt, with streaks where it is worn
    fresh = paint.astype(np.float64) / 255.0
    fresh = np.clip(fresh * (1.0 + 0.35 * value_noise(xy_m, 0.3, 4)), 0.0, 1.0)
    painted = fresh > 0
    out[painted] += (_PAINT_RGB * (1.0 + 0.05 * fine[painted, None]) - out[painted]) * fresh[
        painted, None
    ]
    raised = kind == RAISED
    if raised.any():
        # concrete slabs with dark joints every 1.5 m
        xy = xy_m[raised]
        joint = np.minimum(np.abs(((xy + 0.75) % 1.5) - 0.75).min(axis=1) / 0.02, 1.0)
        out[raised] = _CONCRETE_RGB * ((1.0 + 0.08 * fine[raised]) * (0.6 + 0.4 * joint))[:, None]
    off = kind == OFFROAD
    if off.any():
        out[off] = _GRASS_RGB * (1.0 + 0.35 * fine[off] + 0.3 * coarse[off])[:, None]
    if face.any():
        out[face] = _CURB_RGB * (1.0 + 0.05 * fine[face])[:, None]
    return np.clip(out, 0.0, 1.0)


def _sky(d_map: np.ndarray, light: Lighting) -> np.ndarray:
    """Sky radiance [N, 3] for ray directions [N, 3]: bright near the horizon, bluer above."""
    up = np.clip(d_map[:, 2], 0.0, 1.0)[:, None]
    horizon = np.array([0.82, 0.85, 0.9])
    zenith = np.array([0.35, 0.5, 0.85])
    return light.sky_gain * (horizon + (zenith - horizon) * np.sqrt(up))


@dataclass(frozen=True)
class Lighting:
    """One frame's light: sun on the ground, sky brightness, camera exposure."""

    sun_gain: float = 1.0
    sky_gain: float = 1.0
    exposure: float = 2.4  # linear radiance -> sensor signal before gamma

    @staticmethod
    def draw(rng: np.random.Generator) -> Lighting:
        """Overcast to sunny: the light level and its auto-exposure error vary per frame."""
        sun = float(rng.uniform(0.7, 1.3))
        return Lighting(
            sun_gain=sun,
            sky_gain=float(sun * rng.uniform(0.85, 1.1)),
            exposure=float(2.4 / sun * np.exp(0.15 * rng.standard_normal())),
        )


@dataclass(frozen=True)
class SensorNoise:
    """Sensor model: shot noise (std = shot * sqrt(signal)), read noise, vignetting, JPEG."""

    shot: float = 0.012
    read: float = 0.006
    vignetting: float = 0.25  # relative fall-off at the image corner
    jpeg_quality: int = 85

    def __post_init__(self) -> None:
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in 1..100, got {self.jpeg_quality}")


class CameraSimulator:
    """Renders the cameras of a rig in one World (holds the raster tiles and prism cache)."""

    def __init__(
        self,
        world: World,
        rig: Sequence[CameraSpec],
        *,
        max_range_m: float = 100.0,
        noise: SensorNoise | None = None,
    ) -> None:
        if not rig:
            raise ValueError("the camera rig is empty")
        names = [c.name for c in rig]
        if len(set(names)) != len(names):
            raise ValueError(f"camera names must be unique, got {names}")
        self.world = world
        self.rig = tuple(rig)
        self.max_range_m = float(max_range_m)
        self.noise = noise or SensorNoise()
        self.surface = SurfaceRaster(world.surface)
        self._rays = [c.pixel_rays().reshape(-1, 3) for c in self.rig]
        self._extrinsics = [c.extrinsic() for c in self.rig]
        self._vignette = [self._vignette_of(c) for c in self.rig]
        self._prisms = PrismCache(self.world.ground_height, static=self.world.obstacles)

    def _vignette_of(self, cam: CameraSpec) -> np.ndarray:
        u, v = np.meshgrid(np.arange(cam.width_px), np.arange(cam.height_px))
        r2 = ((u - cam.cx_px) / (cam.width_px / 2)) ** 2 + (
            (v - cam.cy_px) / (cam.height_px / 2)
        ) ** 2
        return (1.0 - self.noise.vignetting * r2 / 2.0).reshape(-1, 1)

    def render(
        self,
        ego_pose: Pose,
        *,
        obstacles: Sequence[Obstacle] = (),
        rng: np.random.Generator,
        lighting: Lighting | None = None,
    ) -> list[np.ndarray]:
        """One image per camera, BGR uint8 [H, W, 3], from `ego_pose` (base_link -> map)."""
        light = lighting or Lighting.draw(rng)
        near = self._near_prisms(ego_pose, obstacles)
        return [self._render_camera(i, ego_pose, near, light, rng) for i in range(len(self.rig))]

    def capture(
        self,
        ego_pose: Pose,
        *,
        obstacles: Sequence[Obstacle] = (),
        rng: np.random.Generator,
        lighting: Lighting | None = None,
    ) -> list[CameraImage]:
        """`render` + JPEG compression, stamped with the pose's time."""
        images = self.render(ego_pose, obstacles=obstacles, rng=rng, lighting=lighting)
        out = []
        for cam, img in zip(self.rig, images, strict=True):
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, self.noise.jpeg_quality])
            assert ok, "cv2.imencode failed on a uint8 image"
            out.append(CameraImage(int(ego_pose.timestamp_ns), cam.name, buf.tobytes(), "jpeg"))
        return out

    # -- internals ----------------------------------------------------------------------------
    def _near_prisms(self, ego_pose: Pose, obstacles: Sequence[Obstacle]) -> list[Prism]:
        """Prisms of the World's obstacles and `obstacles` within the cameras' range."""
        return self._prisms.near(obstacles, ego_pose.translation, self.max_range_m + 5.0)

    def _render_camera(
        self, i: int, ego_pose: Pose, prisms: list[Prism], light: Lighting, rng: np.random.Generator
    ) -> np.ndarray:
        cam = self.rig[i]
        pose = ego_pose.compose(self._extrinsics[i])  # optical -> map
        d = self._rays[i] @ pose.rotation.T  # [P, 3] map frame
        o = pose.translation
        n = len(d)
        t = np.full(n, np.inf)
        rgb = _sky(d, light)
        down = np.flatnonzero(d[:, 2] < -1e-6)
        s = self.world.surface
        if len(down):
            window = self.surface.window(o[:2], self.max_range_m)
            od = np.broadcast_to(o, (len(down), 3))
            tg, kind, paint, face = _cast_ground(
                od, d[down], window, s.curb_height_m, self.world.ground_height, self.max_range_m
            )
            hit = np.isfinite(tg)
            idx = down[hit]
            t[idx] = tg[hit]
            xy = o[:2] + tg[hit, None] * d[idx, :2]
            albedo = ground_albedo(xy, kind[hit], paint[hit], face[hit])
            shade = np.where(face[hit], 0.75, 1.0)[:, None]
            rgb[idx] = albedo * shade * light.sun_gain
        self._cast_obstacles(cam, pose, d, prisms, t, rgb, light)
        hit = np.isfinite(t)
        fog = np.exp(-t[hit] / _HAZE_M)[:, None]
        rgb[hit] = rgb[hit] * fog + _sky(d[hit] * [1.0, 1.0, 0.0], light) * (1.0 - fog)
        # sensor: exposure, white balance, vignetting, noise, gamma, 8 bits
        wb = 1.0 + 0.03 * rng.standard_normal(3)
        sig = rgb * (light.exposure * 0.4 * wb) * self._vignette[i]
        nz = self.noise
        sig = sig + rng.standard_normal(sig.shape) * (
            nz.shot * np.sqrt(np.clip(sig, 0.0, None)) + nz.read
        )
        out = np.clip(sig, 0.0, 1.0) ** (1.0 / 2.2)
        img = np.round(out * 255.0).astype(np.uint8).reshape(cam.height_px, cam.width_px, 3)
        return np.ascontiguousarray(img[..., ::-1])  # BGR, as OpenCV encodes

    def _cast_obstacles(
        self,
        cam: CameraSpec,
        pose: Pose,
        d: np.ndarray,
        prisms: list[Prism],
        t: np.ndarray,
        rgb: np.ndarray,
        light: Lighting,
    ) -> None:
        """Nearer obstacle hits overwrite `t` and `rgb` in place; each prism is tested only by
        the pixels inside its projected bounding box."""
        k = cam.intrinsics()
        inv = pose.inverse()
        o = pose.translation
        w, h = cam.width_px, cam.height_px
        # nearest first, so that what a near obstacle hides is skipped for the ones behind it
        ring_c = [p.ring_m[:-1].mean(axis=0) for p in prisms]
        reach = [
            max(0.0, float(np.hypot(*(c - o[:2])) - np.hypot(*(p.ring_m - c).T).max()))
            for p, c in zip(prisms, ring_c, strict=True)
        ]
        for j in np.argsort(reach):
            prism = prisms[j]
            ring = prism.ring_m[:-1]
            corners = np.concatenate(
                [
                    np.column_stack([ring, np.full(len(ring), prism.base_z_m)]),
                    np.column_stack([ring, np.full(len(ring), prism.top_z_m)]),
                ]
            )
            pc = inv.apply(corners)
            if (pc[:, 2] <= 0.05).all():
                continue  # behind the camera
            if (pc[:, 2] <= 0.05).any():
                c0, r0, c1, r1 = 0, 0, w, h  # straddles the image plane: test every pixel
            else:
                uv = (pc @ k.T)[:, :2] / pc[:, 2:3]
                c0, r0 = np.floor(uv.min(axis=0)).astype(int)
                c1, r1 = np.ceil(uv.max(axis=0)).astype(int) + 1
                c0, r0, c1, r1 = max(c0, 0), max(r0, 0), min(c1, w), min(r1, h)
                if c0 >= c1 or r0 >= r1:
                    continue
            rows = np.arange(r0, r1)
            idx = (rows[:, None] * w + np.arange(c0, c1)[None, :]).reshape(-1)
            # a ray's range is at least the horizontal distance to the footprint
            idx = idx[t[idx] > reach[j]]
            if len(idx) == 0:
                continue
            tp, cos = _cast_prism(np.broadcast_to(o, (len(idx), 3)), d[idx], prism)
            closer = tp < t[idx]
            if not closer.any():
                continue
            sel = idx[closer]
            t[sel] = tp[closer]
            rgb[sel] = (
                self._obstacle_rgb(prism) * (0.35 + 0.65 * cos[closer, None]) * light.sun_gain
            )

    def _obstacle_rgb(self, prism: Prism) -> np.ndarray:
        base = _OBSTACLE_RGB.get(prism.material)
        if base is not None:
            return base
        # a stable colour per vehicle from its footprint position
        c = prism.ring_m[:-1].mean(axis=0)
        j = int(_hash01(np.array([int(c[0] * 10)]), np.array([int(c[1] * 10)]), 7)[0] * 5)
        return _CAR_PALETTE[j]
