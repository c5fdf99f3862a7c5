"""Calibrated confidence: the probability that a label is right, and auto-accept.

An element is right when a GT element of its class lies within 1.0 m Chamfer of it under
MapTR's matching (per-frame elements in their keyframe; fused elements in each keyframe's patch,
protocol 2). `assign_confidence` is the pipeline's one call: it gives every per-frame and fused
element its calibrated probability as its score (the raw model score kept in
`attrs["raw_score"]`) and every fused element a review state (`auto_accepted` at or above its
class's threshold for the precision target, else `pending`). Features: features.py; the
calibrator and its fitting: calibrator.py; labeling drives into cached features: drives.py.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from autolabel.confidence.calibrator import Calibrator, calibrator_path, load_calibrator
from autolabel.confidence.features import FUSED_FEATURES, frame_features, fused_features
from autolabel.elements import MapElement, Pose, VectorMap
from autolabel.grid import CLASSES, BevGrid

if TYPE_CHECKING:
    from autolabel.model.checkpoint import LoadedModel

__all__ = ["Confident", "assign_confidence", "calibrator_for"]

AUTO_ACCEPTED, PENDING = "auto_accepted", "pending"
# The precision auto-accepted labels must reach on the calibration drives: 98 %, what a mapping
# team can take unreviewed (measured on unseen drives in docs/CONFIDENCE.md).
DEFAULT_PRECISION = 0.98


@dataclass(frozen=True, eq=False)
class Confident:
    """The labels with their confidence, and what summary.json says about it."""

    frames: dict[str, list[MapElement]]
    scene_map: VectorMap
    confidence: dict[str, Any]  # summary["confidence"]
    auto_accept: dict[str, Any]  # summary["auto_accept"]


def calibrator_for(model: LoadedModel | None) -> tuple[Calibrator | None, str]:
    """The calibrator beside the model's checkpoint, or None with the reason. A calibrator
    fitted for another model version is refused (ValueError)."""
    if model is None:
        return None, "oracle labels (no model)"
    path = getattr(model, "path", None)
    if path is None:
        return None, "the model was not loaded from a file"
    cal_path = calibrator_path(Path(path))
    if not cal_path.exists():
        return None, f"no calibrator beside {Path(path).name} ({cal_path.name})"
    return load_calibrator(cal_path, model_version=model.version), str(cal_path)


def _scored(
    els: Sequence[MapElement],
    conf: np.ndarray,
    states: Sequence[str] | None,
    extra: Sequence[dict[str, str]] | None = None,
) -> list[MapElement]:
    out = []
    for k, e in enumerate(els):
        attrs = {**e.attrs, "raw_score": repr(float(e.score))}
        if states is not None:
            attrs["review_state"] = states[k]
        if extra is not None:
            attrs.update(extra[k])
        out.append(replace(e, score=float(conf[k]), attrs=attrs))
    return out


def _keyframe_attrs(x: np.ndarray) -> list[dict[str, str]]:
    """What a reviewer reads of a fused element's features (the review queue's reasons): the
    keyframes whose patch it crosses and the share of them that hold it."""
    agree = x[:, FUSED_FEATURES.index("agreement")]
    covering = np.rint(np.expm1(x[:, FUSED_FEATURES.index("log_covering")])).astype(int)
    return [
        {"keyframes_covering": str(int(n)), "keyframe_agreement": f"{a:.3f}"}
        for a, n in zip(agree, covering, strict=True)
    ]


def _predict(cal: Calibrator, level: str, els: Sequence[MapElement], x: np.ndarray) -> np.ndarray:
    """Calibrated confidence per element; a class the calibrator has no model for keeps its
    raw score."""
    conf = np.array([e.score for e in els], np.float64)
    cls = np.array([e.class_id for e in els], np.int64)
    for c in range(len(CLASSES)):
        m = cls == c
        if m.any():
            p = cal.predict(level, c, x[m])
            if p is not None:
                conf[m] = p
    return conf


def assign_confidence(
    frames: Mapping[str, Sequence[MapElement]],
    scene_map: VectorMap,
    poses: Mapping[str, Pose],
    grid: BevGrid,
    *,
    calibrator: Calibrator | None,
    source: str,
    precision_target: float | None = DEFAULT_PRECISION,
) -> Confident:
    """Calibrated confidence for every per-frame element (`frames`: ego frame by token, with
    `poses`) and fused element (`scene_map`, map frame), from their raw scores and what
    features.py reads. Without a calibrator the raw scores stay (and summary says so) and
    nothing is auto-accepted; `precision_target` None turns auto-accept off."""
    fused = list(scene_map)
    x = fused_features(scene_map, frames, poses, grid)
    if calibrator is None:
        f_conf = np.array([e.score for e in fused], np.float64)
        frames_out = {
            t: _scored(els, np.array([e.score for e in els]), None) for t, els in frames.items()
        }
        thresholds: dict[str, float | None] = dict.fromkeys(CLASSES)
    else:
        frames_out = {}
        for t, els in frames.items():
            xf = frame_features(els, poses[t], grid, scene_map)
            frames_out[t] = _scored(els, _predict(calibrator, "frame", els, xf), None)
        f_conf = _predict(calibrator, "fused", fused, x)
        thresholds = (
            calibrator.thresholds("fused", precision_target)
            if precision_target is not None
            else dict.fromkeys(CLASSES)
        )
    states = [
        AUTO_ACCEPTED
        if (t := thresholds.get(e.class_name)) is not None and f_conf[k] >= t
        else PENDING
        for k, e in enumerate(fused)
    ]
    new_map = VectorMap(
        tuple(_scored(fused, f_conf, states, _keyframe_attrs(x))),
        frame=scene_map.frame,
        origin=scene_map.origin,
    )
    accepted = sum(s == AUTO_ACCEPTED for s in states)
    confidence = {
        "calibrated": calibrator is not None,
        "source": source,
        "meaning": "P(a GT element of its class within 1.0 m Chamfer, MapTR matching)"
        if calibrator is not None
        else "raw model score (not calibrated)",
    }
    auto_accept = {
        "enabled": calibrator is not None and precision_target is not None,
        "precision_target": precision_target,
        "threshold": thresholds,
        "accepted": accepted,
        "pending": len(states) - accepted,
    }
    return Confident(frames_out, new_map, confidence, auto_accept)
