"""The real-sweep gap apart from sparsity: one keyframe of a real scene log (`autolabel import
av2`) and the same pose in simulated logs of the same drive, each labeled at several LiDAR
windows (`--window 0` = one sweep; the two real sweeps of 7fab2350 are 100.2 ms apart, so
`--window 0.15` holds both), scored per class (Chamfer AP, the thresholds of
bench/accuracy.py).

    python experiments/real_vs_sim.py --real runs/real/7fab2350.mcap \
        --sim runs/p2/sim14_7fab2350_900/*.mcap ... [--window 0 --window 0.1 --window 2] \
        [--model CKPT] [--threads 1]

The keyframe is the real log's first sweep (`--real-index`); in each simulated log the sweep nearest to it in
time (the simulated drive follows the recorded trajectory at 10 Hz from the log's first pose,
so it lies within 50 ms). Each row prints how many sweeps fell inside the window.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SETS = ("0.5,1.0,1.5", "0.2,0.5,1.0")


def keyframe_row(
    log: Path,
    t_target: int | None,
    window_s: float,
    loaded,
    grid,
    *,
    drop_moving: bool,
    index: int = 0,
    draw: Path | None = None,
) -> tuple[int, int, object, dict]:
    """(keyframe time, sweeps in the window, ego pose, chamfer_ap dict) for the sweep of `log`
    nearest `t_target` (its sweep number `index` when None)."""
    from autolabel.bev import BevConfig
    from autolabel.elements import clip_to_patch
    from autolabel.io.mcap_reader import SceneLogReader
    from autolabel.metrics import chamfer_ap
    from autolabel.model_input import log_sweeps, stream_keyframe_inputs
    from autolabel.predict import predict_instances
    from autolabel.tracing.vectorize import vectorize_instances

    with SceneLogReader(log, require_lidar=True) as reader:
        times = np.asarray(reader.sweep_times_ns())
        t = int(times[index] if t_target is None else times[np.argmin(np.abs(times - t_target))])
        pose = reader.pose_at(t)
        n_sweeps = int((np.abs(times - t) <= window_s * 1e9 + 1).sum())
        cfg = replace(BevConfig(), window_s=window_s, drop_moving=drop_moving)
        ((_, _, _, bev),) = list(
            stream_keyframe_inputs(
                "lidar",
                [(t, pose)],
                grid=grid,
                sweeps=log_sweeps(reader),
                pose_at=reader.pose_at,
                bev_cfg=cfg,
            )
        )
        gt_map = reader.gt_map()
    if gt_map is None:
        sys.exit(f"{log}: no GT map")
    inst = predict_instances(loaded.model, bev[None])[0]
    els = vectorize_instances(inst.masks, inst.class_ids, inst.scores, grid)
    gt = list(clip_to_patch(gt_map, pose, grid))
    if draw is not None:
        _draw(draw, bev, els, gt, grid)
    res = chamfer_ap({"k": els}, {"k": gt}).to_dict()
    res["false_curb_m"] = false_curb_m(els, gt)
    return t, n_sweeps, pose, res


def false_curb_m(els, gt, tol_m: float = 1.5) -> float:
    """Metres of predicted boundary farther than `tol_m` from every GT boundary: curbs drawn
    where there are none (around cars, across the carriageway)."""
    import shapely

    from autolabel.grid import BOUNDARY

    truth = [e.geometry() for e in gt if e.class_id == BOUNDARY]
    if not truth:
        return float("nan")
    near = shapely.union_all(truth).buffer(tol_m)
    pred = [shapely.LineString(e.closed_points()) for e in els if e.class_id == BOUNDARY]
    return float(sum(shapely.difference(p, near).length for p in pred))


def _draw(path: Path, bev: np.ndarray, els, gt, grid, scale: int = 3) -> None:
    """`height_max` (0-2.5 m, grey; unobserved dark) with the GT (thick) and the predicted
    pieces (thin) in bench/draw_keyframes.py's colours, beside `intensity_mean`."""
    import cv2

    sys.path.insert(0, str(ROOT / "bench"))
    from draw_keyframes import GT_COLOURS, PRED_COLOURS, draw_elements, intensity_image

    from autolabel.model_input import INPUT_CHANNELS

    channels = list(INPUT_CHANNELS["lidar"])
    inten = intensity_image(bev, channels, scale)
    h = np.clip(bev[channels.index("height_max")] / 2.5, 0, 1) * 255
    h[bev[channels.index("observed")] < 0.5] = 40
    h = cv2.resize(h.astype(np.uint8), None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    right = cv2.cvtColor(h, cv2.COLOR_GRAY2BGR)
    draw_elements(right, gt, grid, scale, GT_COLOURS, 2)
    draw_elements(right, els, grid, scale, PRED_COLOURS, 1)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.concatenate([inten, right], axis=1))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--real", type=Path, required=True, help="real scene log (autolabel import av2)"
    )
    ap.add_argument(
        "--sim",
        type=Path,
        action="append",
        default=[],
        help="simulated log of the same drive (repeatable)",
    )
    ap.add_argument(
        "--window",
        type=float,
        action="append",
        help="LiDAR window in s (repeatable; default 0 and 2)",
    )
    ap.add_argument(
        "--model", type=Path, default=ROOT / "autolabel" / "assets" / "polymap_default.pt"
    )
    ap.add_argument(
        "--real-index",
        type=int,
        default=0,
        help="which real sweep is the keyframe (default 0: the first)",
    )
    ap.add_argument(
        "--moving",
        choices=("drop", "keep"),
        default="drop",
        help="moving objects (label's default: drop)",
    )
    ap.add_argument(
        "--draw", type=Path, help="also write each row's BEV and pieces as a PNG into this folder"
    )
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()

    import torch

    from autolabel.grid import BevGrid
    from autolabel.predict import load_checkpoint

    torch.set_num_threads(args.threads)
    grid = BevGrid()
    loaded = load_checkpoint(args.model)
    windows = args.window or [0.0, 2.0]
    print(
        f"moving objects {args.moving}; model {loaded.version}; mAP {{{SETS[0]}}} / {{{SETS[1]}}}, AP divider / crossing / boundary {{{SETS[0]}}}"
    )
    print(
        f"{'log':<34}{'window':>7}{'sweeps':>7}{'offset m':>9}{'mAP A':>8}{'mAP B':>8}   div / ped / bnd   GT / pred per class   false curb m"
    )
    t_real = None
    real_pose = None
    for log in [args.real, *args.sim]:
        for w in windows:
            t, n, pose, res = keyframe_row(
                log,
                t_real,
                w,
                loaded,
                grid,
                drop_moving=args.moving == "drop",
                index=args.real_index,
                draw=None if args.draw is None else args.draw / f"{log.stem[:24]}_w{w:g}.png",
            )
            if log == args.real and t_real is None:
                t_real, real_pose = t, pose
            off = float(np.linalg.norm(pose.translation[:2] - real_pose.translation[:2]))
            cls = res["class_ap"][SETS[0]]
            counts = " ".join(
                f"{res['counts']['gt'].get(c, 0)}/{res['counts']['pred'].get(c, 0)}" for c in cls
            )
            print(
                f"{str(log)[-34:]:<34}{w:>7.2f}{n:>7}{off:>9.2f}{res['mAP'][SETS[0]]:>8.3f}{res['mAP'][SETS[1]]:>8.3f}   "
                + " / ".join(f"{v:.3f}" for v in cls.values())
                + f"   {counts}   {res['false_curb_m']:.1f}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
