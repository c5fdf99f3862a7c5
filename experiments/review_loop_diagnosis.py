"""Why fine-tuning on reviewed scenes did not help: fine-tune the shipped LiDAR model on the
reviewed samples of tuning drives (no service: the worker's recipe, `train.finetune_config`)
and score per-frame mAP on the SAME drives and on unseen drives of the style.

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python experiments/review_loop_diagnosis.py \
        --style unmarked --tune 7000 --test 8000,8001 --samples gt,cut,reviewer --steps 150

`--samples`: which reviewed map the samples are drawn from:
  gt        the log's GT map (a perfect reviewer; identical to datagen's samples of the drive)
  cut       the GT cut to the observed area as the simulated reviewer's added pieces are
            (bench/review_loop.py: gt_pieces(log, observed_area(log)))
  reviewer  the simulated reviewer's map (bench/review_loop.py: decide) on the shipped
            model's labels
Logs are cached under --work (bench/review_loop.py's simulate).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

import review_loop as rl  # noqa: E402


def reviewed_map(kind: str, log: Path, model_path: Path):
    from autolabel.elements import MapElement, VectorMap
    from autolabel.io.mcap_reader import SceneLogReader

    with SceneLogReader(log) as reader:
        gt = reader.gt_map()
    if kind == "gt":
        return gt
    gts = rl.gt_pieces(log, rl.observed_area(log))

    def element(c: int, g) -> MapElement:
        pts = np.array(g.exterior.coords if g.geom_type == "Polygon" else g.coords)[:, :2]
        return MapElement(c, pts, 1.0, None)

    if kind == "cut":
        return VectorMap(tuple(element(c, g) for c, g in gts), frame="map")
    from autolabel.model.checkpoint import load_checkpoint
    from autolabel.pipeline import LabelConfig, label_scene

    res = label_scene(
        log,
        model=load_checkpoint(model_path),
        config=LabelConfig(write_recording=False),
        out_dir=None,
    )
    labeled = [(e.class_id, e.geometry()) for e in res.scene_map]
    decisions, adds = rl.decide(labeled, gts, accept_m=1.0, edit_m=3.0)
    kept = [(c, d.kept) for (c, _), d in zip(labeled, decisions, strict=True) if d.kept is not None]
    counts = {k: sum(d.decision == k for d in decisions) for k in ("accept", "edit", "reject")}
    print(f"  reviewer on {log.stem}: {counts}, add {len(adds)}")
    return VectorMap(tuple(element(c, g) for c, g in kept + adds), frame="map")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--style", default="unmarked")
    ap.add_argument("--tune", default="7000", help="seeds of the tuning drives")
    ap.add_argument("--test", default="8000,8001", help="seeds of the unseen drives")
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--samples", default="gt,cut,reviewer")
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--lr", type=float, default=3e-5)
    ap.add_argument("--sim-data", type=Path, help="a simulated cache mixed in (replay)")
    ap.add_argument("--repeat", type=int, default=1, help="the reviewed samples' repeat in the mix")
    ap.add_argument("--freeze-bn", action="store_true", help="TrainConfig.freeze_norm_stats")
    ap.add_argument("--wise", type=float, default=None,
                    help="also score the weight average ALPHA x fine-tune + (1 - ALPHA) x base")  # fmt: skip
    ap.add_argument("--work", type=Path, default=ROOT / "runs" / "review_diag")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    import torch

    from autolabel.model.shipped import shipped_model_path
    from autolabel.review_samples import ReviewedScene, build_review_cache
    from autolabel.train import finetune_config, train

    torch.set_num_threads(1)
    base = shipped_model_path("lidar")
    logs = args.work / "logs"
    tune = [rl.simulate(args.style, int(s), args.seconds, logs) for s in args.tune.split(",")]
    test = [rl.simulate(args.style, int(s), args.seconds, logs) for s in args.test.split(",")]
    rows = {
        "before": {"same": rl.per_frame_map(base, tune), "unseen": rl.per_frame_map(base, test)}
    }
    print(
        f"shipped: same drives {rows['before']['same']:.3f}, unseen {rows['before']['unseen']:.3f}"
    )
    tag = f"{args.style}-{args.tune.replace(',', '_')}"
    if args.sim_data is not None:
        tag += f"-sim{args.repeat}"
    if args.freeze_bn:
        tag += "-fbn"
    tag += f"-lr{args.lr:g}-b{args.batch}"
    for kind in args.samples.split(","):
        out = args.work / f"{tag}-{kind}-{args.steps}"
        scenes = [
            ReviewedScene(f"{log.stem}:v1:c1", log, reviewed_map(kind, log, base), 0)
            for log in tune
        ]
        t0 = time.perf_counter()
        data = build_review_cache(scenes, out / "cache")
        if args.sim_data is not None:
            data = out / "MIX.json"
            parts = [
                {"path": str(args.sim_data.resolve())},
                {"path": "cache", "repeat": args.repeat},
            ]
            data.write_text(json.dumps({"caches": parts}))
        cfg = finetune_config(base, data=data, out=out / "train", max_steps=args.steps,
                              batch_size=args.batch, lr=args.lr)  # fmt: skip
        cfg = dataclasses.replace(cfg, freeze_norm_stats=args.freeze_bn)
        result = train(cfg, resume=True)
        took = time.perf_counter() - t0
        models = {kind: result.model_path}
        if args.wise is not None:
            soup = out / f"wise{args.wise:g}.pt"
            subprocess.run([sys.executable, str(ROOT / "recipes" / "soup.py"), str(soup),
                            f"{result.model_path}={args.wise}", f"{base}={1 - args.wise}"],
                           check=True, stdout=subprocess.DEVNULL)  # fmt: skip
            models[f"{kind}+wise{args.wise:g}"] = soup
        for name, path in models.items():
            same, unseen = rl.per_frame_map(path, tune), rl.per_frame_map(path, test)
            rows[name] = {"same": same, "unseen": unseen, "seconds": round(took, 1)}
            print(f"{name:>9}: same drives {same:.3f}, unseen {unseen:.3f} "
                  f"({took:.0f} s samples + train)", flush=True)  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()},
                                         "rows": rows}, indent=2))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
