"""The fusion canvas: every keyframe's instance masks warped into one map-frame raster, then
thresholded and split into the scene's instances.

The canvas is a BevGrid laid over the map frame (rows along -x, columns along -y: the grid's own
convention, so the vectorizer's metre <-> pixel arithmetic applies unchanged), allocated lazily
in square tiles: memory grows with the area the drive covers, not with the log's duration.
"""

from __future__ import annotations

import cv2
import numpy as np

from autolabel.elements import Pose
from autolabel.fusion.boundary import boundary_seam, extend_labels, grown_boxes
from autolabel.fusion.cells import sub_grid, window_affine
from autolabel.fusion.config import FusionConfig
from autolabel.fusion.instances import FusedInstance, FusedInstances
from autolabel.fusion.tracks import InstanceTracks
from autolabel.grid import BOUNDARY, DIVIDER, NUM_CLASSES, BevGrid

# Channels of a canvas tile.
_PROB = slice(0, NUM_CLASSES)  # summed per-class probability
_HITS = slice(NUM_CLASSES, 2 * NUM_CLASSES)  # keyframes where the class prob > 0.5
_COVER = 2 * NUM_CLASSES  # keyframes whose patch covered the cell
_WEIGHT = 2 * NUM_CLASSES + 1  # summed weights of those keyframes (= _COVER without range_scale_m)
_SEAM = 2 * NUM_CLASSES + 2  # weighted votes for a seam between two boundary regions
_NUM_CH = 2 * NUM_CLASSES + 3


class MapCanvas:
    """Accumulates per-keyframe class probabilities in the map frame (and the tracks of
    FusionConfig.tracked_classes); `fuse` gives the scene's instances."""

    def __init__(self, origin_xy_m: np.ndarray, cfg: FusionConfig | None = None) -> None:
        self.cfg = cfg or FusionConfig()
        res, t = self.cfg.resolution_m, self.cfg.tile_px
        half = np.ceil(self.cfg.extent_m / (res * t)) * res * t
        ox, oy = (np.round(np.asarray(origin_xy_m, float)[:2] / res) * res).tolist()
        self.grid = BevGrid(ox - half, ox + half, oy - half, oy + half, res)
        self._tiles: dict[tuple[int, int], np.ndarray] = {}
        self._weights: dict[BevGrid, np.ndarray] = {}
        self._tracks = InstanceTracks(self.cfg, self.grid)

    @property
    def num_tiles(self) -> int:
        return len(self._tiles)

    def _weight(self, grid: BevGrid) -> np.ndarray:
        """Each ego cell's vote weight (FusionConfig.range_scale_m), cached per grid."""
        cached = self._weights.get(grid)
        if cached is None:
            h, w = grid.shape
            if self.cfg.range_scale_m <= 0:
                cached = np.ones((h, w), np.float32)
            else:
                rows, cols = np.mgrid[0:h, 0:w]
                uv = np.stack([cols.ravel() + 0.5, rows.ravel() + 0.5], axis=1).astype(float)
                d = np.hypot(*grid.to_m(uv).T).reshape(h, w)
                cached = (1.0 / (1.0 + (d / self.cfg.range_scale_m) ** 2)).astype(np.float32)
            self._weights[grid] = cached
        return cached

    def _touched_tiles(self, ego_pose: Pose, grid: BevGrid) -> list[tuple[int, int]]:
        corners = np.array(
            [
                [grid.x_min_m, grid.y_min_m],
                [grid.x_min_m, grid.y_max_m],
                [grid.x_max_m, grid.y_min_m],
                [grid.x_max_m, grid.y_max_m],
            ]
        )
        uv = self.grid.to_px(ego_pose.apply(corners))
        if (
            (uv < 0).any()
            or (uv[:, 0] >= self.grid.cols).any()
            or (uv[:, 1] >= self.grid.rows).any()
        ):
            raise ValueError(f"keyframe at {ego_pose.translation[:2]} is outside the fusion canvas")
        t = self.cfg.tile_px
        j0, i0 = np.floor(uv.min(axis=0) / t).astype(int)
        j1, i1 = np.floor(uv.max(axis=0) / t).astype(int)
        return [(i, j) for i in range(i0, i1 + 1) for j in range(j0, j1 + 1)]

    def add_frame(
        self,
        masks: np.ndarray,
        class_ids: np.ndarray,
        scores: np.ndarray,
        ego_pose: Pose,
        grid: BevGrid,
    ) -> None:
        """Add one keyframe's instances: masks bool [K, H, W] on the ego `grid`, their class
        ids [K] and scores [K] (a cell's class probability is the best score covering it)."""
        masks = np.asarray(masks, bool)
        h, w = grid.shape
        k_inst = len(class_ids)
        if masks.shape != (k_inst, h, w) or len(scores) != k_inst:
            raise ValueError(
                f"masks {masks.shape}, class_ids ({k_inst},) and scores ({len(scores)},) "
                f"must be [K, {h}, {w}], [K] and [K]"
            )
        if k_inst and not np.all(
            (np.asarray(class_ids) >= 0) & (np.asarray(class_ids) < NUM_CLASSES)
        ):
            raise ValueError(f"class_ids must lie in [0, {NUM_CLASSES}), got {class_ids}")
        raw = masks
        if self.cfg.divider_widen_px > 0:
            kernel = np.ones((2 * self.cfg.divider_widen_px + 1,) * 2, np.uint8)
            masks = np.array(
                [
                    cv2.dilate(m.view(np.uint8), kernel).view(bool) if c == DIVIDER else m
                    for m, c in zip(masks, class_ids, strict=True)
                ]
            ).reshape(k_inst, h, w)
        class_prob = np.zeros((NUM_CLASSES, h, w), np.float32)
        for m, c, sc in zip(masks, class_ids, scores, strict=True):
            np.maximum(
                class_prob[c], np.where(m, np.float32(sc), np.float32(0.0)), out=class_prob[c]
            )
        weight = self._weight(grid)
        seam = (
            boundary_seam(masks, class_ids, self.cfg.boundary_seam_max_overlap)
            if self.cfg.boundary_seam_share > 0
            else np.zeros((h, w), np.float32)
        )
        src = np.concatenate(
            [
                class_prob * weight,
                (class_prob > 0.5).astype(np.float32),
                np.ones((1, h, w), np.float32),
                weight[None],
                (seam * weight)[None],
            ]
        ).astype(np.float32)
        t = self.cfg.tile_px
        for key in self._touched_tiles(ego_pose, grid):
            m = window_affine(self.grid, key[0] * t, key[1] * t, ego_pose, grid)
            tile = self._tiles.get(key)
            # warpAffine handles at most 4 channels at a time; nearest for counts keeps them whole
            warped = np.stack(
                [
                    cv2.warpAffine(
                        src[c],
                        m,
                        (t, t),
                        flags=(
                            cv2.INTER_LINEAR
                            if c < NUM_CLASSES or c in (_WEIGHT, _SEAM)
                            else cv2.INTER_NEAREST
                        )
                        | cv2.WARP_INVERSE_MAP,
                        borderMode=cv2.BORDER_CONSTANT,
                        borderValue=0.0,
                    )
                    for c in range(_NUM_CH)
                ]
            )
            if not warped[_COVER].any():
                continue
            if tile is None:
                self._tiles[key] = warped
            else:
                tile += warped
        self._tracks.add_frame(raw, masks, class_ids, scores, weight, ego_pose, grid)

    def fuse(self, *, margin_px: int = 4) -> FusedInstances:
        """Threshold the averaged canvas and split it into instances per class."""
        cfg = self.cfg
        if not self._tiles:
            res = cfg.resolution_m
            return FusedInstances(
                BevGrid(0.0, res, 0.0, res, res),
                (),
                np.ones((1, 1), bool),
                np.zeros((NUM_CLASSES, 1, 1), np.uint16),
            )
        t = cfg.tile_px
        keys = np.array(list(self._tiles))
        i0, j0 = keys.min(axis=0)
        i1, j1 = keys.max(axis=0) + 1
        canvas = np.zeros((_NUM_CH, (i1 - i0) * t, (j1 - j0) * t), np.float32)
        for (i, j), tile in self._tiles.items():
            canvas[:, (i - i0) * t : (i - i0 + 1) * t, (j - j0) * t : (j - j0 + 1) * t] = tile
        crop = sub_grid(self.grid, i0 * t, i1 * t, j0 * t, j1 * t)
        cover = canvas[_COVER]
        covered = cover >= cfg.min_coverage
        weight = canvas[_WEIGHT]
        h, w = cover.shape
        out: list[FusedInstance] = []
        kernel = np.ones((3, 3), np.uint8)
        for c in range(NUM_CLASSES):
            mean = np.where(covered, canvas[c] / np.maximum(weight, 1e-6), 0.0)
            on = mean >= cfg.threshold
            if c == BOUNDARY and cfg.boundary_seam_share > 0:
                on &= ~(covered & (canvas[_SEAM] >= cfg.boundary_seam_share * weight))
            if c in cfg.tracked_classes:
                split, claimed = self._tracks.split(
                    c, mean, on, weight, crop, (i0 * t, j0 * t), margin_px
                )
                out += split
                # what no track claimed stays only as a region of its own, not as the
                # slivers along a claimed one
                near = cv2.dilate(claimed.view(np.uint8), kernel) > 0
                on &= ~claimed
            else:
                near = None
            n, labels, stats, _ = cv2.connectedComponentsWithStats(
                on.view(np.uint8), connectivity=8
            )
            if c == BOUNDARY and cfg.boundary_fill_px > 0 and n > 1:
                labels = extend_labels(labels, covered, cfg.boundary_fill_px)
                stats = grown_boxes(labels, stats)
            for k in range(1, n):
                x, y, bw, bh, area = stats[k]
                if area < cfg.min_area_px:
                    continue
                r0, r1 = max(y - margin_px, 0), min(y + bh + margin_px, h)
                c0, c1 = max(x - margin_px, 0), min(x + bw + margin_px, w)
                m = labels[r0:r1, c0:c1] == k
                if near is not None and (m & near[r0:r1, c0:c1]).any():
                    continue
                out.append(
                    FusedInstance(
                        class_id=c,
                        score=float(mean[r0:r1, c0:c1][m & covered[r0:r1, c0:c1]].mean()),
                        frames_seen=int(canvas[NUM_CLASSES + c, r0:r1, c0:c1][m].max()),
                        grid=sub_grid(crop, r0, r1, c0, c1),
                        mask=m,
                    )
                )
        hits = np.minimum(canvas[_HITS], np.iinfo(np.uint16).max).astype(np.uint16)
        return FusedInstances(crop, tuple(out), ~covered, hits)
