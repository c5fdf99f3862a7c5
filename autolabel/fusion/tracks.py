"""Per-instance fusion of the tracked classes (`FusionConfig.tracked_classes`, none by
default): each keyframe's instances of a tracked class are matched one to one to the tracks
they overlap, and after fusion the class canvas's cells are split among the tracks that hold
their evidence, so that elements of one class lying on or beside one another (crossings at a
junction's corners, twin dividers) come out apart instead of as one blob.

Off by default, and kept, on these figures (fused mAP at {0.5, 1.0, 1.5} m,
`bench/scene_accuracy.py LOGS [--oracle] --tracked none|divider,ped_crossing --per-log`, on
`make demo`'s drive (procedural:1000, seed 0, 20 s), the urban tuning drive (urban:5000, seed
700) and the AV2 drive 3bffdcff simulated with seed 900):

| fused mAP | demo | urban tuning | AV2 3bffdcff |
|---|---|---|---|
| shipped model (01f82d0c7bba), per class | 0.882 | 0.763 | 0.531 |
| shipped model, dividers and crossings tracked | 0.706 | 0.762 | 0.444 |
| oracle (GT masks), per class | 0.999 | 0.992 | 0.702 |
| oracle, dividers and crossings tracked | 0.999 | 0.992 | 0.973 |

The model's instances of one element change from keyframe to keyframe and the tracks keep the
pieces that the class canvas averages into one: its crossings on the demo drive fall from AP
0.976 to 0.302, its AV2 dividers from 0.237 to 0.112 (polymap_v14 lost with them as well on
the AV2 and Lanelet2 drives: docs/experiments/2026-12-20-fusion-per-instance-range-votes.md). On GT masks the tracks lift the per-class canvas's ceiling
where elements of a class overlap (the AV2 crossings 0.375 -> 1.000, its twin dividers 0.799
-> 0.985). They are the fusion's way past that ceiling once a model's instances are steadier;
the same command measures a new model with them.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from autolabel.elements import Pose
from autolabel.fusion.cells import sub_grid, window_affine, window_overlap
from autolabel.fusion.config import FusionConfig
from autolabel.fusion.instances import FusedInstance
from autolabel.grid import DIVIDER, BevGrid


class Track:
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
        common = window_overlap((r0, c0, out.shape), (self.r0, self.c0, self.support.shape))
        if common is not None:
            out[common[0]] = self.support[common[1]]
        return out

    def add(self, r0: int, c0: int, prob: np.ndarray, foot: np.ndarray) -> None:
        """One keyframe's instance, on the canvas window whose corner is (r0, c0)."""
        self._accumulate(r0, c0, prob, foot)
        self.frames += 1

    def absorb(self, other: Track) -> None:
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


class InstanceTracks:
    """The tracks of the tracked classes on one canvas grid, built keyframe by keyframe."""

    def __init__(self, cfg: FusionConfig, canvas: BevGrid) -> None:
        self.cfg, self.grid = cfg, canvas
        self._tracks: list[Track] = []
        # (ident a, ident b), a < b -> keyframes in which both tracks took an instance
        self._together: dict[tuple[int, int], int] = {}
        self._last_ident = -1

    def add_frame(
        self,
        raw: np.ndarray,
        masks: np.ndarray,
        class_ids: np.ndarray,
        scores: np.ndarray,
        weight: np.ndarray,
        ego_pose: Pose,
        grid: BevGrid,
    ) -> None:
        """One keyframe's instances (`raw` as predicted, `masks` as the canvas takes them, with
        the dividers widened) on the ego `grid`, each cell's vote weighted by `weight`."""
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
        for idx in groups_of(len(raw), same):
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
            window_affine(self.grid, r0, c0, ego_pose, grid),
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
        target: dict[int, Track] = {}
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
                tr = Track(self._new_ident(), class_id)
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

    def _join(self, keep: Track, gone: Track) -> None:
        """Track `gone` is part of `keep`: its evidence and its keyframe pairings move over."""
        keep.absorb(gone)
        for (a, b), n in list(self._together.items()):
            if gone.ident in (a, b):
                del self._together[(a, b)]
                other = b if a == gone.ident else a
                if other != keep.ident:
                    key = (min(other, keep.ident), max(other, keep.ident))
                    self._together[key] = self._together.get(key, 0) + n

    def split(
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
                    grid=sub_grid(crop, r0, r1, c0, c1),
                    mask=mask,
                )
            )
        return out, claimed

    def _territory(
        self,
        tracks: list[Track],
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
            common = window_overlap(
                (a0, b0, own.shape), (t.r0 - base[0], t.c0 - base[1], t.prob.shape)
            )
            if common is not None:
                own[common[0]] += t.prob[common[1]]
        own /= np.maximum(weight[a0:a1, b0:b1], 1e-6)
        return a0, b0, on[a0:a1, b0:b1] & (own >= self.cfg.split_share * mean[a0:a1, b0:b1])

    def _groups(
        self,
        tracks: list[Track],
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
            common = window_overlap((ti[0], ti[1], ti[2].shape), (tj[0], tj[1], tj[2].shape))
            if common is None or not (ti[2][common[0]] & tj[2][common[1]]).any():
                return False
            a, b = tracks[i].ident, tracks[j].ident
            together = self._together.get((min(a, b), max(a, b)), 0)
            return together < self.cfg.together_share * min(tracks[i].frames, tracks[j].frames)

        return groups_of(len(tracks), one)


def groups_of(n: int, joined: Callable[[int, int], bool]) -> list[list[int]]:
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
