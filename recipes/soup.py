"""Average checkpoints of one architecture into one ("model soup"; WiSE-FT when one of them is
the model the others were fine-tuned from). Floating-point tensors (weights and BatchNorm
running statistics) are averaged in float64; integer ones (BatchNorm's batch counters) are
taken from the first checkpoint. Its meta is kept, with meta["soup"] naming the parts.

    .venv/bin/python recipes/soup.py OUT.pt CKPT[=WEIGHT] CKPT[=WEIGHT] ...

Weights default to 1 and are normalised to sum to 1. Evaluate the result with
bench/accuracy.py --model OUT.pt. docs/experiments/2026-12-18-averaging-fine-tunes.md has what it gave.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("parts", nargs="+", help="CKPT or CKPT=WEIGHT")
    args = ap.parse_args()

    from autolabel.model.checkpoint import read_checkpoint, save_checkpoint
    from autolabel.model.polymap import ModelConfig, build_model

    paths, weights = [], []
    for spec in args.parts:
        path, _, w = spec.partition("=")
        paths.append(path)
        weights.append(float(w) if w else 1.0)
    if len(paths) < 2 or min(weights) < 0 or sum(weights) <= 0:
        sys.exit("give two or more checkpoints with non-negative weights that do not sum to 0")
    weights = [w / sum(weights) for w in weights]
    payloads = [read_checkpoint(p) for p in paths]
    if any(p["config"] != payloads[0]["config"] for p in payloads[1:]):
        sys.exit("the checkpoints have different model configs: they cannot be averaged")
    cfg = ModelConfig.from_dict(payloads[0]["config"])
    state = {}
    for name, t in payloads[0]["state_dict"].items():
        if t.is_floating_point():
            state[name] = sum(
                w * p["state_dict"][name].double() for w, p in zip(weights, payloads, strict=True)
            ).to(t.dtype)
        else:
            state[name] = t.clone()
    model = build_model(cfg)
    model.load_state_dict(state)
    meta = dict(payloads[0].get("meta", {}))
    meta["soup"] = [f"{p}={w:.4f}" for p, w in zip(paths, weights, strict=True)]
    print(save_checkpoint(args.out, model, cfg, meta=meta))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
