"""Can the input see the GT curbs? For every GT boundary point (every 0.3 m along each GT
boundary of each keyframe) the height step across it in the BEV (median `height_min` of the
observed cells 0.6-1.5 m to either side, in metres), and whether a predicted boundary piece of
the model lies within 1.0 m. Printed per source (a token's first part): the share of GT points
with a step >= STEP m, and the model's recall at points with and without one.

    python experiments/boundary_visibility.py --val data/cache/tune_l2 [--val ...] [--step 0.08]
        [--model CKPT] [--token TEXT]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from inference_knobs import predict_val, val_arguments  # noqa: E402

NEAR_M = 1.0
SIDE_M = np.arange(0.6, 1.51, 0.3)


def boundary_points(elements, grid, step_m: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """(points [N, 2], unit normals [N, 2]) every `step_m` along the boundary elements, in
    the ego frame, inside the patch."""
    from shapely.geometry import LineString

    from autolabel.grid import BOUNDARY

    pts, nrm = [], []
    x0, y0, x1, y1 = grid.bounds_m
    for e in elements:
        if e.class_id != BOUNDARY or len(e.points) < 2:
            continue
        line = LineString(e.points[:, :2])
        d = np.arange(0.0, line.length, step_m)
        p = np.array([line.interpolate(t).coords[0] for t in d])
        q = np.array([line.interpolate(min(t + 0.1, line.length)).coords[0] for t in d])
        r = np.array([line.interpolate(max(t - 0.1, 0.0)).coords[0] for t in d])
        tan = q - r
        norm = np.linalg.norm(tan, axis=1, keepdims=True)
        ok = (norm[:, 0] > 1e-6) & (p[:, 0] > x0) & (p[:, 0] < x1) & (p[:, 1] > y0) & (p[:, 1] < y1)
        tan = tan[ok] / norm[ok]
        pts.append(p[ok])
        nrm.append(np.stack([-tan[:, 1], tan[:, 0]], axis=1))
    if not pts:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.concatenate(pts), np.concatenate(nrm)


def steps_at(
    bev: np.ndarray, channels: list[str], grid, pts: np.ndarray, nrm: np.ndarray
) -> np.ndarray:
    """Height step in metres across each point (nan where a side has no observed cell)."""
    from autolabel.bev import HEIGHT_SCALE_M

    hmin = bev[channels.index("height_min")] * HEIGHT_SCALE_M
    obs = bev[channels.index("observed")] > 0.5
    out = np.full(len(pts), np.nan)
    sides = []
    for sign in (1.0, -1.0):
        vals = []
        for d in SIDE_M:
            rows, cols, inside = grid.cell_of(pts + sign * d * nrm)
            v = np.full(len(pts), np.nan)
            ok = inside.copy()
            ok[inside] &= obs[rows[inside], cols[inside]]
            v[ok] = hmin[rows[ok], cols[ok]]
            vals.append(v)
        sides.append(np.nanmedian(np.stack(vals), axis=0) if len(pts) else np.zeros(0))
    with np.errstate(invalid="ignore"):
        out = np.abs(sides[0] - sides[1])
    return out


def main() -> int:
    import json
    import warnings

    from shapely import STRtree
    from shapely.geometry import LineString, Point

    from autolabel.grid import BOUNDARY
    from autolabel.tracing.vectorize import vectorize_instances

    ap = val_arguments(__doc__.split("\n")[0])
    ap.add_argument(
        "--step", type=float, default=0.08, help="height step in m that counts as a curb"
    )
    args = ap.parse_args()
    warnings.filterwarnings("ignore", "All-NaN slice")
    loaded, options, grid, samples, tiles = predict_val(args)
    channels = json.loads((args.val[0] / "channels.json").read_text())["channels"]
    groups: dict[str, list[np.ndarray]] = {}
    for s, t in zip(samples, tiles, strict=True):
        pts, nrm = boundary_points(s.elements, grid)
        if not len(pts):
            continue
        step = steps_at(s.bev, channels, grid, pts, nrm)
        pred = [
            LineString(e.points[:, :2])
            for e in vectorize_instances(t.masks, t.class_ids, t.scores, grid, options=options)
            if e.class_id == BOUNDARY and len(e.points) > 1
        ]
        if pred:
            tree = STRtree(pred)
            near = np.array(
                [tree.query_nearest(Point(p), max_distance=NEAR_M).size > 0 for p in pts]
            )
        else:
            near = np.zeros(len(pts), bool)
        groups.setdefault(s.token.split("/")[0], []).append(
            np.stack([step, near.astype(float)], axis=1)
        )
    print(
        f"model {loaded.version}; GT boundary points every 0.3 m; step = |median height_min 0.6-1.5 m either side|; "
        f"recall = a predicted boundary piece within {NEAR_M} m"
    )
    print(
        f"{'source':<44}{'points':>8}{'both sides seen':>16}{'step >= ' + str(args.step) + ' m':>14}"
        f"{'recall (step)':>15}{'recall (no step)':>18}{'recall (unseen)':>17}"
    )
    for name, parts in sorted(groups.items()):
        a = np.concatenate(parts)
        seen = ~np.isnan(a[:, 0])
        has = seen & (a[:, 0] >= args.step)
        flat = seen & (a[:, 0] < args.step)

        def rec(m: np.ndarray, a: np.ndarray = a) -> str:
            return f"{a[m, 1].mean():.2f}" if m.any() else "-"

        print(
            f"{name[:44]:<44}{len(a):>8}{seen.mean():>16.2f}{has.sum() / max(seen.sum(), 1):>14.2f}"
            f"{rec(has):>15}{rec(flat):>18}{rec(~seen):>17}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
