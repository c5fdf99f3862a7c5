"""Figures of a calibrator on rows: ECE, AUROC and the auto-accept precision per class."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from autolabel.confidence.calibrator import Calibrator, auroc, expected_calibration_error
from autolabel.grid import CLASSES


def level_report(
    cal: Calibrator,
    level: str,
    conf_by_class: Mapping[str, np.ndarray],
    class_ids: np.ndarray,
    right: np.ndarray,
    precision: float,
) -> dict[str, Any]:
    """Per class: rows, share right, ECE and AUROC of `conf_by_class[name]` (the confidences
    of that class's rows, in row order), the threshold for `precision` and the precision and
    number of the rows at or above it."""
    thresholds = cal.thresholds(level, precision)
    out: dict[str, Any] = {}
    for c, name in enumerate(CLASSES):
        m = class_ids == c
        if name not in conf_by_class:
            out[name] = {"rows": int(m.sum()), "calibrated": False}
            continue
        conf, r = conf_by_class[name], right[m].astype(bool)
        t = thresholds[name]
        acc = conf >= t if t is not None else np.zeros(len(conf), bool)
        out[name] = {
            "rows": int(m.sum()),
            "right": round(float(r.mean()), 4),
            "ece": round(expected_calibration_error(conf, r), 4),
            "auroc": round(auroc(conf, r), 4),
            "threshold": t,
            "accepted": int(acc.sum()),
            "accepted_precision": round(float(r[acc].mean()), 4) if acc.any() else None,
        }
    return out
