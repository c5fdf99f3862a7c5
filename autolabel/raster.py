"""Ground-truth instance masks from an ego-frame vector map: the paper's Algorithm 1.

PolyMap (Sec. 3.1.1, Algorithm 1) rasterizes every element as a polygon-like mask:
- divider: its polyline drawn as a thin line, one instance per line;
- ped_crossing: outline drawn, interior filled, one instance per crossing;
- boundary: ALL boundary polylines drawn into one binary canvas; the connected domains of the
  canvas NOT covered by them (split by the lines and the image border) are found; the domain
  holding the ego vehicle (the road) is dropped; every other domain is one boundary instance
  (the off-road region beyond the curb, or a median island).
The "polyline" variant draws boundaries as thin lines instead (the paper's ablation: curb AP
8.0 with polyline masks vs 47.5 with polygon masks, REFERENCE.md 1.6).

Choices the paper leaves open, and ours:
- Thickness. cv2 draws a polyline of thickness t > 1 as 2*floor(t/2)+1 px across (2 gives 3
  px), so thicknesses are odd. Dividers (and polyline-mode boundaries) default to 1 px made
  4-connected (a pixel added at each diagonal step): as thin as the grid allows (paint is
  ~0.15 m, a pixel 0.3 m), centred on the line, and one 4-connected blob that Potrace traces as
  one thin closed loop (Algorithm 2's RemoveLoop expects that; an 8-connected diagonal holds
  together only at pixel corners, where Potrace's turn policy decides whether it splits).
  Use 3 px for a fatter target. Boundary separators default
  to 1 px: a domain's edge then sits half a pixel (0.15 m) from the curb line.
- Connectivity. Domains are 4-connected by default and separators are drawn as 8-connected
  lines; with connectivity 8 the separators are made 4-connected (a pixel added at every
  diagonal-only step; cv2's LINE_4 is ignored with sub-pixel `shift`). Either pairing
  guarantees a digital line separates the domains on its two sides (an 8-curve separates
  4-regions and vice versa); the other pairings leak through diagonal steps.
- Border contact. A line that ends on the patch border is extended two pixels beyond it, so the
  rounding of its last pixel cannot leave a gap through which the two sides would merge.
- Ego on a line pixel. The ego domain is then the domain nearest to the ego cell; among equally
  near domains, the largest (the road is normally the largest region around the ego).
- Slivers. Domains smaller than `min_domain_px` (default 5 px = 0.45 m^2) are dropped: digital
  lines leave such pockets at acute junctions; they carry no curb and no model can predict them.
- Orphan curbs. A boundary line that borders no kept domain (e.g. a curb touching the border
  once, ending inside the patch: it splits nothing) would vanish from the GT. With
  `keep_orphan_boundaries` (default) it becomes a thin line instance instead, as in the
  polyline variant, so every curb in the patch has a mask. The same holds for the PART of a
  curb that borders no kept domain (Lanelet2: a kerb that leaves an island and ends in the open
  road; docs/ORACLE.md failure 1): its line pixels farther than 3 px from every kept domain,
  in pieces of at least `min_orphan_px`, become line instances. The domains themselves are
  Algorithm 1's, unchanged; these pieces only add masks for curb pixels no domain outlines.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import cv2
import numpy as np

from autolabel.elements import VectorMap
from autolabel.grid import BOUNDARY, DIVIDER, NUM_CLASSES, PED_CROSSING, BevGrid

_SHIFT = 4  # cv2 sub-pixel bits: vertices are placed to 1/16 px
_BORDER_EPS_M = 1e-6


class BoundaryMode(enum.Enum):
    """How boundary elements become masks."""

    POLYGON = "polygon"  # Algorithm 1: domains between the boundary lines
    POLYLINE = "polyline"  # ablation: thin lines, like dividers


@dataclass(frozen=True, eq=False)
class InstanceMasks:
    """Instance masks of one BEV patch.

    masks [K, H, W] bool; class_ids [K] int64; source_index [K] int64: the index in the vector
    map's `elements` of the element the instance comes from. A boundary domain (bounded by
    possibly several lines) points to the boundary line with the most pixels along its edge,
    -1 when no line touches it.
    """

    masks: np.ndarray
    class_ids: np.ndarray
    source_index: np.ndarray

    def __post_init__(self) -> None:
        k = len(self.class_ids)
        if self.masks.ndim != 3 or len(self.masks) != k or len(self.source_index) != k:
            raise ValueError(
                f"masks {self.masks.shape}, class_ids {self.class_ids.shape} and "
                f"source_index {self.source_index.shape} disagree"
            )

    def __len__(self) -> int:
        return len(self.class_ids)

    def of_class(self, class_id: int) -> np.ndarray:
        """The masks of one class, [K_c, H, W]."""
        return self.masks[self.class_ids == class_id]


def semantic_masks(instances: InstanceMasks, num_classes: int = NUM_CLASSES) -> np.ndarray:
    """Union of each class's instance masks: [C, H, W] bool (for mask IoU)."""
    h, w = instances.masks.shape[1:]
    out = np.zeros((num_classes, h, w), dtype=bool)
    for c in range(num_classes):
        sel = instances.masks[instances.class_ids == c]
        if len(sel):
            out[c] = sel.any(axis=0)
    return out


def _extend_at_border(points_m: np.ndarray, grid: BevGrid) -> np.ndarray:
    """Push endpoints lying on the patch border 2 px outward, so the drawn line reaches the edge."""

    def outward(end: np.ndarray) -> np.ndarray:
        nx = float(end[0] >= grid.x_max_m - _BORDER_EPS_M) - float(
            end[0] <= grid.x_min_m + _BORDER_EPS_M
        )
        ny = float(end[1] >= grid.y_max_m - _BORDER_EPS_M) - float(
            end[1] <= grid.y_min_m + _BORDER_EPS_M
        )
        return np.array([[nx, ny]]) * 2 * grid.resolution_m

    head, tail = outward(points_m[0]), outward(points_m[-1])
    parts = [points_m]
    if head.any():
        parts.insert(0, points_m[:1] + head)
    if tail.any():
        parts.append(points_m[-1:] + tail)
    return np.concatenate(parts)


def _four_connected(mask: np.ndarray) -> np.ndarray:
    """Add a pixel at every diagonal-only step of a line mask [H, W], making it 4-connected."""
    out = mask.copy()
    while True:
        tl, br, tr, bl = out[:-1, :-1], out[1:, 1:], out[:-1, 1:], out[1:, :-1]
        step_down = tl & br & ~tr & ~bl  # "\" diagonal: fill the top-right corner
        step_up = tr & bl & ~tl & ~br  # "/" diagonal: fill the top-left corner
        if not (step_down.any() or step_up.any()):
            return out
        out[:-1, 1:] |= step_down
        out[:-1, :-1] |= step_up


def _line_mask(
    points_m: np.ndarray, grid: BevGrid, thickness_px: int, *, four_connected: bool
) -> np.ndarray:
    canvas = np.zeros(grid.shape, dtype=np.uint8)
    pts = grid.to_cv2_px(_extend_at_border(points_m, grid), shift=_SHIFT)
    cv2.polylines(
        canvas, [pts], False, 1, thickness=thickness_px, lineType=cv2.LINE_8, shift=_SHIFT
    )
    mask = canvas.astype(bool)
    return _four_connected(mask) if four_connected and thickness_px == 1 else mask


def _polygon_mask(points_m: np.ndarray, grid: BevGrid) -> np.ndarray:
    # Algorithm 1: draw the outline, then fill the interior (the outline keeps thin crossings).
    # Vertices on the patch edge (a crossing clipped by it) lie half a pixel outside the edge
    # pixels' centres; they are pulled onto those centres so that the outline along the edge
    # is drawn on every side alike (rounding put the top and left edges on the image and the
    # bottom and right ones just off it, which lost a sliver crossing along those edges).
    canvas = np.zeros(grid.shape, dtype=np.uint8)
    h, w = grid.shape
    pts = grid.to_cv2_px(points_m, shift=_SHIFT)
    pts = np.clip(pts, 0, np.array([w - 1, h - 1]) << _SHIFT).astype(np.int32)
    cv2.fillPoly(canvas, [pts], 1, lineType=cv2.LINE_8, shift=_SHIFT)
    cv2.polylines(canvas, [pts], True, 1, thickness=1, lineType=cv2.LINE_8, shift=_SHIFT)
    return canvas.astype(bool)


def _free_pieces(line: np.ndarray, near_kept: np.ndarray, min_px: int) -> list[np.ndarray]:
    """The pieces of a curb's line mask [H, W] that border no kept domain (outside
    `near_kept`, the domains grown by a rim): 4-connected components of at least `min_px` px."""
    free = line & ~near_kept
    if np.count_nonzero(free) < min_px:
        return []
    num, labels, stats, _ = cv2.connectedComponentsWithStats(free.astype(np.uint8), connectivity=4)
    return [labels == k for k in range(1, num) if stats[k, cv2.CC_STAT_AREA] >= min_px]


def _ego_domain(labels: np.ndarray, sizes: np.ndarray, ego_rc: tuple[int, int]) -> int:
    """Label of the domain holding the ego cell; if it is a line pixel, the nearest domain."""
    r0, c0 = ego_rc
    if labels[r0, c0] > 0:
        return int(labels[r0, c0])
    rows, cols = np.nonzero(labels)
    if len(rows) == 0:
        return 0
    d2 = (rows - r0) ** 2 + (cols - c0) ** 2
    tied = np.unique(labels[rows[d2 == d2.min()], cols[d2 == d2.min()]])
    return int(tied[np.argmax(sizes[tied])])


def _boundary_domains(
    lines: list[np.ndarray],
    grid: BevGrid,
    *,
    connectivity: int,
    min_domain_px: int,
) -> tuple[list[np.ndarray], list[int], np.ndarray]:
    """Algorithm 1's boundary branch. lines: per-line masks [H, W].

    Returns (domain masks, source line index per domain or -1, kept-domain union [H, W]).
    """
    covered = np.zeros(grid.shape, dtype=bool)
    for m in lines:
        covered |= m
    num, labels = cv2.connectedComponents((~covered).astype(np.uint8), connectivity=connectivity)
    sizes = np.bincount(labels.ravel(), minlength=num)
    sizes[0] = 0  # label 0 = line pixels
    ego = _ego_domain(labels, sizes, grid.ego_px())
    kernel = np.ones((3, 3), np.uint8)
    domains, sources = [], []
    kept = np.zeros(grid.shape, dtype=bool)
    for lab in range(1, num):
        if lab == ego or sizes[lab] < min_domain_px:
            continue
        dom = labels == lab
        ring = cv2.dilate(dom.astype(np.uint8), kernel).astype(bool) & covered
        touch = [int((ring & m).sum()) for m in lines]
        domains.append(dom)
        sources.append(int(np.argmax(touch)) if touch and max(touch) > 0 else -1)
        kept |= dom
    return domains, sources, kept


def rasterize_instances(
    vector_map: VectorMap,
    grid: BevGrid,
    *,
    boundary_mode: BoundaryMode = BoundaryMode.POLYGON,
    line_thickness_px: int = 1,
    separator_thickness_px: int = 1,
    connectivity: int = 4,
    min_domain_px: int = 5,
    keep_orphan_boundaries: bool = True,
    min_orphan_px: int = 5,
) -> InstanceMasks:
    """Algorithm 1: an ego-frame VectorMap (as `clip_to_patch` returns) -> InstanceMasks.

    Instances are ordered dividers, crossings, boundaries (each in element order; boundary
    domains in raster scan order of their first pixel, then orphan lines).
    """
    if vector_map.frame != "ego":
        raise ValueError(
            f"rasterize_instances needs an ego-frame map, got frame {vector_map.frame!r}"
        )
    if connectivity not in (4, 8):
        raise ValueError(f"connectivity must be 4 or 8, got {connectivity}")
    for name, value in (("line", line_thickness_px), ("separator", separator_thickness_px)):
        if value < 1 or value % 2 == 0:
            raise ValueError(f"{name}_thickness_px must be odd and >= 1 (cv2 widths), got {value}")
    if not isinstance(boundary_mode, BoundaryMode):
        raise TypeError(f"boundary_mode must be a BoundaryMode, got {boundary_mode!r}")
    masks: list[np.ndarray] = []
    classes: list[int] = []
    sources: list[int] = []

    def add(mask: np.ndarray, cls: int, src: int) -> None:
        if mask.any():
            masks.append(mask)
            classes.append(cls)
            sources.append(src)

    elements = vector_map.elements
    for i, el in enumerate(elements):
        if el.class_id == DIVIDER:
            add(_line_mask(el.points, grid, line_thickness_px, four_connected=True), DIVIDER, i)
    for i, el in enumerate(elements):
        if el.class_id == PED_CROSSING:
            add(_polygon_mask(el.points, grid), PED_CROSSING, i)
    boundary_idx = [i for i, el in enumerate(elements) if el.class_id == BOUNDARY]
    if boundary_mode is BoundaryMode.POLYLINE:
        for i in boundary_idx:
            add(
                _line_mask(elements[i].points, grid, line_thickness_px, four_connected=True),
                BOUNDARY,
                i,
            )
    elif boundary_idx:
        # 8-connected domains need 4-connected separators; 4-connected ones need 8-connected
        seps = [
            _line_mask(
                elements[i].points, grid, separator_thickness_px, four_connected=connectivity == 8
            )
            for i in boundary_idx
        ]
        domains, dom_src, kept = _boundary_domains(
            seps, grid, connectivity=connectivity, min_domain_px=min_domain_px
        )
        for dom, src in zip(domains, dom_src, strict=True):
            add(dom, BOUNDARY, boundary_idx[src] if src >= 0 else -1)
        if keep_orphan_boundaries:
            near_kept = cv2.dilate(kept.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
            # 3 px: where two curb lines overlap (a pinched median) the ego-side one is 2 px
            # from the far domain, its 4-connected line mask up to 3 px; yet they bound it. A
            # curb in open road is farther from every domain (all but its last 3 px)
            near_kept_3px = cv2.dilate(kept.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(
                bool
            )
            for i, sep in zip(boundary_idx, seps, strict=True):
                line = _line_mask(elements[i].points, grid, line_thickness_px, four_connected=True)
                if not (sep & near_kept).any():
                    add(line, BOUNDARY, i)
                else:
                    for piece in _free_pieces(line, near_kept_3px, min_orphan_px):
                        add(piece, BOUNDARY, i)
    h, w = grid.shape
    return InstanceMasks(
        masks=np.stack(masks) if masks else np.zeros((0, h, w), dtype=bool),
        class_ids=np.array(classes, dtype=np.int64),
        source_index=np.array(sources, dtype=np.int64),
    )
