"""Where one class's AP goes, by piece length: for each GT element, the Chamfer distance to the
nearest vectorized prediction of any score (recall within 0.5 / 1.0 / 1.5 m, against the
oracle's: GT masks vectorized), and for each predicted piece, whether a GT element lies within
1.0 m and its mean score. A low AP with a high recall is ranking or splitting, not finding.
Lengths are polyline lengths (a crossing's: its perimeter).

With --by contrast the GT rows are bucketed by how much the element's paint shows in the BEV
instead: the mean `intensity_mean` over the observed cells of its 1-px line, less the mean over
the observed cells 0.6-1.2 m to either side, in units of that band's standard deviation. A
line the model misses at a contrast near 0 is one the input does not show (an unpainted or
worn lane line: the model could only place it from the layout). With --by boundary they are
split by the share of the element's length within 0.5 m of a GT boundary of the same frame (a
lane line on a curb or on the AV2 maps' gap between two drivable areas). The predicted pieces
are bucketed by the same key as the GT rows (their own contrast or share near a GT boundary),
or by length.

    .venv/bin/python experiments/pieces.py --val data/cache/tune_l2 [--val ...] [--model CKPT]
                                     [--class boundary|divider|ped_crossing] [--token 3bffdcff]
                                     [--by length|contrast|boundary]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from inference_knobs import predict_val, val_arguments  # noqa: E402

BUCKETS_M = ((0, 2), (2, 5), (5, 10), (10, 20), (20, 40), (40, 1e9))
BUCKETS_Z = ((-1e9, 0), (0, 0.5), (0.5, 1), (1, 2), (2, 1e9))
BUCKETS_SHARE = ((0, 0.5), (0.5, 1e9))


def _near_boundary(elements):
    """The area within 0.5 m of the boundaries among `elements` (None without one)."""
    import shapely

    from autolabel.grid import BOUNDARY

    curbs = [shapely.LineString(e.points[:, :2]) for e in elements if e.class_id == BOUNDARY]
    return shapely.union_all(curbs).buffer(0.5) if curbs else None


def _share_near(element, area) -> float:
    """The share of an element's length inside `area` (0 without one)."""
    import shapely

    line = shapely.LineString(element.points[:, :2])
    if area is None or line.length == 0:
        return 0.0
    return float(line.intersection(area).length / line.length)


def _contrast(element, bev: np.ndarray, channels: list[str], grid) -> float:
    """The paint contrast of a GT element's line in the BEV (module docstring; the calibrator's
    feature, autolabel/confidence/features.py); nan where the line or its band has no
    observed cell."""
    from autolabel.bev import BEV_CHANNELS
    from autolabel.confidence.features import paint_contrast

    return paint_contrast(element, bev[[channels.index(c) for c in BEV_CHANNELS]], grid)


def _key(element, by: str, bev: np.ndarray, near, channels: list[str] | None, grid) -> float:
    """The --by key of a GT element or predicted piece: its length (m), paint contrast (sd) or
    share of its length within 0.5 m of a GT boundary (`near`)."""
    from autolabel.maps.geometry import polyline_length_m

    if by == "contrast":
        assert channels is not None
        return _contrast(element, bev, channels, grid)
    if by == "boundary":
        return _share_near(element, near)
    return polyline_length_m(element.points)


def _nearest(a: list, b: list) -> np.ndarray:
    """For each element of a, the Chamfer distance (m) to the nearest element of b."""
    from autolabel.metrics import chamfer_matrix, resample_elements

    if not a:
        return np.zeros(0)
    if not b:
        return np.full(len(a), np.inf)
    ra, rb = resample_elements(a, canonical_order=True), resample_elements(b, canonical_order=True)
    return chamfer_matrix(ra, rb).min(axis=1)


def _bucket(lo: float, hi: float, unit: str = "m") -> str:
    if lo <= -1e9:
        return f"< {hi:g} {unit}"
    return f"{lo:g}-{hi:g} {unit}" if hi < 1e9 else f">= {lo:g} {unit}"


def main() -> int:
    from autolabel.grid import CLASSES, class_id

    ap = val_arguments(__doc__.split("\n")[0])
    ap.add_argument("--class", dest="cls", choices=CLASSES, default="boundary")
    ap.add_argument(
        "--by", choices=("length", "contrast", "boundary"), default="length", help="GT buckets"
    )
    args = ap.parse_args()

    from autolabel.tracing.vectorize import vectorize_instances

    cls = class_id(args.cls)
    loaded, options, grid, samples, tiles = predict_val(args)
    channels = None
    if args.by == "contrast":
        import json

        channels = json.loads((args.val[0] / "channels.json").read_text())["channels"]
    gt_rows, pred_rows = [], []  # (--by key, distance m, oracle distance m / score)
    for s, t in zip(samples, tiles, strict=True):
        gt = [e for e in s.elements if e.class_id == cls]
        near = _near_boundary(s.elements) if args.by == "boundary" else None
        pred = [
            e
            for e in vectorize_instances(t.masks, t.class_ids, t.scores, grid, options=options)
            if e.class_id == cls
        ]
        oracle = [
            e
            for e in vectorize_instances(
                s.masks, s.class_ids, np.ones(len(s.class_ids)), grid, options=options
            )
            if e.class_id == cls
        ]
        keys = (args.by, s.bev, near, channels, grid)
        for e, d, o in zip(gt, _nearest(gt, pred), _nearest(gt, oracle), strict=True):
            gt_rows.append((_key(e, *keys), d, o))
        for e, d in zip(pred, _nearest(pred, gt), strict=True):
            pred_rows.append((_key(e, *keys), d, e.score))
    g, p = np.array(gt_rows).reshape(-1, 3), np.array(pred_rows).reshape(-1, 3)
    n = len(samples)
    print(
        f"model {loaded.version}, {n} keyframes of {' + '.join(map(str, args.val))}, class {args.cls}"
    )
    print(
        f"GT {len(g)} ({len(g) / n:.1f} per keyframe), predicted pieces {len(p)} ({len(p) / n:.1f} per keyframe)"
    )
    print(
        f"\n{'GT ' + args.by:<12}{'GT':>6}{'share':>7}{'model <0.5 m':>14}{'<1.0 m':>8}{'<1.5 m':>8}{'oracle <1.0 m':>15}"
    )

    def gt_row(name: str, m: np.ndarray) -> str:
        return (
            f"{name:<12}{m.sum():>6}{m.mean():>7.2f}{np.mean(g[m, 1] < 0.5):>14.2f}{np.mean(g[m, 1] < 1.0):>8.2f}"
            f"{np.mean(g[m, 1] < 1.5):>8.2f}{np.mean(g[m, 2] < 1.0):>15.2f}"
        )

    buckets, unit = {
        "length": (BUCKETS_M, "m"),
        "contrast": (BUCKETS_Z, "sd"),
        "boundary": (BUCKETS_SHARE, "of len"),
    }[args.by]
    for lo, hi in buckets:
        m = (g[:, 0] >= lo) & (g[:, 0] < hi)
        if m.any():
            print(gt_row(_bucket(lo, hi, unit), m))
    if args.by == "contrast" and np.isnan(g[:, 0]).any():
        print(gt_row("unobserved", np.isnan(g[:, 0])))
    if len(g):
        print(gt_row("all", np.ones(len(g), bool)))

    def pred_row(name: str, m: np.ndarray) -> str:
        return f"{name:<14}{m.sum():>7}{np.mean(p[m, 1] < 1.0):>19.2f}{p[m, 2].mean():>12.2f}"

    print(f"\n{'piece ' + args.by:<14}{'pieces':>7}{'a GT within 1.0 m':>19}{'mean score':>12}")
    for lo, hi in buckets:
        m = (p[:, 0] >= lo) & (p[:, 0] < hi)
        if m.any():
            print(pred_row(_bucket(lo, hi, unit), m))
    if args.by == "contrast" and np.isnan(p[:, 0]).any():
        print(pred_row("unobserved", np.isnan(p[:, 0])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
