"""Chamfer AP speed: the vectorised evaluator against the straightforward per-pair one.

1,000 frames x 30 GT elements (10 per class) with ~30 predictions each (noisy copies of 85% of
the GT, plus false positives), scored at both threshold sets {0.5,1.0,1.5} and {0.2,0.5,1.0}.
Both evaluators run in this process on the same data; the script prints seconds, the speed-up
and whether the APs agree. Run: .venv/bin/python bench/eval_speed.py [--frames N] [--no-buffer]
Both run in the canonical vertex order (its extra sort included in the time), the order of the
figures in docs/EVALUATION.md.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from autolabel.elements import MapElement
from autolabel.grid import BOUNDARY, DIVIDER, PED_CROSSING
from autolabel.metrics import DEFAULT_THRESHOLD_SETS, chamfer_ap
from autolabel.metrics_reference import reference_chamfer_ap


def _curve(rng: np.random.Generator) -> np.ndarray:
    """A smooth lane-like polyline across the patch, 3-12 vertices, clipped to 60 x 30 m."""
    n = int(rng.integers(3, 13))
    y0, slope, bend = rng.uniform(-14, 14), rng.uniform(-0.2, 0.2), rng.uniform(-0.01, 0.01)
    x = np.sort(rng.uniform(-30, 30, n))
    y = np.clip(y0 + slope * x + bend * x * x, -15, 15)
    return np.stack([x, y], axis=1)


def _crossing(rng: np.random.Generator) -> np.ndarray:
    c = rng.uniform([-25, -10], [25, 10])
    w, h, a = rng.uniform(3, 12), rng.uniform(2, 5), rng.uniform(0, np.pi)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2 @ rot.T + c


def make_case(frames: int, seed: int = 0) -> tuple[dict, dict]:
    rng = np.random.default_rng(seed)
    gt: dict[str, list[MapElement]] = {}
    pred: dict[str, list[MapElement]] = {}
    for f in range(frames):
        g = [MapElement(DIVIDER, _curve(rng)) for _ in range(10)]
        g += [MapElement(PED_CROSSING, _crossing(rng)) for _ in range(10)]
        g += [MapElement(BOUNDARY, _curve(rng)) for _ in range(10)]
        p = []
        for e in g:
            if rng.random() < 0.85:
                noisy = e.points + rng.normal(0, rng.uniform(0.05, 0.8), e.points.shape)
                p.append(MapElement(e.class_id, noisy, score=float(rng.uniform(0.3, 1.0))))
        for _ in range(30 - len(p)):
            cls = int(rng.integers(0, 3))
            pts = _crossing(rng) if cls == PED_CROSSING else _curve(rng)
            p.append(MapElement(cls, pts, score=float(rng.uniform(0.0, 0.6))))
        gt[f"frame{f:04d}"], pred[f"frame{f:04d}"] = g, p
    return pred, gt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--no-buffer", action="store_true", help="without the 2 m buffer pre-filter")
    args = ap.parse_args()
    pred, gt = make_case(args.frames)
    buffer = not args.no_buffer
    n_pred = sum(len(v) for v in pred.values())
    n_gt = sum(len(v) for v in gt.values())
    print(
        f"{args.frames} frames, {n_gt} GT, {n_pred} predictions, buffer pre-filter {'on' if buffer else 'off'}"
    )

    t0, c0 = time.perf_counter(), time.process_time()
    fast = chamfer_ap(
        pred,
        gt,
        threshold_sets=DEFAULT_THRESHOLD_SETS,
        buffer_prefilter=buffer,
        canonical_order=True,
    )
    t_fast, c_fast = time.perf_counter() - t0, time.process_time() - c0
    thresholds = sorted({t for ts in DEFAULT_THRESHOLD_SETS for t in ts})
    t0, c0 = time.perf_counter(), time.process_time()
    ref = reference_chamfer_ap(
        pred, gt, thresholds=thresholds, buffer_prefilter=buffer, canonical_order=True
    )
    t_ref, c_ref = time.perf_counter() - t0, time.process_time() - c0

    diff = max(abs(fast.ap[c][t] - ref[c][t]) for c in ref for t in thresholds)
    for ts in DEFAULT_THRESHOLD_SETS:
        print(
            f"mAP@{ts}: vectorised {fast.mean_ap(ts):.6f}  "
            f"per-pair {np.mean([np.mean([ref[c][t] for t in ts]) for c in ref]):.6f}"
        )
    print(
        f"vectorised: {t_fast:.2f} s   per-pair reference: {t_ref:.2f} s   ratio {t_ref / t_fast:.1f}x"
    )
    print(  # the machine is shared: CPU seconds are steadier than wall seconds
        f"CPU time:   {c_fast:.2f} s   per-pair reference: {c_ref:.2f} s   ratio {c_ref / c_fast:.1f}x"
    )
    print(
        f"max |AP difference| over 3 classes x {len(thresholds)} thresholds: {diff:.2e} "
        f"({'identical' if diff < 1e-12 else 'DIFFERENT'})"
    )


if __name__ == "__main__":
    main()
