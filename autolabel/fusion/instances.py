"""The fused scene's instances, each a mask on a crop of the canvas around it."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from autolabel.elements import MapElement
from autolabel.fusion.cells import densify, offset_px, sub_grid
from autolabel.grid import BevGrid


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
        offs = [(*offset_px(self.grid, self.instances[k].grid), self.instances[k]) for k in indices]
        r0 = max(min(r for r, _, _ in offs) - margin_px, 0)
        c0 = max(min(c for _, c, _ in offs) - margin_px, 0)
        r1 = min(max(r + i.grid.rows for r, _, i in offs) + margin_px, self.grid.rows)
        c1 = min(max(c + i.grid.cols for _, c, i in offs) + margin_px, self.grid.cols)
        masks = np.zeros((len(indices), r1 - r0, c1 - c0), bool)
        for k, (r, c, inst) in enumerate(offs):
            masks[k, r - r0 : r - r0 + inst.grid.rows, c - c0 : c - c0 + inst.grid.cols] = inst.mask
        return masks, sub_grid(self.grid, r0, r1, c0, c1)

    def frames_seen(self, element: MapElement) -> int:
        """The most keyframes that saw the element's class anywhere along it (within a cell)."""
        hits = cv2.dilate(self.hits[element.class_id], np.ones((3, 3), np.uint8))
        rows, cols, inside = self.grid.cell_of(
            densify(element.closed_points(), self.grid.resolution_m / 2)
        )
        return int(hits[rows[inside], cols[inside]].max()) if inside.any() else 0

    def full_mask(self, k: int) -> np.ndarray:
        """Instance k's mask on the whole canvas grid (for tests and visualisation)."""
        inst = self.instances[k]
        out = np.zeros(self.grid.shape, bool)
        r0, c0 = offset_px(self.grid, inst.grid)
        out[r0 : r0 + inst.grid.rows, c0 : c0 + inst.grid.cols] = inst.mask
        return out
