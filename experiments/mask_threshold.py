"""Per-frame Chamfer AP of one model at other mask binarization thresholds: `predict` binarizes
each query's upsampled mask probability at 0.5 (Mask2Former) before scoring and tracing it;
here one threshold T for every class moves (`predict._scored(mask_threshold=T)`: the mask and
the score over it), from one forward pass per frame. Class AP depends on that class's instances
alone, so one row per T gives every class's curve.

    .venv/bin/python experiments/mask_threshold.py --val data/cache/tune4 [--val ...] [--model CKPT]

Choose on tuning caches (never the AV2 validation caches), then look at AV2 once. The fused
scene maps read the same binarised masks: judge a change on them too (recipes/candidate.sh).
docs/experiments/2026-12-22-decoder-depth.md: curbs at 0.3 gain per frame and lose in the fused Lanelet2 map.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from inference_knobs import ap_cells, load_val, val_arguments  # noqa: E402

THRESHOLDS = [0.2, 0.3, 0.4, 0.5, 0.6, 0.7]
SCORE_THRESHOLD = 0.5  # predict's default


def main() -> int:
    ap = val_arguments(__doc__.split("\n")[0])
    args = ap.parse_args()

    import torch

    from autolabel.predict import _queries, _scored  # the candidates, then their scoring
    from autolabel.tracing.vectorize import vectorize_instances

    loaded, options, grid, samples = load_val(args)
    queries = []
    with torch.no_grad():
        for i in range(0, len(samples), 8):
            bev = torch.from_numpy(np.stack([s.bev for s in samples[i : i + 8]])).float()
            pred = loaded.model.eval()(bev)[-1]
            # the scores below are <= the class probability: none under the floor can pass
            queries += _queries(pred, tuple(bev.shape[-2:]), class_floor=SCORE_THRESHOLD)
    gt = {s.token: list(s.elements) for s in samples}

    def score(t: float) -> str:
        pred = {}
        for s, q in zip(samples, queries, strict=True):
            tile = _scored(q, score_threshold=SCORE_THRESHOLD, min_mask_px=1, mask_threshold=t)
            pred[s.token] = vectorize_instances(
                tile.masks, tile.class_ids, tile.scores, grid, options=options, score_threshold=0.0
            )
        return ap_cells(pred, gt)

    print(f"model {loaded.version}, {len(samples)} keyframes of {' + '.join(map(str, args.val))}")
    print(f"{'variant':<36}{'mAP A':>8}{'mAP B':>8}   AP A divider / crossing / boundary")
    for t in THRESHOLDS:
        print(f"{'mask > ' + str(t):<36}{score(t)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
