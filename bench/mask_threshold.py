"""Per-frame Chamfer AP of one model at other mask binarization thresholds: `predict` binarizes
each query's upsampled mask probability at 0.5 (Mask2Former) before scoring and tracing it;
here one threshold T for every class moves, from one forward pass per frame. Class AP depends
on that class's instances alone, so one row per T gives every class's curve. Two ways: the mask
traced at T with the score still taken over the 0.5 mask ("mask"), and both at T ("mask+score").

    .venv/bin/python bench/mask_threshold.py --val data/cache/tune4 [--val ...] [--model CKPT]

Choose on tuning caches (never the AV2 validation caches), then look at AV2 once. The fused
scene maps read the same binarised masks: judge a change on them too (bench/candidate.sh).
Session 27 (docs/MODEL.md): curbs at 0.3 gain per frame and lose in the fused Lanelet2 map.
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

    from autolabel.predict import _queries  # the candidates before scoring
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

    def score(t: float, score_at_t: bool) -> str:
        pred = {}
        for s, q in zip(samples, queries, strict=True):
            binary = q.prob > t
            at = binary if score_at_t else q.prob > 0.5
            mask_score = (q.prob * at).flatten(1).sum(-1) / (at.flatten(1).sum(-1) + 1e-6)
            sc = q.class_prob * mask_score
            ok = (sc > SCORE_THRESHOLD) & (binary.flatten(1).sum(-1) >= 1)
            order = torch.argsort(sc[ok], descending=True)
            pred[s.token] = vectorize_instances(
                binary[ok][order].numpy(),
                q.class_ids[ok][order].numpy().astype(np.int64),
                sc[ok][order].numpy().astype(np.float32),
                grid,
                options=options,
                score_threshold=0.0,
            )
        return ap_cells(pred, gt)

    print(f"model {loaded.version}, {len(samples)} keyframes of {' + '.join(map(str, args.val))}")
    print(f"{'variant':<36}{'mAP A':>8}{'mAP B':>8}   AP A divider / crossing / boundary")
    for t in THRESHOLDS:
        for score_at_t in (False, True):
            if t == 0.5 and score_at_t:
                continue  # the same as the row before
            name = f"{'mask+score' if score_at_t else 'mask'} > {t}"
            print(f"{name:<36}{score(t, score_at_t)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
