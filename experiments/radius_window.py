"""Which sweeps make a keyframe's input: the +-S s time window of labeling (BevConfig.window_s)
against every sweep of the log whose origin lies within R m of the keyframe's (offline
labeling may use the whole log), scored per frame with the shipped model on the same
keyframes (every 2 Hz keyframe of each scene log, label's), moving objects dropped as labeling
does. The sweeps of one log are held in memory at once (~0.5 GB for a 30 s AV2 drive).

    python experiments/radius_window.py runs/p2/sim_7fab2350_900 ... [--window 2 --window 6]
        [--radius 10 --radius 20] [--model CKPT] [--threads 1]

The logs are recipes/candidate.sh's simulated AV2 drives, e.g.
    autolabel simulate --map av2:../shared/data/av2/LOG --scenes 1 --seconds 30 --lidar av2 --seed 900 -o runs/p2/sim_LOG8_900
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SETS = ("0.5,1.0,1.5", "0.2,0.5,1.0")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("logs", type=Path, nargs="+", help="scene logs with GT, or folders of them")
    ap.add_argument(
        "--window", type=float, action="append", help="time windows in s (default 2 and 6)"
    )
    ap.add_argument(
        "--radius", type=float, action="append", help="sweep-origin radii in m (default 10, 20, 30)"
    )
    ap.add_argument(
        "--model", type=Path, default=ROOT / "autolabel" / "assets" / "polymap_default.pt"
    )
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()

    import torch

    from autolabel.bev import BevConfig, SweepWindow, _features
    from autolabel.elements import clip_to_patch
    from autolabel.grid import BevGrid
    from autolabel.io.mcap_reader import SceneLogReader
    from autolabel.metrics import ap_row_cells, chamfer_ap
    from autolabel.model_input import log_sweeps
    from autolabel.predict import load_checkpoint, predict_instances
    from autolabel.tracing.vectorize import vectorize_instances

    torch.set_num_threads(args.threads)
    cfg = BevConfig()  # labeling's: moving objects dropped (the window itself is chosen here)
    grid = BevGrid()
    loaded = load_checkpoint(args.model)
    windows = args.window or [2.0, 6.0]
    radii = args.radius or [10.0, 20.0, 30.0]
    variants = [f"+-{w:g} s" for w in windows] + [f"{r:g} m" for r in radii]
    pred: dict[str, dict] = {v: {} for v in variants}
    gt: dict[str, list] = {}
    sweeps_used: dict[str, list[int]] = {v: [] for v in variants}
    logs = [f for p in args.logs for f in (sorted(p.glob("*.mcap")) if p.is_dir() else [p])]
    for log in logs:
        with SceneLogReader(log, require_lidar=True) as reader:
            key_times = reader.keyframe_times(hz=2.0)
            keyframes = [(t, reader.pose_at(t)) for t in key_times]
            gt_map = reader.gt_map()
            held = SweepWindow(window_s=1e3)  # every sweep of the log, in one scene-local frame
            times, origins = [], []
            for t, pose, pts in log_sweeps(reader):
                held.push(t, pose, pts)
                times.append(t)
                origins.append(pose.translation[:2].copy())
        times_a, origins_a = np.array(times), np.array(origins)
        for v, w in zip(variants, windows + [None] * len(radii), strict=True):
            for kt, kpose in keyframes:
                token = f"{log.stem}/{kt}"
                if w is not None:  # SweepWindow's own rule: |t - keyframe| <= window
                    keep = np.abs(times_a - kt) <= int(w * 1e9)
                else:
                    keep = np.linalg.norm(origins_a - kpose.translation[:2], axis=1) <= float(
                        v.split()[0]
                    )
                sweeps_used[v].append(int(keep.sum()))
                rot, trans = held._to_ego(kpose)
                sel = [
                    (p, li, rot, trans) for (_t, p, li), k in zip(held._buf, keep, strict=True) if k
                ]
                bev = _features(sel, grid, cfg)
                inst = predict_instances(loaded.model, bev[None])[0]
                pred[v][token] = vectorize_instances(inst.masks, inst.class_ids, inst.scores, grid)
                gt[token] = list(clip_to_patch(gt_map, kpose, grid))
        print(f"{log}: {len(keyframes)} keyframes, {len(times)} sweeps", flush=True)
    print(
        f"\nmodel {loaded.version}, {len(gt)} keyframes of {len(logs)} logs, moving objects dropped"
    )
    print(
        f"{'sweeps':<10}{'median n':>9}{'mAP A':>8}{'mAP B':>8}   AP divider / crossing / boundary {{{SETS[0]}}}"
    )
    for v in variants:
        res = chamfer_ap(pred[v], gt).to_dict()
        maps, cls = ap_row_cells(res, SETS)
        print(f"{v:<10}{int(np.median(sweeps_used[v])):>9}{maps[0]:>8}{maps[1]:>8}   {cls}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
