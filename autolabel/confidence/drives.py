"""Labeled drives -> calibration rows: features (features.py) and whether each element is right.

A `LabeledDrive` is one scene log with GT labeled as `autolabel label` does, with raw scores
(autolabel/commands/calibrate.py: `labeled_drive`, cached); `drive_rows` scores every element:
a per-frame element against its keyframe's GT, a fused element on each keyframe's patch that
it reaches (protocol 2: one row per piece, with its element's features), with the vertex order
canonical as in the project's own AP figures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autolabel.confidence.features import (
    FRAME_FEATURES,
    FUSED_FEATURES,
    frame_features,
    fused_features,
)
from autolabel.elements import MapElement, Pose, VectorMap
from autolabel.grid import NUM_CLASSES, BevGrid


@dataclass(frozen=True)
class Rows:
    """One level's rows: features [N, F], class ids [N], right [N], raw scores [N], and the
    GT elements of each class the drive's samples hold (what coverage divides by)."""

    x: np.ndarray
    class_ids: np.ndarray
    right: np.ndarray
    raw: np.ndarray
    num_gt: np.ndarray  # [NUM_CLASSES]
    # fused rows: the index of the fused element each piece belongs to (-1 for frame rows)
    element: np.ndarray


@dataclass(frozen=True)
class DriveRows:
    name: str
    frame: Rows
    fused: Rows


@dataclass(frozen=True, eq=False)
class LabeledDrive:
    """One log labeled with raw scores, with its GT: what the rows are computed from."""

    name: str
    frames: dict[str, list[MapElement]]
    gt_frames: dict[str, list[MapElement]]
    scene_map: VectorMap
    gt_map: VectorMap
    poses: dict[str, Pose]


def drive_rows(drive: LabeledDrive, grid: BevGrid | None = None) -> DriveRows:
    """The calibration rows of a labeled drive: features and rightness of every element."""
    from autolabel.metrics import match_flags, scene_patches

    grid = grid or BevGrid()
    poses, frames, scene_map = drive.poses, drive.frames, drive.scene_map
    # per frame
    right, _ = match_flags(frames, drive.gt_frames, threshold_m=1.0, canonical_order=True)
    tokens = sorted(frames)
    fx = [frame_features(frames[t], poses[t], grid, scene_map) for t in tokens]
    f_cls = [np.array([e.class_id for e in frames[t]], np.int64) for t in tokens]
    f_raw = [np.array([e.score for e in frames[t]]) for t in tokens]
    f_right = [right[t] for t in tokens]
    n_gt_frame = np.bincount(
        [e.class_id for els in drive.gt_frames.values() for e in els], minlength=NUM_CLASSES
    )
    frame = Rows(
        x=np.concatenate(fx) if fx else np.zeros((0, len(FRAME_FEATURES))),
        class_ids=np.concatenate(f_cls) if f_cls else np.zeros(0, np.int64),
        right=np.concatenate(f_right) if f_right else np.zeros(0, bool),
        raw=np.concatenate(f_raw) if f_raw else np.zeros(0),
        num_gt=n_gt_frame,
        element=np.full(sum(len(c) for c in f_cls), -1, np.int64),
    )
    # fused, on each keyframe's patch
    ex = fused_features(scene_map, frames, poses, grid)
    index = {e.element_id: k for k, e in enumerate(scene_map)}
    pred, gt = scene_patches(scene_map, drive.gt_map, poses, grid)
    p_right, _ = match_flags(pred, gt, threshold_m=1.0, canonical_order=True)
    elem = np.array(
        [_element_of(e.element_id, index) for t in sorted(pred) for e in pred[t]], np.int64
    )
    n_gt_fused = np.bincount(
        [e.class_id for els in gt.values() for e in els], minlength=NUM_CLASSES
    )
    fused = Rows(
        x=ex[elem] if len(elem) else np.zeros((0, len(FUSED_FEATURES))),
        class_ids=np.array([e.class_id for t in sorted(pred) for e in pred[t]], np.int64),
        right=np.concatenate([p_right[t] for t in sorted(pred)]) if pred else np.zeros(0, bool),
        raw=np.array([e.score for t in sorted(pred) for e in pred[t]]),
        num_gt=n_gt_fused,
        element=elem,
    )
    return DriveRows(drive.name, frame, fused)


def _element_of(piece_id: str | None, index: dict[str | None, int]) -> int:
    """The fused element a patch piece was cut from (clip_to_patch names pieces `<id>:<k>`)."""
    if piece_id in index:
        return index[piece_id]
    return index[(piece_id or "").rsplit(":", 1)[0]]
