"""A straightforward per-pair Chamfer AP, written the way MapTR's evaluator is: an oracle.

Kept deliberately independent of `autolabel.metrics` (shapely `interpolate` per element, scipy
`cdist` and a buffer test per element pair, Python loops for matching and the VOC area) so that
tests and bench/eval_speed.py can check the vectorised version against it, in both vertex orders
(MapTR's, as written, and the canonical one: see autolabel.metrics). Slow: not for use.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from scipy.spatial.distance import cdist
from shapely.geometry import LineString

from autolabel.elements import MapElement
from autolabel.grid import CLASSES


def _ordered(el: MapElement, canonical_order: bool) -> np.ndarray:
    pts = np.asarray(el.points, dtype=np.float64)
    if not canonical_order:  # MapTR: the vertices as written, a ring closed on its first
        return np.vstack([pts, pts[:1]]) if el.is_polygon else pts
    if el.is_polygon:
        start = min(range(len(pts)), key=lambda i: (pts[i, 0], pts[i, 1]))
        ring = np.roll(pts, -start, axis=0)
        x, y = ring[:, 0], ring[:, 1]
        if np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) < 0:
            ring = np.vstack([ring[:1], ring[1:][::-1]])
        return np.vstack([ring, ring[:1]])
    if (pts[0, 0], pts[0, 1]) > (pts[-1, 0], pts[-1, 1]):
        return pts[::-1]
    return pts


def _resample(el: MapElement, num_points: int, canonical_order: bool) -> np.ndarray:
    line = LineString(_ordered(el, canonical_order))
    return np.array(
        [line.interpolate(d).coords[0] for d in np.linspace(0, line.length, num_points)]
    )


def _nearest(
    preds: list[tuple[float, np.ndarray]],
    gts: list[np.ndarray],
    buffer_prefilter: bool,
    buffer_m: float,
) -> list[tuple[float, int, float]]:
    """One frame: (score, nearest GT or -1, its CD) per prediction, in descending score order."""
    bufs_g = [LineString(g).buffer(buffer_m, cap_style="flat", join_style="mitre") for g in gts]
    out = []
    for score, p in sorted(preds, key=lambda sp: -sp[0]):
        buf_p = LineString(p).buffer(buffer_m, cap_style="flat", join_style="mitre")
        best, best_cd = -1, np.inf
        for j, g in enumerate(gts):
            if buffer_prefilter and not buf_p.intersects(bufs_g[j]):
                continue
            d = cdist(p, g)
            cd = 0.5 * (d.min(axis=1).mean() + d.min(axis=0).mean())
            if cd < best_cd:
                best, best_cd = j, cd
        out.append((score, best, best_cd))
    return out


def _tpfp(nearest: list[tuple[float, int, float]], threshold: float) -> list[tuple[float, int]]:
    """One frame at one threshold: (score, tp) per prediction (MapTR's custom_tpfp_gen)."""
    taken: set[int] = set()
    out = []
    for score, best, cd in nearest:
        if best >= 0 and cd <= threshold and best not in taken:
            taken.add(best)
            out.append((score, 1))
        else:
            out.append((score, 0))
    return out


def _voc_ap(tp: list[int], num_gt: int) -> float:
    eps = float(np.finfo(np.float32).eps)
    rec, prec, acc = [], [], 0
    for i, t in enumerate(tp):
        acc += t
        rec.append(acc / max(num_gt, eps))
        prec.append(acc / (i + 1))
    mrec = [0.0, *rec, 1.0]
    mpre = [0.0, *prec, 0.0]
    for i in range(len(mpre) - 2, -1, -1):
        mpre[i] = max(mpre[i], mpre[i + 1])
    return sum(
        (mrec[i + 1] - mrec[i]) * mpre[i + 1]
        for i in range(len(mrec) - 1)
        if mrec[i + 1] != mrec[i]
    )


def reference_chamfer_ap(
    pred: Mapping[str, Sequence[MapElement]],
    gt: Mapping[str, Sequence[MapElement]],
    *,
    thresholds: Sequence[float],
    num_points: int = 100,
    buffer_prefilter: bool = True,
    buffer_m: float = 2.0,
    canonical_order: bool = False,
) -> dict[str, dict[float, float]]:
    """ap[class_name][threshold] with MapTR's rules, one element pair at a time."""
    ap: dict[str, dict[float, float]] = {}
    for cls, name in enumerate(CLASSES):
        frames = []
        num_gt = 0
        for tok in sorted(set(gt) | set(pred)):
            g = [
                _resample(e, num_points, canonical_order)
                for e in gt.get(tok, ())
                if e.class_id == cls
            ]
            p = [
                (e.score, _resample(e, num_points, canonical_order))
                for e in pred.get(tok, ())
                if e.class_id == cls
            ]
            num_gt += len(g)
            frames.append(_nearest(p, g, buffer_prefilter, buffer_m))
        ap[name] = {}
        for t in thresholds:
            scored = [st for nearest in frames for st in _tpfp(nearest, float(t))]
            scored.sort(key=lambda st: -st[0])
            ap[name][float(t)] = _voc_ap([tp for _, tp in scored], num_gt)
    return ap
