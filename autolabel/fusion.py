"""Multi-frame fusion: per-keyframe instance masks -> one map-frame canvas -> scene instances.

Offline labeling sees every stretch of road from many keyframes. Rather than associating
vectors across frames (brittle for polylines that each frame sees only in part), we stay in
PolyMap's raster representation: each keyframe's per-class instance probabilities are warped
into a map-frame canvas and averaged over the keyframes whose patch covered the cell. The fused
canvas is thresholded, split into connected instances and vectorized with the same per-class
rules as a single frame. Each real element then comes out once, at full length.

Elements of a class that overlap or lie side by side (crossings at a junction's corners,
twin dividers) melt into one blob there; `FusionConfig.tracked_classes` also follows those
classes' instances as tracks: each keyframe's instances are matched one to one to the tracks
they overlap, and the class canvas's cells are split among the tracks that hold their
evidence (off by default: it helps on GT masks, not yet on the model's). Keyframe votes are
weighted by the cell's distance from the ego (the model sees best close by).

The canvas is a BevGrid laid over the map frame (rows along -x, columns along -y: the grid's own
convention, so the vectorizer's metre <-> pixel arithmetic applies unchanged), allocated lazily
in square tiles: memory grows with the area the drive covers, not with the log's duration.
Cells near the edge of the covered area are not evidence of a curb: off-road regions are carried
a few cells past it and their outlines there dropped, as the single-frame rule replicates and
drops the image edges. Two off-road regions meeting along a curb are kept apart by the seam
their keyframes' instances leave between them (averaging alone would fill it in).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
import shapely
from shapely.geometry import LineString

from autolabel.elements import MapElement, Pose
from autolabel.grid import BOUNDARY, DIVIDER, NUM_CLASSES, BevGrid

# Channels of a canvas tile.
_PROB = slice(0, NUM_CLASSES)  # summed per-class probability
_HITS = slice(NUM_CLASSES, 2 * NUM_CLASSES)  # keyframes where the class prob > 0.5
_COVER = 2 * NUM_CLASSES  # keyframes whose patch covered the cell
_WEIGHT = 2 * NUM_CLASSES + 1  # summed weights of those keyframes (= _COVER without range_scale_m)
_SEAM = 2 * NUM_CLASSES + 2  # weighted votes for a seam between two boundary regions
_NUM_CH = 2 * NUM_CLASSES + 3


@dataclass(frozen=True)
class FusionConfig:
    resolution_m: float = 0.3
    tile_px: int = 256
    threshold: float = 0.4  # fused probability that makes a cell part of an instance
    min_coverage: int = 1  # keyframes that must have covered a cell before it counts
    min_area_px: int = 6  # drop fused specks smaller than this
    extent_m: float = 20_000.0  # half-size of the (lazily allocated) canvas around the start
    # Dividers are 1-px lines: bilinear warping of a line between keyframes that disagree by a
    # fraction of a pixel spreads it below the threshold and breaks it into fragments. Widening
    # it by this many pixels first keeps it whole; the centerline rule finds its middle again.
    divider_widen_px: int = 1
    # Dividers that cross or fork (inside a junction) melt into one fused mask: with this > 0
    # its skeleton is split where it branches, each branch at least this long a divider of its
    # own (VectorizeOptions.divider_min_branch_m). Off by default: on GT masks it recovers
    # Karlsruhe's junction lines, but it splits the AV2 twin lines and costs the model's
    # dividers on the tuning drives (docs/PIPELINE.md, "Dividers that cross").
    divider_branch_m: float = 0.0
    # The edge of the covered area is not a curb, but a curb can lie within a cell or two of
    # it (the far side of the road at the edge of every patch). Each off-road region is
    # carried this many cells past the covered edge (each cell joins its nearest covered
    # cell's region) before it is traced, so its outline leaves the covered area across the
    # edge instead of turning along it: the single-frame tracer's edge replication, on the
    # scene canvas.
    boundary_fill_px: int = 4
    # a fused curb point this many cells or fewer from an uncovered cell is dropped
    uncovered_margin_px: int = 1
    # Two off-road regions often meet along a curb (a sidewalk and a parking strip, a median's
    # two sides): each keyframe's instances keep them apart by a one-cell seam, which the
    # averaged class canvas fills in, so the curb between them vanishes. A keyframe votes for
    # a seam on its cells that lie in none of its boundary instances but within a cell of two
    # distinct ones; canvas cells whose mean seam vote reaches this are cut out of the boundary
    # regions (0: off).
    boundary_seam_share: float = 0.15
    # two instances sharing more than this share of the smaller's cells are one region seen
    # twice (the model's duplicates): the cells along their common edge are no seam
    boundary_seam_max_overlap: float = 0.05
    # Weight of a keyframe's vote on a cell by the cell's distance d from the ego:
    # 1 / (1 + (d / range_scale_m)^2), so the frames that saw a stretch from close by outvote
    # those that saw it at the edge of their patch (0: every covering keyframe counts the same).
    # The default and the threshold's were chosen on simulated drives of four generator styles
    # (range scale 5-40 m x threshold 0.3-0.5, docs/PIPELINE.md), never on the AV2 drives.
    range_scale_m: float = 10.0
    # Classes fused per instance (tracks) as well as per class: crossings overlap at a
    # junction's corners and twin dividers run 0.4-0.8 m apart, and one per-class canvas melts
    # each group into one blob (the oracle's fused crossing AP on the AV2 drives: 0.48; 1.00
    # tracked). A keyframe's instance joins the track of its class that it overlaps most
    # (|A & B| over the smaller, both dilated by match_dilate_px) if that is >= match_overlap,
    # else it starts a track; after fusion a track lying mostly (nms_overlap of its cells) on
    # higher-scored ones is dropped: a duplicate, where the matching failed. Twin dividers
    # overlap less (two widened 1-px lines 0.4-0.8 m apart share about half their cells).
    # Off by default: the model's instances change from keyframe to keyframe, and the tracks
    # keep the pieces that the class canvas averages into one (docs/PIPELINE.md, "Fusion per
    # instance"); on GT masks they gain. (DIVIDER, PED_CROSSING) turns them on.
    tracked_classes: tuple[int, ...] = ()
    match_overlap: float = 0.3
    # dividers: a keyframe's piece of a long line may share only a short stretch with the
    # track seen so far (one-to-one matching keeps twin lines apart)
    divider_match_overlap: float = 0.1
    # a divider instance that also lies on another divider track (this share of the smaller)
    # that no other instance of its keyframe took joins the two: one line seen in pieces
    divider_merge_overlap: float = 0.8
    match_dilate_px: int = 1
    nms_overlap: float = 0.8
    # The per-class canvas says where the class is; a track takes the cells where its own
    # evidence is at least this share of the class's (duplicates of one element in a keyframe
    # split the evidence between tracks, the class canvas keeps the best of them).
    split_share: float = 0.5
    # Tracks whose cells touch are one element unless both took an instance of the same
    # keyframe in at least this share of the shorter-lived one's keyframes.
    together_share: float = 0.5
    # A keyframe's instances of a tracked class lying on one another by this share of the
    # smaller are one element (the model's pieces and duplicates of it).
    same_overlap: float = 0.5

    def __post_init__(self) -> None:
        if not 0 < self.threshold < 1:
            raise ValueError(f"threshold must be in (0, 1), got {self.threshold}")
        if not self.divider_branch_m >= 0:
            raise ValueError(f"divider_branch_m must be >= 0, got {self.divider_branch_m}")
        for name in ("boundary_fill_px", "uncovered_margin_px"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.boundary_seam_share < 1:
            raise ValueError(
                f"boundary_seam_share must be in [0, 1), got {self.boundary_seam_share}"
            )
        if self.min_coverage < 1:
            raise ValueError(f"min_coverage must be >= 1, got {self.min_coverage}")
        if not self.range_scale_m >= 0:
            raise ValueError(f"range_scale_m must be >= 0, got {self.range_scale_m}")
        if not all(0 <= c < NUM_CLASSES for c in self.tracked_classes):
            raise ValueError(f"tracked_classes must be class ids, got {self.tracked_classes}")
        if not 0 <= self.boundary_seam_max_overlap < 1:
            raise ValueError(
                f"boundary_seam_max_overlap must be in [0, 1), got {self.boundary_seam_max_overlap}"
            )
        for name in (
            "match_overlap",
            "divider_match_overlap",
            "divider_merge_overlap",
            "nms_overlap",
            "split_share",
            "together_share",
            "same_overlap",
        ):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)}")


@dataclass(frozen=True, eq=False)
class FusedInstance:
    """One scene instance: its mask on `grid`, a crop of the canvas with a margin around it."""

    class_id: int
    score: float  # mean fused probability over the instance
    frames_seen: int  # most keyframes that voted for any one of its cells
    grid: BevGrid
    mask: np.ndarray  # bool [h, w] on grid


@dataclass(frozen=True, eq=False)
class FusedInstances:
    """The scene's instances and the canvas they lie on (`uncovered`: bool [H, W] on `grid`,
    cells no keyframe, or fewer than min_coverage, covered)."""

    grid: BevGrid
    instances: tuple[FusedInstance, ...]
    uncovered: np.ndarray
    hits: np.ndarray  # uint16 [NUM_CLASSES, H, W]: keyframes whose class prob exceeded 0.5

    def __len__(self) -> int:
        return len(self.instances)

    def stacked(self, indices: list[int], *, margin_px: int = 4) -> tuple[np.ndarray, BevGrid]:
        """Instances `indices` as masks bool [K, h, w] on one crop of the canvas around them
        (the vectorizer needs all boundary regions of an area together: junction splits and
        de-duplication look across instances)."""
        if not indices:
            raise ValueError("stacked needs at least one instance")
        offs = [
            (*_offset_px(self.grid, self.instances[k].grid), self.instances[k]) for k in indices
        ]
        r0 = max(min(r for r, _, _ in offs) - margin_px, 0)
        c0 = max(min(c for _, c, _ in offs) - margin_px, 0)
        r1 = min(max(r + i.grid.rows for r, _, i in offs) + margin_px, self.grid.rows)
        c1 = min(max(c + i.grid.cols for _, c, i in offs) + margin_px, self.grid.cols)
        masks = np.zeros((len(indices), r1 - r0, c1 - c0), bool)
        for k, (r, c, inst) in enumerate(offs):
            masks[k, r - r0 : r - r0 + inst.grid.rows, c - c0 : c - c0 + inst.grid.cols] = inst.mask
        return masks, _sub_grid(self.grid, r0, r1, c0, c1)

    def frames_seen(self, element: MapElement) -> int:
        """The most keyframes that saw the element's class anywhere along it (within a cell)."""
        hits = cv2.dilate(self.hits[element.class_id], np.ones((3, 3), np.uint8))
        rows, cols, inside = self.grid.cell_of(
            _densify(element.closed_points(), self.grid.resolution_m / 2)
        )
        return int(hits[rows[inside], cols[inside]].max()) if inside.any() else 0

    def full_mask(self, k: int) -> np.ndarray:
        """Instance k's mask on the whole canvas grid (for tests and visualisation)."""
        inst = self.instances[k]
        out = np.zeros(self.grid.shape, bool)
        r0, c0 = _offset_px(self.grid, inst.grid)
        out[r0 : r0 + inst.grid.rows, c0 : c0 + inst.grid.cols] = inst.mask
        return out


def _offset_px(outer: BevGrid, inner: BevGrid) -> tuple[int, int]:
    uv = outer.to_px(np.array([[inner.x_max_m, inner.y_max_m]]))[0]
    return int(round(uv[1])), int(round(uv[0]))


def _sub_grid(grid: BevGrid, r0: int, r1: int, c0: int, c1: int) -> BevGrid:
    """The grid of rows [r0, r1) and columns [c0, c1) of `grid`."""
    res = grid.resolution_m
    return BevGrid(
        x_min_m=grid.x_max_m - r1 * res,
        x_max_m=grid.x_max_m - r0 * res,
        y_min_m=grid.y_max_m - c1 * res,
        y_max_m=grid.y_max_m - c0 * res,
        resolution_m=res,
    )


def _window_overlap(
    a: tuple[int, int, tuple[int, ...]], b: tuple[int, int, tuple[int, ...]]
) -> tuple[tuple[slice, slice], tuple[slice, slice]] | None:
    """Two arrays placed on one canvas, each as (row, col of its corner, shape): the slices
    of each that cover their common cells, or None when they share none."""
    r0, r1 = max(a[0], b[0]), min(a[0] + a[2][0], b[0] + b[2][0])
    c0, c1 = max(a[1], b[1]), min(a[1] + a[2][1], b[1] + b[2][1])
    if r0 >= r1 or c0 >= c1:
        return None
    return (
        (slice(r0 - a[0], r1 - a[0]), slice(c0 - a[1], c1 - a[1])),
        (slice(r0 - b[0], r1 - b[0]), slice(c0 - b[1], c1 - b[1])),
    )


class _Track:
    """One fused instance being built: summed weighted probability and the keyframes whose
    instance covered each cell, on a canvas window that grows as the track does."""

    def __init__(self, ident: int, class_id: int) -> None:
        self.ident, self.class_id, self.r0, self.c0 = ident, class_id, 0, 0
        self.prob = np.zeros((0, 0), np.float32)
        self.support = np.zeros((0, 0), np.uint16)
        self.frames = 0

    @property
    def r1(self) -> int:
        return self.r0 + self.prob.shape[0]

    @property
    def c1(self) -> int:
        return self.c0 + self.prob.shape[1]

    def intersects(self, r0: int, c0: int, r1: int, c1: int) -> bool:
        return r0 < self.r1 and self.r0 < r1 and c0 < self.c1 and self.c0 < c1

    def support_in(self, r0: int, c0: int, r1: int, c1: int) -> np.ndarray:
        """The support on canvas window [r0, r1) x [c0, c1) (zero outside the track)."""
        out = np.zeros((r1 - r0, c1 - c0), np.uint16)
        common = _window_overlap((r0, c0, out.shape), (self.r0, self.c0, self.support.shape))
        if common is not None:
            out[common[0]] = self.support[common[1]]
        return out

    def add(self, r0: int, c0: int, prob: np.ndarray, foot: np.ndarray) -> None:
        """One keyframe's instance, on the canvas window whose corner is (r0, c0)."""
        self._accumulate(r0, c0, prob, foot)
        self.frames += 1

    def absorb(self, other: _Track) -> None:
        """Take over another track's evidence (two pieces of one element)."""
        if other.prob.size:
            self._accumulate(other.r0, other.c0, other.prob, other.support)
        self.frames = max(self.frames, other.frames)

    def _accumulate(self, r0: int, c0: int, prob: np.ndarray, support: np.ndarray) -> None:
        r1, c1 = r0 + prob.shape[0], c0 + prob.shape[1]
        if self.prob.size == 0:
            self.r0, self.c0 = r0, c0
            self.prob = np.zeros(prob.shape, np.float32)
            self.support = np.zeros(prob.shape, np.uint16)
        elif not (self.r0 <= r0 and self.c0 <= c0 and r1 <= self.r1 and c1 <= self.c1):
            n0, m0 = min(r0, self.r0), min(c0, self.c0)
            n1, m1 = max(r1, self.r1), max(c1, self.c1)
            grown_p = np.zeros((n1 - n0, m1 - m0), np.float32)
            grown_s = np.zeros((n1 - n0, m1 - m0), np.uint16)
            sl = np.s_[self.r0 - n0 : self.r1 - n0, self.c0 - m0 : self.c1 - m0]
            grown_p[sl], grown_s[sl] = self.prob, self.support
            self.r0, self.c0, self.prob, self.support = n0, m0, grown_p, grown_s
        sl = np.s_[r0 - self.r0 : r1 - self.r0, c0 - self.c0 : c1 - self.c0]
        self.prob[sl] += prob
        self.support[sl] += support


class MapCanvas:
    """Accumulates per-keyframe class probabilities in the map frame."""

    def __init__(self, origin_xy_m: np.ndarray, cfg: FusionConfig | None = None) -> None:
        self.cfg = cfg or FusionConfig()
        res, t = self.cfg.resolution_m, self.cfg.tile_px
        half = np.ceil(self.cfg.extent_m / (res * t)) * res * t
        ox, oy = (np.round(np.asarray(origin_xy_m, float)[:2] / res) * res).tolist()
        self.grid = BevGrid(ox - half, ox + half, oy - half, oy + half, res)
        self._tiles: dict[tuple[int, int], np.ndarray] = {}
        self._weights: dict[BevGrid, np.ndarray] = {}
        self._tracks: list[_Track] = []
        # (ident a, ident b), a < b -> keyframes in which both tracks took an instance
        self._together: dict[tuple[int, int], int] = {}
        self._last_ident = -1

    @property
    def num_tiles(self) -> int:
        return len(self._tiles)

    def _window_affine(self, r0: int, c0: int, ego_pose: Pose, grid: BevGrid) -> np.ndarray:
        """2x3 matrix taking the pixel centres of a canvas window whose corner is canvas pixel
        (r0, c0) to source (ego raster) pixel centres, cv2-style."""
        dst = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]], dtype=np.float64)
        canvas_uv = dst + 0.5 + np.array([c0, r0])
        ego = ego_pose.inverse_apply_2d(self.grid.to_m(canvas_uv))
        src = grid.to_px(ego) - 0.5
        return cv2.getAffineTransform(dst.astype(np.float32), src.astype(np.float32))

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
            _boundary_seam(masks, class_ids, self.cfg.boundary_seam_max_overlap)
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
            m = self._window_affine(key[0] * t, key[1] * t, ego_pose, grid)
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
        for c in self.cfg.tracked_classes:
            own = [
                k
                for k, (m, ci) in enumerate(zip(raw, class_ids, strict=True))
                if ci == c and m.any()
            ]
            warped = [
                self._warp_instance(mask, prob, weight, ego_pose, grid)
                for mask, prob in self._one_per_element(
                    [raw[k] for k in own], [masks[k] for k in own], [float(scores[k]) for k in own]
                )
            ]
            self._assign(c, [w for w in warped if w is not None])

    def _one_per_element(
        self, raw: list[np.ndarray], masks: list[np.ndarray], scores: list[float]
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """One keyframe's instances of a class, those that lie mostly on one another (a share
        >= same_overlap of the smaller, on the unwidened masks) united: the model's pieces
        and duplicates of one element. Distinct elements that touch overlap less (crossings
        at a corner ~0.1, twin lines 0). Returns (mask, probability raster) per element."""
        areas = [int(m.sum()) for m in raw]

        def same(i: int, j: int) -> bool:
            inter = int(np.count_nonzero(raw[i] & raw[j]))
            return inter > 0 and inter >= self.cfg.same_overlap * min(areas[i], areas[j])

        out = []
        for idx in _groups_of(len(raw), same):
            mask = np.logical_or.reduce([masks[k] for k in idx])
            prob = np.max([masks[k] * np.float32(scores[k]) for k in idx], axis=0)
            out.append((mask, prob.astype(np.float32)))
        return out

    def _warp_instance(
        self, mask: np.ndarray, prob: np.ndarray, weight: np.ndarray, ego_pose: Pose, grid: BevGrid
    ) -> tuple[int, int, np.ndarray, np.ndarray] | None:
        """One instance (mask, probability raster) on the canvas: (r0, c0) of its window, its
        weighted probability and its footprint (bool) there; None when nothing of it lands on
        a canvas cell."""
        rows, cols = np.nonzero(mask)
        corners_uv = np.array(
            [[c, r] for c in (cols.min(), cols.max() + 1) for r in (rows.min(), rows.max() + 1)],
            float,
        )
        uv = self.grid.to_px(ego_pose.apply(grid.to_m(corners_uv)))
        pad = 2 + self.cfg.match_dilate_px
        c0, r0 = np.floor(uv.min(axis=0)).astype(int) - pad
        c1, r1 = np.ceil(uv.max(axis=0)).astype(int) + pad
        src = np.dstack([prob * weight, mask.astype(np.float32)]).astype(np.float32)
        warped = cv2.warpAffine(
            src,
            self._window_affine(r0, c0, ego_pose, grid),
            (c1 - c0, r1 - r0),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0.0,
        )
        foot = warped[..., 1] > 0.5
        return (r0, c0, warped[..., 0], foot) if foot.any() else None

    def _assign(self, class_id: int, warped: list[tuple[int, int, np.ndarray, np.ndarray]]) -> None:
        """One keyframe's instances of a class -> tracks, one to one: pairs by descending
        overlap (|A & B| over the smaller, both dilated), at least match_overlap; the rest
        start tracks of their own."""
        kernel = np.ones((2 * self.cfg.match_dilate_px + 1,) * 2, np.uint8)
        need = self.cfg.divider_match_overlap if class_id == DIVIDER else self.cfg.match_overlap
        pairs = []
        for i, (r0, c0, _, foot) in enumerate(warped):
            r1, c1 = r0 + foot.shape[0], c0 + foot.shape[1]
            foot_d = cv2.dilate(foot.view(np.uint8), kernel) > 0
            for j, tr in enumerate(self._tracks):
                if tr.class_id != class_id or not tr.intersects(r0, c0, r1, c1):
                    continue
                seen = tr.support_in(r0, c0, r1, c1) > 0
                if not seen.any():
                    continue
                seen_d = cv2.dilate(seen.view(np.uint8), kernel) > 0
                overlap = (foot_d & seen_d).sum() / min(foot_d.sum(), seen_d.sum())
                if overlap >= need:
                    pairs.append((overlap, i, j))
        taken_i: set[int] = set()
        taken_j: set[int] = set()
        target: dict[int, _Track] = {}
        for _, i, j in sorted(pairs, key=lambda p: -p[0]):
            if i not in taken_i and j not in taken_j:
                taken_i.add(i)
                taken_j.add(j)
                target[i] = self._tracks[j]
        if class_id == DIVIDER:
            # a line seen in pieces, now whole: the pieces' tracks that no other instance of
            # this keyframe took and that lie almost wholly on it are that line
            merged = set()
            for overlap, i, j in pairs:
                if i in target and j not in taken_j and overlap >= self.cfg.divider_merge_overlap:
                    self._join(target[i], self._tracks[j])
                    taken_j.add(j)
                    merged.add(j)
            self._tracks = [tr for j, tr in enumerate(self._tracks) if j not in merged]
        seen_now = []
        for i, (r0, c0, prob, foot) in enumerate(warped):
            tr = target.get(i)
            if tr is None:
                tr = _Track(self._new_ident(), class_id)
                self._tracks.append(tr)
            tr.add(r0, c0, prob, foot)
            seen_now.append(tr.ident)
        for a_i, a in enumerate(seen_now):
            for b in seen_now[a_i + 1 :]:
                if a != b:
                    key = (min(a, b), max(a, b))
                    self._together[key] = self._together.get(key, 0) + 1

    def _new_ident(self) -> int:
        self._last_ident += 1
        return self._last_ident

    def _join(self, keep: _Track, gone: _Track) -> None:
        """Track `gone` is part of `keep`: its evidence and its keyframe pairings move over."""
        keep.absorb(gone)
        for (a, b), n in list(self._together.items()):
            if gone.ident in (a, b):
                del self._together[(a, b)]
                other = b if a == gone.ident else a
                if other != keep.ident:
                    key = (min(other, keep.ident), max(other, keep.ident))
                    self._together[key] = self._together.get(key, 0) + n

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
        crop = _sub_grid(self.grid, i0 * t, i1 * t, j0 * t, j1 * t)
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
                split, claimed = self._split_by_tracks(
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
                labels = _extend_labels(labels, covered, cfg.boundary_fill_px)
                stats = _grown_boxes(labels, stats)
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
                        grid=_sub_grid(crop, r0, r1, c0, c1),
                        mask=m,
                    )
                )
        hits = np.minimum(canvas[_HITS], np.iinfo(np.uint16).max).astype(np.uint16)
        return FusedInstances(crop, tuple(out), ~covered, hits)

    def _split_by_tracks(
        self,
        class_id: int,
        mean: np.ndarray,
        on: np.ndarray,
        weight: np.ndarray,
        crop: BevGrid,
        base: tuple[int, int],
        margin_px: int,
    ) -> tuple[list[FusedInstance], np.ndarray]:
        """The class's fused cells (`on`: mean >= threshold) split among its tracks: a track
        takes the cells where its own mean holds at least split_share of the class mean (so
        a cell can belong to two overlapping instances); by descending score, a track whose
        cells lie mostly (nms_overlap) on those already taken is a duplicate and dropped.
        Scores are the class mean over the instance, as for an untracked class. Returns the
        instances and the cells they took."""
        cfg = self.cfg
        h, w = on.shape
        tracks = [t for t in self._tracks if t.class_id == class_id]
        singles = []
        for t in tracks:
            got = self._territory([t], mean, on, weight, base)
            singles.append(got if got is not None and got[2].any() else None)
        candidates = []
        for idx in self._groups(tracks, singles):
            group = [tracks[k] for k in idx]
            got = (
                singles[idx[0]] if len(idx) == 1 else self._territory(group, mean, on, weight, base)
            )
            if got is None or got[2].sum() < cfg.min_area_px:
                continue
            a0, b0, m = got
            score = float(mean[a0 : a0 + m.shape[0], b0 : b0 + m.shape[1]][m].mean())
            candidates.append((score, max(t.frames for t in group), a0, b0, m))
        candidates.sort(key=lambda x: -x[0])
        claimed = np.zeros((h, w), bool)
        out = []
        for score, frames, a0, b0, m in candidates:
            taken = claimed[a0 : a0 + m.shape[0], b0 : b0 + m.shape[1]]
            if (m & taken).sum() > cfg.nms_overlap * m.sum():
                continue
            taken |= m
            rows, cols = np.nonzero(m)
            r0, r1 = max(a0 + rows.min() - margin_px, 0), min(a0 + rows.max() + 1 + margin_px, h)
            c0, c1 = max(b0 + cols.min() - margin_px, 0), min(b0 + cols.max() + 1 + margin_px, w)
            mask = np.zeros((r1 - r0, c1 - c0), bool)
            mask[a0 + rows - r0, b0 + cols - c0] = True
            out.append(
                FusedInstance(
                    class_id=class_id,
                    score=score,
                    frames_seen=frames,
                    grid=_sub_grid(crop, r0, r1, c0, c1),
                    mask=mask,
                )
            )
        return out, claimed

    def _territory(
        self,
        tracks: list[_Track],
        mean: np.ndarray,
        on: np.ndarray,
        weight: np.ndarray,
        base: tuple[int, int],
    ) -> tuple[int, int, np.ndarray] | None:
        """The cells of the stitched canvas that `tracks` together take: (a0, b0, mask) with
        the mask's corner at stitched cell (a0, b0); None when they lie outside it."""
        h, w = on.shape
        a0 = max(min(t.r0 for t in tracks) - base[0], 0)
        a1 = min(max(t.r1 for t in tracks) - base[0], h)
        b0 = max(min(t.c0 for t in tracks) - base[1], 0)
        b1 = min(max(t.c1 for t in tracks) - base[1], w)
        if a0 >= a1 or b0 >= b1:
            return None
        own = np.zeros((a1 - a0, b1 - b0), np.float32)
        for t in tracks:
            common = _window_overlap(
                (a0, b0, own.shape), (t.r0 - base[0], t.c0 - base[1], t.prob.shape)
            )
            if common is not None:
                own[common[0]] += t.prob[common[1]]
        own /= np.maximum(weight[a0:a1, b0:b1], 1e-6)
        return a0, b0, on[a0:a1, b0:b1] & (own >= self.cfg.split_share * mean[a0:a1, b0:b1])

    def _groups(
        self,
        tracks: list[_Track],
        terr: list[tuple[int, int, np.ndarray] | None],
    ) -> list[list[int]]:
        """A class's tracks (their territories `terr`) grouped into elements, as indices:
        two tracks whose cells touch are one element seen by different keyframes unless the
        keyframes saw them apart, as two instances at once, in at least together_share of the
        frames of the shorter-lived one (twin lines, crossings overlapping at a corner)."""
        kernel = np.ones((3, 3), np.uint8)
        grown = [
            None if t is None else (t[0], t[1], cv2.dilate(t[2].view(np.uint8), kernel) > 0)
            for t in terr
        ]

        def one(i: int, j: int) -> bool:
            ti, tj = grown[i], grown[j]
            if ti is None or tj is None:
                return False
            common = _window_overlap((ti[0], ti[1], ti[2].shape), (tj[0], tj[1], tj[2].shape))
            if common is None or not (ti[2][common[0]] & tj[2][common[1]]).any():
                return False
            a, b = tracks[i].ident, tracks[j].ident
            together = self._together.get((min(a, b), max(a, b)), 0)
            return together < self.cfg.together_share * min(tracks[i].frames, tracks[j].frames)

        return _groups_of(len(tracks), one)


def _groups_of(n: int, joined: Callable[[int, int], bool]) -> list[list[int]]:
    """0..n-1 split into the groups that `joined(i, j)` (i < j) links, transitively."""
    parent = list(range(n))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            if root(i) != root(j) and joined(i, j):
                parent[root(j)] = root(i)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(root(i), []).append(i)
    return list(groups.values())


def _boundary_seam(masks: np.ndarray, class_ids: np.ndarray, max_overlap: float) -> np.ndarray:
    """float32 [H, W]: 1 on the cells of a keyframe that lie in none of its boundary instances
    but within a cell of two distinct ones (sharing at most `max_overlap` of the smaller's
    cells): the one-cell line between two off-road regions that meet along a curb. The model's
    duplicates of one region lie on one another, and the cells along their common edge are no
    seam."""
    kernel = np.ones((3, 3), np.uint8)
    own = [m for m, c in zip(masks, class_ids, strict=True) if c == BOUNDARY and m.any()]
    seam = np.zeros(masks.shape[1:], bool)
    if len(own) < 2:
        return seam.astype(np.float32)
    inside = np.logical_or.reduce(own)
    grown = [cv2.dilate(m.view(np.uint8), kernel).view(bool) for m in own]
    sizes = [int(m.sum()) for m in own]
    boxes = [cv2.boundingRect(g.view(np.uint8)) for g in grown]  # x, y, w, h
    for i in range(len(own)):
        for j in range(i + 1, len(own)):
            (xi, yi, wi, hi), (xj, yj, wj, hj) = boxes[i], boxes[j]
            x0, y0 = max(xi, xj), max(yi, yj)
            x1, y1 = min(xi + wi, xj + wj), min(yi + hi, yj + hj)
            if x0 >= x1 or y0 >= y1:
                continue
            win = (slice(y0, y1), slice(x0, x1))
            meet = grown[i][win] & grown[j][win]
            if not meet.any():
                continue
            if (own[i][win] & own[j][win]).sum() <= max_overlap * min(sizes[i], sizes[j]):
                seam[win] |= meet
    return (seam & ~inside).astype(np.float32)


def _extend_labels(labels: np.ndarray, covered: np.ndarray, band_px: int) -> np.ndarray:
    """`labels` (int32 [H, W]) with each uncovered cell within `band_px` of a covered one
    given its nearest covered cell's label: regions carried past the covered edge, never
    joined there."""
    if covered.all() or not covered.any():
        return labels
    dist, nearest = cv2.distanceTransformWithLabels(
        (~covered).view(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    lut = np.zeros(int(nearest.max()) + 1, labels.dtype)
    lut[nearest[covered]] = labels[covered]
    band = ~covered & (dist <= band_px)
    out = labels.copy()
    out[band] = lut[nearest[band]]
    return out


def _grown_boxes(labels: np.ndarray, stats: np.ndarray) -> np.ndarray:
    """cv2's component stats (x, y, w, h, area per label) with each box grown to hold the
    label's cells in `labels`; areas as they were."""
    rows, cols = np.nonzero(labels)
    lab = labels[rows, cols]
    n = len(stats)
    lo_r, lo_c = np.full(n, labels.shape[0]), np.full(n, labels.shape[1])
    hi_r, hi_c = np.full(n, -1), np.full(n, -1)
    np.minimum.at(lo_r, lab, rows)
    np.minimum.at(lo_c, lab, cols)
    np.maximum.at(hi_r, lab, rows)
    np.maximum.at(hi_c, lab, cols)
    out = stats.copy()
    out[1:, 0], out[1:, 1] = lo_c[1:], lo_r[1:]
    out[1:, 2], out[1:, 3] = hi_c[1:] - lo_c[1:] + 1, hi_r[1:] - lo_r[1:] + 1
    return out


def _densify(points_m: np.ndarray, step_m: float) -> np.ndarray:
    """Insert points along each segment so that none is longer than `step_m`."""
    out = [points_m[:1]]
    for a, b in zip(points_m[:-1], points_m[1:], strict=True):
        n = max(1, int(np.ceil(np.hypot(*(b - a)) / step_m)))
        out.append(a + (b - a) * (np.arange(1, n + 1)[:, None] / n))
    return np.concatenate(out)


def drop_uncovered_runs(
    element: MapElement,
    uncovered: np.ndarray,
    grid: BevGrid,
    *,
    margin_px: int = FusionConfig.uncovered_margin_px,
    min_length_m: float = 1.0,
    simplify_m: float = 0.05,
) -> list[MapElement]:
    """Cut a fused boundary polyline where it runs along cells no keyframe covered.

    The fused counterpart of RemoveImageEdges: the edge of the covered area is not a curb.
    The polyline is densified to half a cell first (a long straight curb has no vertices in
    the middle to keep), cut, and each kept run simplified back within `simplify_m`.
    """
    if element.class_id != BOUNDARY:
        return [element]
    near = cv2.dilate(uncovered.astype(np.uint8), np.ones((2 * margin_px + 1,) * 2, np.uint8)) > 0
    dense = _densify(element.points, grid.resolution_m / 2)
    rows, cols, inside = grid.cell_of(dense)
    bad = ~inside
    bad[inside] = near[rows[inside], cols[inside]]
    closed = len(dense) > 2 and np.allclose(dense[0], dense[-1])
    if closed and bad.any():
        # a closed outline (an island): start the scan on a dropped point, so that no kept run
        # is split in two where the ring happens to begin
        first = int(np.argmax(bad))
        dense = np.concatenate([dense[first:-1], dense[: first + 1]])
        bad = np.concatenate([bad[first:-1], bad[: first + 1]])
    out = []
    start = None
    for k in range(len(bad) + 1):
        if k < len(bad) and not bad[k]:
            start = k if start is None else start
            continue
        if start is not None and k - start >= 2:
            line = shapely.simplify(LineString(dense[start:k]), simplify_m)
            piece = element.with_points(np.asarray(line.coords))
            if piece.length_m() >= min_length_m:
                out.append(piece)
        start = None
    return out
