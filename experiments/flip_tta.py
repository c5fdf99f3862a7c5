"""Per-frame Chamfer AP of one model with and without the test-time flip
(`predict_instances(flip_tta=True)`): the tile and its y-mirror, their queries paired by mask
IoU and averaged (`predict._merge_flipped`). One forward pass per frame and orientation; the
merge rule's two knobs (the IoU that pairs two queries, the factor on the class probability of
a query the other pass did not find) are varied on the same passes.

    .venv/bin/python experiments/flip_tta.py --val data/cache/tune4 [--val ...] [--model CKPT]

Choose on tuning caches (never the AV2 validation caches), then look at AV2 once.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from inference_knobs import ap_cells, load_val, val_arguments

# (min_iou, unmatched)
MERGES = [(iou, u) for iou in (0.3, 0.5) for u in (0.5, 0.75, 1.0)]


def main() -> int:
    args = val_arguments(__doc__.split("\n")[0]).parse_args()

    import torch

    from autolabel.predict import _TTA_CLASS_FLOOR, _flip_passes, _merge_flipped, _scored
    from autolabel.tracing.vectorize import vectorize_instances

    loaded, options, grid, samples = load_val(args)
    model = loaded.model.eval()
    plain, mirrored = [], []
    t0 = time.perf_counter()
    with torch.no_grad():
        for i in range(0, len(samples), 8):
            x = torch.as_tensor(np.stack([s.bev for s in samples[i : i + 8]]))
            size = (int(x.shape[-2]), int(x.shape[-1]))
            a, b = _flip_passes(model, x, model(x)[-1], size, class_floor=_TTA_CLASS_FLOOR)
            plain += a
            mirrored += b
    print(f"model {loaded.version}, {len(samples)} keyframes of {' + '.join(map(str, args.val))}")
    print(f"two forward passes per keyframe: {time.perf_counter() - t0:.1f} s")
    gt = {s.token: list(s.elements) for s in samples}

    def score(queries) -> str:
        pred = {}
        for s, q in zip(samples, queries, strict=True):
            t = _scored(q, score_threshold=0.5, min_mask_px=1)
            pred[s.token] = vectorize_instances(
                t.masks, t.class_ids, t.scores, grid, options=options, score_threshold=0.5
            )
        return ap_cells(pred, gt)

    print(f"{'variant':<40}{'mAP A':>8}{'mAP B':>8}   AP A divider / crossing / boundary")
    print(f"{'the tile (no flip, the default)':<40}{score(plain)}", flush=True)
    print(f"{'its mirror alone':<40}{score(mirrored)}", flush=True)
    for min_iou, unmatched in MERGES:
        merged = [
            _merge_flipped(a, b, min_iou=min_iou, unmatched=unmatched)
            for a, b in zip(plain, mirrored, strict=True)
        ]
        name = f"flip, pair IoU >= {min_iou}, unmatched x {unmatched}"
        print(f"{name:<40}{score(merged)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
