"""The fusion's settings.

Where a default was chosen, its comment gives the figure and the heading that measured it:
in docs/PIPELINE.md, or in the docs/experiments/ write-up the heading's docs/experiments/README.md
entry names (curb tracking: 2026-12-20-curb-tracking.md; dividers that cross:
2026-12-20-curbs-between-off-road-regions.md; fusion per instance:
2026-12-20-fusion-per-instance-range-votes.md). "The tuning drives" are the four simulated drives listed there (one per
generator style, 244 keyframes) on which every fusion setting was chosen; "the Lanelet2
drives" its three Karlsruhe drives; "AV2" its simulations of the AV2 logs, which choose
nothing. Fused mAP is at Chamfer thresholds {0.5, 1.0, 1.5} m, as bench/scene_accuracy.py
prints it; the model figures are polymap_v14's unless said otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

from autolabel.grid import NUM_CLASSES


@dataclass(frozen=True)
class FusionConfig:
    # The canvas cell: the BEV grid's own 0.3 m (BevGrid), so a keyframe's cell lands on about
    # one canvas cell and the vectorizer's per-class rules apply to the fused masks unchanged.
    resolution_m: float = 0.3
    # The canvas is allocated in square tiles of this many cells (77 m) as the drive reaches
    # them: peak RSS 404 MiB for a 20 s drive, 460 MiB for 120 s ("Measured"). Not tuned.
    tile_px: int = 256
    # The weighted mean probability that makes a cell part of an instance: the tuning drives'
    # fused mAP 0.675 at 0.4, 0.661 at 0.3, 0.665 at 0.5, with range_scale_m 10 ("Fusion per
    # instance, and votes weighted by range").
    threshold: float = 0.4
    # Keyframes that must have covered a cell before it counts. A cell's probability is the
    # mean over the keyframes that covered it, not over those whose LiDAR observed it: the
    # off-road regions the model predicts are mostly unobserved ("Coverage, not observation,
    # normalises"). One keyframe is enough; higher values were not measured.
    min_coverage: int = 1
    # Fused specks smaller than this many cells (0.54 m^2) are dropped. Not tuned.
    min_area_px: int = 6
    # Half-size of the canvas around the drive's start: 20 km either way. Only the tiles a
    # keyframe touches are allocated, so the size costs nothing; a keyframe beyond it is an
    # error (MapCanvas.add_frame).
    extent_m: float = 20_000.0
    # Dividers are 1-px lines: bilinear warping of a line between keyframes that disagree by a
    # fraction of a pixel spreads it below the threshold and breaks it into fragments. Widened
    # by this many pixels first, the line stays whole and the centerline rule finds its middle
    # again: the oracle's fused divider AP on a procedural junction 0.80-0.87 unwidened, 0.98
    # widened ("Dividers are widened by 1 px before warping").
    divider_widen_px: int = 1
    # Dividers that cross or fork (inside a junction) melt into one fused mask: with this > 0
    # its skeleton is split where it branches, each branch at least this long a divider of its
    # own (VectorizeOptions.divider_min_branch_m). Off: at 3 m it recovers Karlsruhe's junction
    # lines on GT masks (the oracle's Lanelet2 divider AP 0.245 -> 0.681) but costs the model's
    # dividers on the tuning drives (0.300 -> 0.277) and the oracle's AV2 twin lines (0.863 ->
    # 0.804) ("Dividers that cross").
    divider_branch_m: float = 0.0
    # The edge of the covered area is not a curb, but a curb can lie within a cell or two of
    # it (the far side of the road at the edge of every patch). Each off-road region is
    # carried this many cells past the covered edge (each cell joins its nearest covered
    # cell's region) before it is traced, so its outline leaves the covered area across the
    # edge instead of turning along it: the single-frame tracer's edge replication, on the
    # scene canvas. 4 cells, with the seam below, took the oracle's Lanelet2 curbs from 0.382
    # to 0.854 and left the model's tuning curbs at 0.974 ("Curbs between two off-road
    # regions, and curbs at the covered edge").
    boundary_fill_px: int = 4
    # A fused curb point this many cells or fewer from an uncovered cell is dropped: the cut of
    # the covered edge (drop_uncovered_runs). At 0 instead of 1 (seam 0.25) the model's tuning
    # curbs fell from 0.974 to 0.966 (same section).
    uncovered_margin_px: int = 1
    # Two off-road regions often meet along a curb (a sidewalk and a parking strip, a median's
    # two sides): each keyframe's instances keep them apart by a one-cell seam, which the
    # averaged class canvas fills in, so the curb between them vanishes. A keyframe votes for
    # a seam on its cells that lie in none of its boundary instances but within a cell of two
    # distinct ones; canvas cells whose mean seam vote reaches this are cut out of the boundary
    # regions (0: off). At 0.15 the model's fused mAP is 0.675 on the tuning drives and 0.185
    # on the Lanelet2 drives (seam off: 0.675 / 0.165; 0.10: 0.666 / 0.215, the tuning curbs
    # 0.974 -> 0.945; 0.25: 0.675 / 0.188) (same section).
    boundary_seam_share: float = 0.15
    # Two instances sharing more than this share of the smaller's cells are one region seen
    # twice (the model's duplicates): the cells along their common edge are no seam. Without
    # this rule the model's AV2 curbs fell 0.828 -> 0.811 at seam 0.15: on 3bffdcff 1,501 of
    # its 2,024 seam cells came from pairs sharing more than half their cells (same section).
    boundary_seam_max_overlap: float = 0.05
    # Weight of a keyframe's vote on a cell by the cell's distance d from the ego:
    # 1 / (1 + (d / range_scale_m)^2), so the frames that saw a stretch from close by outvote
    # those that saw it at the edge of their patch (0: every covering keyframe counts the same).
    # At threshold 0.4 the tuning drives' fused mAP is 0.652 with equal votes, 0.675 at 10 m,
    # 0.662 at 20 m, 0.656 at 40 m (5 m and 7 m: 0.675 / 0.677, a plateau) ("Fusion per
    # instance, and votes weighted by range").
    range_scale_m: float = 10.0
    # Classes fused per instance (tracks, autolabel/fusion/tracks.py) as well as per class:
    # crossings overlap at a junction's corners and twin dividers run 0.4-0.8 m apart, and one
    # per-class canvas melts each group into one blob. None by default: with dividers and
    # crossings tracked the oracle's AV2 map rises 0.754 -> 0.965, but the model's instances
    # change from keyframe to keyframe and the tracks keep the pieces: AV2 0.574 -> 0.561, a
    # Lanelet2 drive 0.404 -> 0.347, the tuning drives 0.675 -> 0.684 ("Fusion per instance,
    # and votes weighted by range"; curbs tracked: "Tracking the curbs"). The shipped model
    # loses too: `make demo`'s drive 0.882 -> 0.706, AV2 3bffdcff 0.531 -> 0.444 (the table in
    # autolabel/fusion/tracks.py). (DIVIDER, PED_CROSSING) turns them on.
    tracked_classes: tuple[int, ...] = ()
    # The fields below act on tracked classes only; each was set once on GT and model masks
    # and is not tuned further ("Fusion per instance, and votes weighted by range").
    # A keyframe's instance joins the track of its class that it overlaps most (|A & B| over
    # the smaller, both dilated by match_dilate_px) if that is at least this, else it starts a
    # track.
    match_overlap: float = 0.3
    # Dividers: a keyframe's piece of a long line may share only a short stretch with the
    # track seen so far (one-to-one matching keeps twin lines apart; two widened 1-px lines
    # 0.4-0.8 m apart share about half their cells).
    divider_match_overlap: float = 0.1
    # A divider instance that also lies on another divider track (this share of the smaller)
    # that no other instance of its keyframe took joins the two: one line seen in pieces.
    divider_merge_overlap: float = 0.8
    match_dilate_px: int = 1
    # After fusion a track lying mostly (this share of its cells) on higher-scored ones is
    # dropped: a duplicate, where the matching failed. 0.5 instead changes nothing on the
    # tuning or Lanelet2 drives ("Tracking the curbs").
    nms_overlap: float = 0.8
    # The per-class canvas says where the class is; a track takes the cells where its own
    # evidence is at least this share of the class's (duplicates of one element in a keyframe
    # split the evidence between tracks, the class canvas keeps the best of them).
    split_share: float = 0.5
    # Tracks whose cells touch are one element unless both took an instance of the same
    # keyframe in at least this share of the shorter-lived one's keyframes.
    together_share: float = 0.5
    # A keyframe's instances of a tracked class lying on one another by this share of the
    # smaller are one element (the model's pieces and duplicates of it): the model's crossing
    # instances on the Lanelet2 drive overlap by a median 0.74 of the smaller, the GT's
    # overlapping crossings on 7fab2350 by 0.09.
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
