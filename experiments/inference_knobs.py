"""Per-frame Chamfer AP of one model under inference variants, from one forward pass per frame:
per-class score thresholds (which instances are vectorized and ranked) and a same-class mask
NMS (an instance dropped when it shares more than TAU of the smaller mask with a kept,
higher-scored one). Neither is in `predict`; this measures whether they would pay. Then a few
VectorizeOptions of the boundary rule (the curb splitting at junctions, the length below which
a curb piece scores less), at the default score threshold.

    .venv/bin/python experiments/inference_knobs.py --val data/cache/tune4 [--val ...] [--model CKPT]
        [--vectorize-only]

Choose on tuning caches (never the AV2 validation caches), then look at AV2 once.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
A, B = "0.5,1.0,1.5", "0.2,0.5,1.0"
THRESHOLDS = [
    (0.5, 0.5, 0.5),
    (0.3, 0.3, 0.5),
    (0.2, 0.2, 0.5),
    (0.1, 0.1, 0.5),
    (0.05, 0.05, 0.5),
    (0.1, 0.1, 0.3),
    (0.1, 0.3, 0.5),
    (0.3, 0.1, 0.5),
]
NMS = [0.8, 0.5, 0.3]
VECTORIZE = [
    {"boundary_nms_overlap": 0.0},
    {"boundary_nms_overlap": 0.8},
    {"boundary_nms_overlap": 0.5},
    {"boundary_nms_overlap": 0.3},
    {"split_at_junctions": False},
    {"boundary_full_score_m": 5.0},
    {"boundary_full_score_m": 10.0},
    {"boundary_full_score_m": 40.0},
]


def _nms(tile, tau: float):
    """Vectorize's mask_nms within each class of a tile (the instances keep their order)."""
    from autolabel.tracing.vectorize import mask_nms

    keep: list[int] = []
    for c in np.unique(tile.class_ids):
        idx = np.nonzero(tile.class_ids == c)[0]
        keep += [int(idx[i]) for i in mask_nms(tile.masks[idx], tile.scores[idx], tau)]
    return tile.subset(np.array(sorted(keep), int))


def _above(tile, thr: tuple[float, float, float]):
    k = np.array([i for i in range(len(tile)) if tile.scores[i] > thr[int(tile.class_ids[i])]], int)
    return tile.subset(k)


def val_arguments(description: str) -> argparse.ArgumentParser:
    """--val CACHE (repeatable), --model, --threads, --token: what the per-frame benches here take."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument(
        "--val", type=Path, action="append", required=True, help="sample cache (repeatable: pooled)"
    )
    ap.add_argument(
        "--model", type=Path, default=ROOT / "autolabel" / "assets" / "polymap_default.pt"
    )
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument(
        "--token",
        metavar="TEXT",
        help="only the keyframes whose token holds TEXT (one AV2 log: 3bffdcff)",
    )
    return ap


def load_val(args: argparse.Namespace):
    """The --val caches' samples (those whose token holds --token) and the --model: (loaded
    model, its VectorizeOptions, grid, samples); torch at --threads."""
    import torch

    from autolabel.dataset import iter_samples
    from autolabel.grid import BevGrid
    from autolabel.predict import load_checkpoint
    from autolabel.tracing.vectorize import options_for_boundary_mode

    torch.set_num_threads(args.threads)
    samples = [
        s for v in args.val for s in iter_samples(v) if not args.token or args.token in s.token
    ]
    if not samples:
        sys.exit(
            "no samples in the --val caches"
            + (f" with {args.token!r} in their token" if args.token else "")
        )
    loaded = load_checkpoint(args.model)
    options = options_for_boundary_mode(loaded.meta.get("boundary_mode"))
    return loaded, options, BevGrid(), samples


def predict_val(args: argparse.Namespace, score_threshold: float = 0.5):
    """One forward pass over the --val caches: (loaded model, its VectorizeOptions, grid,
    samples, TileInstances per sample)."""
    from autolabel.predict import predict_instances

    loaded, options, grid, samples = load_val(args)
    tiles = []
    for i in range(0, len(samples), 8):
        bev = np.stack([s.bev for s in samples[i : i + 8]])
        tiles += predict_instances(loaded.model, bev, score_threshold=score_threshold)
    return loaded, options, grid, samples, tiles


def ap_cells(pred: dict, gt: dict) -> str:
    """Chamfer AP of per-token predicted elements against the GT: mAP A, mAP B and the AP A
    per class, as the benches here print them."""
    from autolabel.metrics import chamfer_ap

    r = chamfer_ap(pred, gt, canonical_order=True).to_dict()
    c = r["class_ap"][A]
    return (
        f"{r['mAP'][A]:>8.3f}{r['mAP'][B]:>8.3f}   "
        f"{c['divider']:.3f} / {c['ped_crossing']:.3f} / {c['boundary']:.3f}"
    )


def main() -> int:
    ap = val_arguments(__doc__.split("\n")[0])
    ap.add_argument(
        "--vectorize-only",
        action="store_true",
        help="only the defaults and the VectorizeOptions variants (no thresholds, no mask NMS)",
    )
    args = ap.parse_args()

    from autolabel.tracing.vectorize import vectorize_instances

    # every instance above 0.05: the variants below only ever drop from these
    loaded, options, grid, samples, tiles = predict_val(args, score_threshold=0.05)
    gt = {s.token: list(s.elements) for s in samples}

    def score(variant, opts=options) -> str:
        pred = {
            s.token: vectorize_instances(
                t.masks, t.class_ids, t.scores, grid, options=opts, score_threshold=0.0
            )
            for s, t in zip(samples, variant, strict=True)
        }
        return ap_cells(pred, gt)

    print(f"model {loaded.version}, {len(samples)} keyframes of {' + '.join(map(str, args.val))}")
    print(f"{'variant':<36}{'mAP A':>8}{'mAP B':>8}   AP A divider / crossing / boundary")
    for thr in THRESHOLDS[:1] if args.vectorize_only else THRESHOLDS:
        print(
            f"{'score > ' + '/'.join(map(str, thr)) + ' (div/ped/bnd)':<36}{score([_above(t, thr) for t in tiles])}",
            flush=True,
        )
    for tau in [] if args.vectorize_only else NMS:
        print(
            f"{'score > 0.5, mask NMS ' + str(tau):<36}{score([_nms(_above(t, (0.5,) * 3), tau) for t in tiles])}",
            flush=True,
        )
    default = [_above(t, (0.5,) * 3) for t in tiles]
    for change in VECTORIZE:
        name = ", ".join(f"{k}={v}" for k, v in change.items())
        print(f"{name:<36}{score(default, replace(options, **change))}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
