"""Calibrated confidence and auto-accept on unseen drives (docs/CONFIDENCE.md).

For each level (per frame: every keyframe's elements against its GT; fused: the fused map on
each keyframe's patch, protocol 2) and class: ECE and AUROC of the calibrated confidence and of
the raw score, and the auto-accepted elements (confidence at or above the class's threshold for
the precision target, read off the calibration drives): their precision and the share of the GT
elements they find (the review effort saved), against the share that any right element finds
(what accepting every right element and no wrong one would cover: the bound on coverage). With --plots DIR, reliability diagrams (PNG, one
per level and class, calibrated against raw), drawn with OpenCV.

    nice -n 10 .venv/bin/python bench/auto_accept.py DRIVE_DIR... [--model CKPT] [--plots DIR]
        [--precision 0.98] [--cache runs/calibration_cache] [--json OUT]

Drives are labeled once per model version (autolabel/confidence/drives.py caches them).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from autolabel.commands.calibrate import drive_logs, labeled_drive  # noqa: E402
from autolabel.confidence.calibrator import (  # noqa: E402
    LEVELS,
    auroc,
    calibrator_path,
    expected_calibration_error,
    load_calibrator,
    reliability,
)
from autolabel.confidence.drives import DriveRows, drive_rows  # noqa: E402
from autolabel.grid import CLASSES  # noqa: E402


def _confidence(cal, level: str, rows) -> np.ndarray:  # type: ignore[no-untyped-def]
    conf = rows.raw.astype(np.float64).copy()
    for c in range(len(CLASSES)):
        m = rows.class_ids == c
        if m.any():
            p = cal.predict(level, c, rows.x[m])
            if p is not None:
                conf[m] = p
    return conf


def measure(cal, drives: list[DriveRows], precision: float) -> dict:  # type: ignore[no-untyped-def]
    out: dict = {}
    for level in LEVELS:
        rows = [getattr(d, level) for d in drives]
        cls = np.concatenate([r.class_ids for r in rows])
        right = np.concatenate([r.right for r in rows]).astype(bool)
        raw = np.concatenate([r.raw for r in rows])
        conf = np.concatenate([_confidence(cal, level, r) for r in rows])
        num_gt = np.sum([r.num_gt for r in rows], axis=0)
        thresholds = cal.thresholds(level, precision)
        out[level] = {}
        for c, name in enumerate(CLASSES):
            m = cls == c
            t = thresholds[name]
            acc = m & (conf >= t) if t is not None else np.zeros_like(m)
            out[level][name] = {
                "elements": int(m.sum()),
                "gt": int(num_gt[c]),
                "right": round(float(right[m].mean()), 4) if m.any() else None,
                "ece": round(expected_calibration_error(conf[m], right[m]), 4),
                "ece_raw": round(expected_calibration_error(raw[m], right[m]), 4),
                "auroc": round(auroc(conf[m], right[m]), 4),
                "auroc_raw": round(auroc(raw[m], right[m]), 4),
                "threshold": t,
                "accepted": int(acc.sum()),
                "accepted_precision": round(float(right[acc].mean()), 4) if acc.any() else None,
                "coverage": round(float((acc & right).sum() / max(num_gt[c], 1)), 4),
                # the share of the GT elements some right element finds (the matching is one to
                # one): what auto-accept could cover at most, accepting every right element
                "recall": round(float((m & right).sum() / max(num_gt[c], 1)), 4),
                "_conf": conf[m],
                "_raw": raw[m],
                "_right": right[m],
            }
        allacc = np.zeros(len(cls), bool)
        for c, name in enumerate(CLASSES):
            t = thresholds[name]
            if t is not None:
                allacc |= (cls == c) & (conf >= t)
        out[level]["all"] = {
            "accepted": int(allacc.sum()),
            "accepted_precision": round(float(right[allacc].mean()), 4) if allacc.any() else None,
            "coverage": round(float((allacc & right).sum() / max(num_gt.sum(), 1)), 4),
            "recall": round(float(right.sum() / max(num_gt.sum(), 1)), 4),
            # the bound with no divider accepted (none reaches the target on the calibration
            # drives, docs/CONFIDENCE.md)
            "recall_without_dividers": round(
                float((right & (cls != CLASSES.index("divider"))).sum() / max(num_gt.sum(), 1)), 4
            ),
        }
    return out


def _plot(
    path: Path, title: str, series: list[tuple[str, np.ndarray, np.ndarray, tuple[int, int, int]]]
) -> None:
    """A reliability diagram: accuracy against mean confidence per bin (10 bins), one
    polyline per series, dot area by bin count, the diagonal for reference."""
    import cv2

    w = h = 420
    m = 50
    img = np.full((h + 2 * m, w + 2 * m, 3), 255, np.uint8)

    def px(x: float, y: float) -> tuple[int, int]:
        return int(m + x * w), int(m + (1 - y) * h)

    for k in range(11):
        g = k / 10
        cv2.line(img, px(g, 0), px(g, 1), (235, 235, 235), 1)
        cv2.line(img, px(0, g), px(1, g), (235, 235, 235), 1)
        cv2.putText(
            img,
            f"{g:.1f}",
            (px(g, 0)[0] - 10, h + m + 18),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.35,
            (0, 0, 0),
            1,
        )
        cv2.putText(
            img, f"{g:.1f}", (8, px(0, g)[1] + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1
        )
    cv2.rectangle(img, px(0, 0), px(1, 1), (0, 0, 0), 1)
    cv2.line(img, px(0, 0), px(1, 1), (150, 150, 150), 1, cv2.LINE_AA)
    for i, (label, conf, right, color) in enumerate(series):
        bins = reliability(conf, right)
        pts = [px(c, a) for c, a, _ in bins]
        for a, b in zip(pts[:-1], pts[1:], strict=True):
            cv2.line(img, a, b, color, 2, cv2.LINE_AA)
        total = max(sum(n for _, _, n in bins), 1)
        for (_, _, n), p in zip(bins, pts, strict=True):
            cv2.circle(img, p, int(3 + 12 * np.sqrt(n / total)), color, -1, cv2.LINE_AA)
        ece = expected_calibration_error(conf, right)
        cv2.putText(
            img,
            f"{label}: ECE {ece:.3f}",
            (m + 8, m + 18 + 18 * i),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            color,
            1,
            cv2.LINE_AA,
        )
    cv2.putText(img, title, (m, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(
        img,
        "confidence",
        (m + w // 2 - 40, h + 2 * m - 8),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.4,
        (0, 0, 0),
        1,
    )
    cv2.putText(img, "right", (m + 4, m + h - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("drives", type=Path, nargs="+", help="scene logs or directories of them")
    ap.add_argument("--model", type=Path, default=Path("autolabel/assets/polymap_default.pt"))
    ap.add_argument("--calibrator", type=Path, help="default: beside the checkpoint")
    ap.add_argument("--precision", type=float, default=0.98)
    ap.add_argument("--cache", type=Path, default=Path("runs/calibration_cache"))
    ap.add_argument("--plots", type=Path, help="write reliability diagrams (PNG) here")
    ap.add_argument("--json", type=Path, help="write the figures here")
    args = ap.parse_args()

    from autolabel.predict import load_checkpoint

    model = load_checkpoint(args.model)
    cal = load_calibrator(
        args.calibrator or calibrator_path(args.model), model_version=model.version
    )
    drives = [
        drive_rows(labeled_drive(log, model, cache_dir=args.cache))
        for log in drive_logs(args.drives)
    ]
    res = measure(cal, drives, args.precision)
    if args.plots:
        for level in LEVELS:
            for name in CLASSES:
                r = res[level][name]
                if r["elements"]:
                    _plot(
                        args.plots / f"reliability_{level}_{name}.png",
                        f"{level} {name}: {r['elements']} elements, {len(drives)} unseen drives",
                        [
                            ("calibrated", r["_conf"], r["_right"], (200, 90, 0)),
                            ("raw score", r["_raw"], r["_right"], (40, 40, 220)),
                        ],
                    )
    clean = {
        lv: {c: {k: v for k, v in r.items() if not k.startswith("_")} for c, r in by.items()}
        for lv, by in res.items()
    }
    report = {
        "drives": [d.name for d in drives],
        "precision_target": args.precision,
        "levels": clean,
    }
    text = json.dumps(report, indent=1)
    if args.json:
        args.json.write_text(text)
    print(
        f"{'level':6} {'class':13} {'n':>5} {'right':>6} {'ECE':>6} {'raw':>6} {'AUROC':>6} {'raw':>6} {'thr':>6} {'acc':>5} {'prec':>6} {'cover':>6} {'recall':>6}"
    )
    for level in LEVELS:
        for name in CLASSES:
            r = clean[level][name]
            thr = f"{r['threshold']:.3f}" if r["threshold"] is not None else "-"
            prec = f"{r['accepted_precision']:.3f}" if r["accepted_precision"] is not None else "-"
            print(
                f"{level:6} {name:13} {r['elements']:5d} {r['right'] or 0:6.3f} {r['ece']:6.3f} {r['ece_raw']:6.3f} {r['auroc']:6.3f} {r['auroc_raw']:6.3f} {thr:>6} {r['accepted']:5d} {prec:>6} {r['coverage']:6.3f} {r['recall']:6.3f}"
            )
        a = clean[level]["all"]
        print(
            f"{level:6} {'all':13} accepted {a['accepted']}, precision {a['accepted_precision']}, coverage {a['coverage']} (at most {a['recall']}; {a['recall_without_dividers']} without dividers)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
