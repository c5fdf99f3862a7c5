"""What caps the model on the Lanelet2 drives: the per-frame AP as scored, and the same with the
short GT curb pieces left out (Karlsruhe's curbs are split wherever the kerb type changes or a
parking bay's end meets them: ~20 GT curbs per keyframe against 3-5 in the AV2 and generated
worlds), and with the model's short pieces left out too; and the curb length, GT and predicted,
with the share of each within 1 m of the other (recall and precision by length).

    python experiments/l2_caps.py --val data/cache/l2_777_kerbs [--val ...] [--model CKPT]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from inference_knobs import ap_cells, predict_val, val_arguments  # noqa: E402

MIN_LENGTHS_M = (5.0, 10.0)
NEAR_M = 1.0


def print_near(gt: dict, pred: dict) -> None:
    """Curb length, GT and predicted, and the share of each within NEAR_M of the other."""
    import shapely
    from shapely.geometry import LineString

    from autolabel.grid import BOUNDARY

    tot = {"gt": 0.0, "pred": 0.0}
    near = {"gt": 0.0, "pred": 0.0}
    for token in gt:
        lines = {
            "gt": [LineString(e.points[:, :2]) for e in gt[token] if e.class_id == BOUNDARY],
            "pred": [LineString(e.points[:, :2]) for e in pred[token] if e.class_id == BOUNDARY],
        }
        for mine, other in (("gt", "pred"), ("pred", "gt")):
            zone = shapely.unary_union(lines[other]).buffer(NEAR_M) if lines[other] else None
            for ln in lines[mine]:
                tot[mine] += ln.length
                near[mine] += ln.intersection(zone).length if zone is not None else 0.0
    print(
        f"curbs: GT {tot['gt'] / len(gt):.0f} m per keyframe, {near['gt'] / max(tot['gt'], 1e-9):.2f} "
        f"of it within {NEAR_M} m of a predicted curb; predicted {tot['pred'] / len(gt):.0f} m, "
        f"{near['pred'] / max(tot['pred'], 1e-9):.2f} of it within {NEAR_M} m of a GT curb"
    )


def main() -> int:
    from autolabel.grid import BOUNDARY
    from autolabel.tracing.vectorize import vectorize_instances

    args = val_arguments(__doc__.split("\n")[0]).parse_args()
    loaded, options, grid, samples, tiles = predict_val(args)
    gt = {s.token: list(s.elements) for s in samples}
    pred = {
        s.token: vectorize_instances(t.masks, t.class_ids, t.scores, grid, options=options)
        for s, t in zip(samples, tiles, strict=True)
    }

    def longer(elements, min_m: float) -> list:
        return [e for e in elements if e.class_id != BOUNDARY or e.length_m() >= min_m]

    n_bnd = sum(e.class_id == BOUNDARY for v in gt.values() for e in v)
    print_near(gt, pred)
    print(f"model {loaded.version}, {len(samples)} keyframes of {' + '.join(map(str, args.val))}")
    print(f"GT curbs per keyframe {n_bnd / max(len(samples), 1):.1f}")
    print(f"{'variant':<44}{'mAP A':>8}{'mAP B':>8}   AP A divider / crossing / boundary")
    print(f"{'as scored':<44}{ap_cells(pred, gt)}")
    for min_m in MIN_LENGTHS_M:
        g = {k: longer(v, min_m) for k, v in gt.items()}
        kept = sum(e.class_id == BOUNDARY for v in g.values() for e in v)
        name = f"GT curbs >= {min_m:g} m only ({kept / max(n_bnd, 1):.0%} of them)"
        print(f"{name:<44}{ap_cells(pred, g)}")
        p = {k: longer(v, min_m) for k, v in pred.items()}
        print(f"{'  and the model pieces >= ' + f'{min_m:g} m':<44}{ap_cells(p, g)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
