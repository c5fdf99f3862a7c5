"""Camera bird's-eye-view features: images sampled at the ground under every BEV cell.

No learning is needed for what geometry gives: each BEV cell centre of the keyframe's
ego frame is put on the local ground (the LiDAR BEV's road surface, `autolabel.bev.road_ground`,
or any per-cell ground height or plane, when the caller has it, else z = 0 in base_link), moved
into the ego frame of the image's own time
(ego poses of both times), into the camera (extrinsic) and through K onto the image; cv2.remap
samples the image there. Samples are weighted by visibility (in front of the camera, inside the
image) and distance (a far cell covers a fraction of a pixel in depth and its ground point
drifts most with a pitch error: weight 1 / (1 + (d / falloff)^2), 0 beyond max range), and
accumulated over every image of every camera within the keyframe's time window, as the LiDAR
channels accumulate sweeps (autolabel/bev.py). Occlusion is not modelled: a car standing on a
cell paints its colour there (the LiDAR height channels say where that happens).

Channels (float32 [C, H, W], 0 where nothing was observed):
  cam_grey_mean    weighted mean luminance (0..1, after per-image exposure normalization)
  cam_grey_max     max luminance over the samples with weight >= `max_min_weight`
  cam_yellow       weighted mean of min(R, G) - B, clipped at 0 (yellow paint; 0 for white)
  cam_saturation   weighted mean of max(R, G, B) - min(R, G, B)
  cam_observed     1 - exp(-sum of weights): how well the cell was seen

These are their own array, not the 8 LiDAR channels (training caches depend on those);
concatenate the two where both are wanted.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from autolabel.elements import Pose
from autolabel.grid import BevGrid
from autolabel.scene import CameraCalibration, CameraImage

CAMERA_BEV_CHANNELS: tuple[str, ...] = (
    "cam_grey_mean",
    "cam_grey_max",
    "cam_yellow",
    "cam_saturation",
    "cam_observed",
)
NUM_CAMERA_BEV_CHANNELS = len(CAMERA_BEV_CHANNELS)


@dataclass(frozen=True)
class CameraBevConfig:
    """How camera keyframe features are built."""

    window_s: float = 1.0  # images within +-window_s of the keyframe
    near_m: float = 0.5  # a cell must lie this far in front of the camera
    falloff_m: float = 15.0  # distance at which a sample's weight halves
    max_range_m: float = 40.0  # samples farther away get weight 0
    border_px: float = 1.0  # stay this far inside the image (bilinear support)
    max_min_weight: float = 0.3  # samples counted in cam_grey_max (0.3 = within ~23 m)
    exposure_target: float = 0.3  # per-image median ground luminance is scaled to this (0: off)
    # n x n samples per cell, averaged (1 = the cell centre only: a 0.15 m line in a 0.3 m cell
    # is hit or missed by that one sample; with more it covers its share of the cell)
    supersample: int = 1
    # Occlusion (only with an obstacle map, e.g. from the LiDAR BEV: `obstacles=`): a sample is
    # dropped when something stands on its cell or on the way from the camera to it.
    occlusion_samples: int = 24  # points tested along each camera -> cell segment
    occlusion_margin_m: float = 0.1  # an obstacle must rise this far above the ray
    min_obstacle_m: float = 0.3  # lower things (curbs: 0.15 m) hide nothing

    def __post_init__(self) -> None:
        if self.window_s < 0:
            raise ValueError(f"window_s must be >= 0, got {self.window_s}")
        if not (self.falloff_m > 0 and self.max_range_m > 0 and self.near_m > 0):
            raise ValueError("near_m, falloff_m and max_range_m must be positive")
        if self.supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {self.supersample}")
        if self.occlusion_samples < 1:
            raise ValueError(f"occlusion_samples must be >= 1, got {self.occlusion_samples}")


def project_to_image(points_cam: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Optical-frame points [N, 3] -> (pixel coordinates [N, 2] (u, v), depth [N]).

    Pixel centres on integers (K's convention). Points at depth <= 0 get NaN coordinates.
    """
    p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (p @ np.asarray(K, dtype=np.float64).T)[:, :2] / z[:, None]
    uv[z <= 0] = np.nan
    return uv, z


def project_ego_points(
    points_ego: np.ndarray, cam: CameraCalibration
) -> tuple[np.ndarray, np.ndarray]:
    """base_link points [N, 3] -> (pixel coordinates [N, 2], depth [N]) in camera `cam`."""
    return project_to_image(cam.camera_to_ego.inverse().apply(points_ego), cam.K)


class CameraBevProjector:
    """Remap tables from the BEV grid into each camera, and the accumulation of samples.

    The tables of the keyframe's own images (same ego pose, flat ground) depend only on the
    calibration and the grid: they are computed once here. Images from other times of the
    window, or a fitted ground, need their own tables (component-wise products over the cells).
    """

    def __init__(
        self,
        grid: BevGrid,
        cameras: Mapping[str, CameraCalibration],
        cfg: CameraBevConfig | None = None,
    ) -> None:
        if not cameras:
            raise ValueError("no cameras to project into")
        for name, cam in cameras.items():
            k = np.asarray(cam.K, dtype=np.float64)
            if k.shape != (3, 3) or k[1, 0] != 0 or not np.array_equal(k[2], [0.0, 0.0, 1.0]):
                raise ValueError(
                    f"camera {name}: K must be a pinhole [[fx, s, cx], [0, fy, cy], [0, 0, 1]]"
                )
        self.grid = grid
        self.cameras = dict(cameras)
        self.cfg = cfg or CameraBevConfig()
        h, w = grid.shape
        cc, rr = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        cells = grid.to_m(np.stack([cc.ravel(), rr.ravel()], axis=1))  # [H*W, 2]
        self._cells_x, self._cells_y = cells[:, 0].copy(), cells[:, 1].copy()
        # the points the tables sample: the cell centres, or n x n points per cell (a grid n
        # times finer over the same patch, row-major [H*n, W*n])
        n = self.cfg.supersample
        self._n = n
        if n == 1:
            self._sample_x, self._sample_y = self._cells_x, self._cells_y
        else:
            fc, fr = np.meshgrid((np.arange(w * n) + 0.5) / n, (np.arange(h * n) + 0.5) / n)
            fine = grid.to_m(np.stack([fc.ravel(), fr.ravel()], axis=1))
            self._sample_x, self._sample_y = fine[:, 0].copy(), fine[:, 1].copy()
        self._static = {name: self._tables(cam, None, None) for name, cam in self.cameras.items()}

    def tables(
        self, name: str, rel: Pose | None = None, plane: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(map_x, map_y, weight), each float32 [H, W], for camera `name`: where each cell lands
        in its image and how much it counts (0 = not seen). `rel` maps the keyframe's ego frame
        into the ego frame at the image's time (None: the same), `plane` the ground: plane
        coefficients (a, b, c) of z = a + b x + c y, or the ground height of every cell [H, W]
        (any surface model the LiDAR BEV fits), None for z = 0."""
        cam = self.cameras.get(name)
        if cam is None:
            raise ValueError(f"unknown camera {name!r} (cameras: {sorted(self.cameras)})")
        if rel is None and plane is None:
            return self._static[name]
        return self._tables(cam, rel, plane)

    def _tables(
        self, cam: CameraCalibration, rel: Pose | None, plane: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cfg = self.cfg
        x, y = self._sample_x, self._sample_y
        to_cam = cam.camera_to_ego.inverse()
        if rel is not None:
            to_cam = to_cam.compose(rel)
        m, t = to_cam.rotation, to_cam.translation
        # component-wise: numpy's [N, 3] @ [3, 3] is several times slower for N = 20k
        if plane is None:
            px, py, pz = (m[i, 0] * x + m[i, 1] * y + t[i] for i in range(3))
        else:
            z = self._ground_z(plane)
            px, py, pz = (m[i, 0] * x + m[i, 1] * y + m[i, 2] * z + t[i] for i in range(3))
        k = np.asarray(cam.K, dtype=np.float64)
        front = pz > cfg.near_m
        inv_z = 1.0 / np.where(front, pz, 1.0)
        u = (k[0, 0] * px + k[0, 1] * py) * inv_z + k[0, 2]
        v = (k[1, 1] * py) * inv_z + k[1, 2]
        dist2 = px * px + py * py + pz * pz
        b = cfg.border_px
        seen = front & (dist2 < cfg.max_range_m**2)
        seen &= (u >= b) & (u <= cam.width - 1 - b) & (v >= b) & (v <= cam.height - 1 - b)
        weight = np.where(seen, 1.0 / (1.0 + dist2 / cfg.falloff_m**2), 0.0)
        shape = (self.grid.shape[0] * self._n, self.grid.shape[1] * self._n)
        map_x = np.where(seen, u, -10.0).astype(np.float32).reshape(shape)
        map_y = np.where(seen, v, -10.0).astype(np.float32).reshape(shape)
        return map_x, map_y, weight.astype(np.float32).reshape(shape)

    def _ground_z(self, ground: np.ndarray, *, per_cell: bool = False) -> np.ndarray:
        """Ground heights from plane coefficients (a, b, c) or heights per cell [H, W]: at the
        table's sample points (row-major, `supersample`^2 per cell), or with `per_cell` at
        the cell centres [H*W]."""
        g = np.asarray(ground, dtype=np.float64)
        n = 1 if per_cell else self._n
        if g.shape == (3,):
            x, y = (self._cells_x, self._cells_y) if per_cell else (self._sample_x, self._sample_y)
            return g[0] + g[1] * x + g[2] * y
        if g.shape == self.grid.shape:
            return (g if n == 1 else np.repeat(np.repeat(g, n, axis=0), n, axis=1)).reshape(-1)
        raise ValueError(
            f"ground must be plane coefficients (3,) or heights per cell {self.grid.shape}, "
            f"got shape {g.shape}"
        )

    def new_sums(self) -> np.ndarray:
        """An empty accumulator [6, H, W]: sum w, sum w grey, sum w yellow, sum w sat, max
        grey, sum w over the samples that count for the max."""
        return np.zeros((6, *self.grid.shape), np.float32)

    def accumulate(
        self,
        sums: np.ndarray,
        pixels: np.ndarray,
        name: str,
        rel: Pose | None = None,
        plane: np.ndarray | None = None,
        obstacles: np.ndarray | None = None,
    ) -> None:
        """Add one BGR uint8 image [h, w, 3] of camera `name` into `sums` (in place).

        `obstacles` [H, W]: the height in metres of what stands on each cell of the keyframe's
        grid (0 or NaN = nothing, the ground is open); cells hidden from this camera by them
        (`occluded`) get no sample."""
        cam = self.cameras[name]
        if pixels.shape[:2] != (cam.height, cam.width) or pixels.ndim != 3:
            raise ValueError(
                f"camera {name}: image shape {pixels.shape} does not match its calibration "
                f"{cam.width}x{cam.height}"
            )
        map_x, map_y, weight = self.tables(name, rel, plane)
        bgr = cv2.remap(pixels, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        if self._n > 1:
            # the cell's colour: the mean of its seen samples; its weight: the samples' mean
            n, (h, w) = self._n, self.grid.shape
            ws = weight.reshape(h, n, w, n)
            seen_n = (ws > 0).sum(axis=(1, 3))
            colour = (bgr.reshape(h, n, w, n, 3) * (ws > 0)[..., None]).sum(axis=(1, 3))
            bgr = colour / np.maximum(seen_n, 1)[..., None]
            weight = ws.mean(axis=(1, 3))
        idx = np.flatnonzero(weight)
        if obstacles is not None and len(idx):
            idx = idx[~self.occluded(name, idx, obstacles, rel, plane)]
        if len(idx) == 0:
            return
        # the whole grid was remapped above (a fraction of a ms); the seen cells only from here
        flat = bgr.reshape(-1, 3)[idx].astype(np.float32) * np.float32(1.0 / 255.0)
        b, g, r = flat[:, 0], flat[:, 1], flat[:, 2]
        grey = 0.114 * b + 0.587 * g + 0.299 * r  # BT.601 luma
        if self.cfg.exposure_target > 0:
            # auto-exposure differs per image and per frame: anchor each image's median ground
            # luminance (what the cells see: mostly road) at one level
            med = float(np.median(grey))
            gain = np.float32(np.clip(self.cfg.exposure_target / max(med, 1e-3), 0.25, 4.0))
            b, g, r, grey = b * gain, g * gain, r * gain, grey * gain
        yellow = np.maximum(np.minimum(g, r) - b, 0.0)
        sat = np.maximum(np.maximum(b, g), r) - np.minimum(np.minimum(b, g), r)
        wt = weight.reshape(-1)[idx]
        s = sums.reshape(6, -1)
        s[0, idx] += wt
        s[1, idx] += wt * grey
        s[2, idx] += wt * yellow
        s[3, idx] += wt * sat
        strong = wt >= self.cfg.max_min_weight
        js = idx[strong]
        s[4, js] = np.maximum(s[4, js], grey[strong])
        s[5, js] += wt[strong]

    def occluded(
        self,
        name: str,
        cells: np.ndarray,
        obstacles: np.ndarray,
        rel: Pose | None = None,
        plane: np.ndarray | None = None,
    ) -> np.ndarray:
        """bool [len(cells)]: is the ground of each cell (flat indices into the grid) hidden
        from camera `name` by `obstacles` (height above the ground per cell [H, W], metres)?

        Obstacles lower than `min_obstacle_m` are ignored (a curb hides nothing). A cell is
        hidden when an obstacle stands on it, or when, at one of
        `occlusion_samples` points along the segment from the camera centre to the cell's
        ground point, the obstacle under that point rises `occlusion_margin_m` above the
        segment. Obstacle heights count from the same ground as the cells (z = 0, or `plane`).
        Points outside the grid are taken as open."""
        cfg = self.cfg
        top = np.nan_to_num(np.asarray(obstacles, dtype=np.float64), nan=0.0)
        if top.shape != self.grid.shape:
            raise ValueError(f"obstacles must be {self.grid.shape}, got {top.shape}")
        top = top.reshape(-1)
        cells = np.asarray(cells, dtype=np.int64)
        cam = self.cameras[name]
        centre = cam.camera_to_ego.translation  # in the ego frame at the image's time
        if rel is not None:
            centre = rel.inverse().apply(centre[None, :])[0]  # into the keyframe's frame
        cx, cy, cz = (float(v) for v in centre)
        px, py = self._cells_x[cells], self._cells_y[cells]
        cell_z = None if plane is None else self._ground_z(plane, per_cell=True)
        ground = np.zeros(len(cells)) if cell_z is None else cell_z[cells]
        top = np.where(top > cfg.min_obstacle_m, top, 0.0)
        hidden = top[cells] > 0
        w = self.grid.shape[1]
        n = cfg.occlusion_samples
        for f in (np.arange(n) + 0.5) / n:  # the cell's own obstacle is tested above
            qxy = np.column_stack([cx + f * (px - cx), cy + f * (py - cy)])
            ray_z = cz + f * (ground - cz)
            row, col, inside = self.grid.cell_of(qxy)
            q = np.where(inside, row * w + col, 0)
            q_ground = 0.0 if cell_z is None else cell_z[q]
            hidden |= inside & (q_ground + top[q] > ray_z + cfg.occlusion_margin_m) & (top[q] > 0)
        return hidden

    @staticmethod
    def features(sums: np.ndarray) -> np.ndarray:
        """The accumulator -> channels [NUM_CAMERA_BEV_CHANNELS, H, W] float32."""
        w = sums[0]
        seen = w > 1e-6
        safe = np.where(seen, w, 1.0)
        out = np.zeros((NUM_CAMERA_BEV_CHANNELS, *w.shape), np.float32)
        out[0] = np.where(seen, sums[1] / safe, 0.0)
        out[1] = np.where(sums[5] > 0, sums[4], out[0])  # far-only cells: the mean stands in
        out[2] = np.where(seen, sums[2] / safe, 0.0)
        out[3] = np.where(seen, sums[3] / safe, 0.0)
        out[4] = 1.0 - np.exp(-w)
        np.clip(out[:4], 0.0, 1.0, out=out[:4])
        return out


def relative_pose(keyframe_pose: Pose, image_pose: Pose) -> Pose | None:
    """keyframe ego frame -> image-time ego frame (None when both poses are the same)."""
    if np.array_equal(keyframe_pose.rotation, image_pose.rotation) and np.array_equal(
        keyframe_pose.translation, image_pose.translation
    ):
        return None
    return image_pose.inverse().compose(keyframe_pose)


class ImageWindow:
    """Streaming accumulation: push decoded images in time order with the ego pose at each
    image's time, ask for keyframe features. Images are kept while a keyframe window can still
    use them: memory is bounded by the window, not the log length."""

    def __init__(self, projector: CameraBevProjector) -> None:
        self.projector = projector
        self.window_ns = int(projector.cfg.window_s * 1e9)
        self._buf: deque[tuple[int, str, Pose, np.ndarray]] = deque()

    def push(self, image: CameraImage, ego_pose: Pose) -> None:
        if image.pixels is None:
            raise ValueError(f"image of {image.frame_id} at {image.timestamp_ns} is not decoded")
        if image.frame_id not in self.projector.cameras:
            raise ValueError(
                f"image of unknown camera {image.frame_id!r} "
                f"(cameras: {sorted(self.projector.cameras)})"
            )
        t = int(image.timestamp_ns)
        if self._buf and t < self._buf[-1][0]:
            raise ValueError(f"images out of order: {t} after {self._buf[-1][0]}")
        self._buf.append((t, image.frame_id, ego_pose, image.pixels))

    def evict_before(self, timestamp_ns: int) -> None:
        """Drop images that no keyframe at or after `timestamp_ns` can use."""
        while self._buf and self._buf[0][0] < timestamp_ns - self.window_ns:
            self._buf.popleft()

    def features_at(
        self,
        timestamp_ns: int,
        ego_pose: Pose,
        *,
        plane: np.ndarray | None = None,
        obstacles: np.ndarray | None = None,
    ) -> np.ndarray:
        """The keyframe's camera BEV [C, H, W] from every image within the window
        (`obstacles`: see CameraBevProjector.accumulate)."""
        proj = self.projector
        sums = proj.new_sums()
        for t, name, pose, pixels in self._buf:
            if abs(t - timestamp_ns) <= self.window_ns:
                proj.accumulate(sums, pixels, name, relative_pose(ego_pose, pose), plane, obstacles)
        return proj.features(sums)


def stream_camera_features(
    images: Iterable[CameraImage],
    keyframes: Sequence[tuple[int, Pose]],
    pose_at: Callable[[int], Pose],
    projector: CameraBevProjector,
    *,
    planes: Sequence[np.ndarray | None] | None = None,
    obstacles: Callable[[int], np.ndarray | None] | None = None,
) -> Iterator[tuple[int, int, Pose, np.ndarray]]:
    """Streaming: decoded images in time order (SceneLogReader.iter_images) -> (keyframe index,
    timestamp_ns, ego pose, camera BEV [C, H, W]) per keyframe, in time order. `pose_at` gives
    the ego pose at an image's time; `planes[i]` the road plane of keyframe i (None: z = 0);
    `obstacles(i)` the obstacle heights of keyframe i [H, W] (or None), asked for when
    keyframe i's features are computed, so it may come from a stream running alongside (the
    LiDAR BEV of the same keyframe: `model_input`)."""
    if planes is not None and len(planes) != len(keyframes):
        raise ValueError(f"{len(planes)} planes for {len(keyframes)} keyframes")
    window = ImageWindow(projector)
    order = sorted(range(len(keyframes)), key=lambda i: keyframes[i][0])
    pending = deque((i, *keyframes[i]) for i in order)

    def emit(i: int, kt: int, kpose: Pose) -> tuple[int, int, Pose, np.ndarray]:
        plane = None if planes is None else planes[i]
        occ = None if obstacles is None else obstacles(i)
        return i, kt, kpose, window.features_at(kt, kpose, plane=plane, obstacles=occ)

    for img in images:
        t = int(img.timestamp_ns)
        while pending and t > pending[0][1] + window.window_ns:
            yield emit(*pending.popleft())
            window.evict_before(pending[0][1] if pending else t)
        if pending and t >= pending[0][1] - window.window_ns:
            window.push(img, pose_at(t))
    for item in pending:
        yield emit(*item)
