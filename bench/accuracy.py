"""Model accuracy: per-frame Chamfer AP and mask IoU on the Argoverse 2 validation
geometry (simulated LiDAR along the real trajectories; never trained on), the oracle ceiling
on the same frames, the model / oracle ratio, and the model on the real AV2 LiDAR log.

    .venv/bin/python bench/accuracy.py [--model CKPT ...] [--val data/cache/val_av2 ...] [--real-av2 LOGDIR] [--per-log]

Each model gets the channels it was trained on out of the validation cache (a fused cache from
`datagen --cameras` serves LiDAR, camera and fused models alike); with several --model flags a
summary table of all of them follows. The real AV2 log has no cameras: only LiDAR models run
on it.

The validation cache is made by
    autolabel datagen --map av2:LOGDIR ... --lidar av2 --seconds 30 --seed 900 -o data/cache/val_av2
Several --val caches are pooled into one set (their channels must agree): two simulations of
the same drives with different --seed values differ by ~0.02 in mAP (docs/experiments/2026-12-20-lidar-window-2s.md), and
pooling them averages part of that sensor noise out of a comparison.

Scored in the canonical vertex order (`chamfer_ap(canonical_order=True)`, as `autolabel train`
reports), the order of the figures in docs/MODEL.md; `autolabel eval` defaults to MapTR's.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SETS = ("0.5,1.0,1.5", "0.2,0.5,1.0")


def _table(title: str, ap: dict) -> None:
    print(f"\n{title}")
    print(f"{'class':<14}" + "".join(f"{'AP@{' + s + '}':>20}" for s in SETS))
    for cls in ap["class_ap"][SETS[0]]:
        print(f"{cls:<14}" + "".join(f"{ap['class_ap'][s][cls]:>20.3f}" for s in SETS))
    print(f"{'mAP':<14}" + "".join(f"{ap['mAP'][s]:>20.3f}" for s in SETS))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--model",
        type=Path,
        action="append",
        help="checkpoint (repeatable; default: the shipped model)",
    )
    ap.add_argument(
        "--val",
        type=Path,
        action="append",
        help="validation cache (repeatable: pooled; default data/cache/val_av2)",
    )
    ap.add_argument(
        "--real-av2",
        type=Path,
        default=ROOT.parent / "shared" / "data" / "av2" / "7fab2350-7eaf-3b7e-a39d-6937a4c1bede",
    )
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument(
        "--flip-tta",
        action="store_true",
        help="predict with the test-time flip (predict_instances(flip_tta=True))",
    )
    ap.add_argument("--json", type=Path, help="also write the figures here")
    ap.add_argument(
        "--per-log",
        action="store_true",
        help="also the model's mAP per source log / world (the token's first part)",
    )
    args = ap.parse_args()

    import torch

    from autolabel.datagen import cache_channels
    from autolabel.dataset import iter_samples
    from autolabel.grid import BevGrid
    from autolabel.metrics import chamfer_ap
    from autolabel.tracing.vectorize import vectorize_instances

    torch.set_num_threads(args.threads)
    grid = BevGrid()
    args.val = args.val or [ROOT / "data" / "cache" / "val_av2"]
    channels = {cache_channels(v) for v in args.val}
    if len(channels) > 1:
        sys.exit(f"the --val caches hold different input channels: {sorted(channels)}")
    args.channels = channels.pop()
    args.val_label = " + ".join(str(v) for v in args.val)
    samples = [s for v in args.val for s in iter_samples(v)]
    oracle = chamfer_ap(
        {
            s.token: vectorize_instances(s.masks, s.class_ids, np.ones(len(s.class_ids)), grid)
            for s in samples
        },
        {s.token: list(s.elements) for s in samples},
        canonical_order=True,  # as autolabel.train.evaluate, the model's side of the ratio
    ).to_dict()
    models = args.model or [ROOT / "autolabel" / "assets" / "polymap_default.pt"]
    results = [_one_model(path, samples, oracle, grid, args) for path in models]
    if len(results) > 1:
        print(f"\nsummary ({len(samples)} keyframes of {args.val_label})")
        print(
            f"{'model':<28}{'input':<8}"
            + "".join(f"{'mAP@{' + s + '}':>20}" for s in SETS)
            + f"{'ms/kf':>8}"
        )
        for r in results:
            print(
                f"{r['name']:<28}{r['input']:<8}"
                + "".join(f"{r['model']['chamfer_ap']['mAP'][s]:>20.3f}" for s in SETS)
                + f"{r['ms_per_keyframe']:>8.0f}"
            )
    if args.json:
        args.json.write_text(json.dumps(results if len(results) > 1 else results[0], indent=2))
    return 0


def _one_model(path: Path, samples: list, oracle: dict, grid, args: argparse.Namespace) -> dict:
    from autolabel.dataset import select_channels
    from autolabel.model_input import channel_indices, model_input_kind
    from autolabel.predict import load_checkpoint
    from autolabel.tracing.vectorize import options_for_boundary_mode
    from autolabel.train import evaluate

    loaded = load_checkpoint(path)
    kind = model_input_kind(loaded.config.in_channels, loaded.meta)
    samples = select_channels(samples, channel_indices(args.channels, kind))
    mode = loaded.meta.get("boundary_mode", "polygon")
    print(
        f"\nmodel {path} version {loaded.version} ({kind} input, {mode} boundary masks); {len(samples)} validation keyframes from {args.val_label}"
    )
    t0 = time.perf_counter()
    options = options_for_boundary_mode(loaded.meta.get("boundary_mode"))
    res = evaluate(loaded.model, samples, grid, options=options, flip_tta=args.flip_tta)
    dt = time.perf_counter() - t0
    _table("model, per frame (AV2 validation geometry, simulated sensors)", res["chamfer_ap"])
    print("mask IoU: " + ", ".join(f"{k} {v:.3f}" for k, v in res["iou"].items() if v is not None))
    _table("oracle ceiling (GT masks -> vectorization), same frames", oracle)
    ratio = {s: res["chamfer_ap"]["mAP"][s] / oracle["mAP"][s] for s in SETS}
    print("\nmodel / oracle mAP: " + ", ".join(f"{{{s}}} {r:.3f}" for s, r in ratio.items()))
    print(
        f"evaluation time {dt:.1f} s ({1000 * dt / len(samples):.0f} ms per keyframe incl. vectorization)"
    )
    per_log = (
        _per_log(loaded.model, samples, grid, options, args.flip_tta) if args.per_log else None
    )

    out = {
        "name": path.parent.name if path.name == "model.pt" else path.name,
        "input": kind,
        "model_version": loaded.version,
        "val": args.val_label,
        "num_frames": len(samples),
        "model": res,
        "oracle": oracle,
        "ratio": ratio,
        "ms_per_keyframe": 1000 * dt / len(samples),
    }
    if per_log is not None:
        out["per_log"] = per_log
    if kind != "lidar":
        print("real AV2 log: skipped (it has no camera images)")
    elif args.real_av2.is_dir():
        from autolabel.logs.av2 import import_av2
        from autolabel.pipeline import LabelConfig, label_scene

        with tempfile.TemporaryDirectory() as tmp:
            log = Path(tmp) / "av2_real.mcap"
            import_av2(args.real_av2, log)
            real = label_scene(
                log, model=loaded, config=LabelConfig(write_recording=False), out_dir=None
            )
        s = real.summary
        print(
            f"\nreal AV2 LiDAR ({args.real_av2.name[:8]}): {s['keyframes']} keyframe(s), counts {s['counts']}"
        )
        if "per_frame" in s:
            _table("model on the real AV2 sweeps, per frame", s["per_frame"])
        out["real_av2"] = {k: s[k] for k in ("keyframes", "counts", "per_frame") if k in s}
    return out


def _per_log(model, samples: list, grid, options, flip_tta: bool) -> dict:
    """The model's figures on each source's keyframes apart (an AV2 log, a simulated world)."""
    from autolabel.metrics import AP_ROW_LEGEND, ap_row_cells
    from autolabel.train import evaluate

    groups: dict[str, list] = {}
    for s in samples:
        groups.setdefault(s.token.split("/")[0], []).append(s)
    print(
        f"\nper log{'':<34}{'frames':>7}"
        + "".join(f"{'mAP@{' + s + '}':>20}" for s in SETS)
        + "   AP divider / crossing / boundary {"
        + SETS[0]
        + "}"
    )
    out = {}
    lacking = False
    for name, group in sorted(groups.items()):
        res = evaluate(model, group, grid, options=options, flip_tta=flip_tta)["chamfer_ap"]
        maps, cls = ap_row_cells(res, SETS)
        lacking |= "*" in maps[0]
        print(f"{name[:41]:<41}{len(group):>7}" + "".join(f"{m:>21}" for m in maps) + "  " + cls)
        out[name] = {
            "num_frames": len(group),
            "mAP": res["mAP"],
            "mAP_classes_with_gt": res["mAP_classes_with_gt"],
            "class_ap": res["class_ap"],
            "counts": res["counts"],
        }
    if lacking:
        print(AP_ROW_LEGEND)
    return out


if __name__ == "__main__":
    sys.exit(main())
