"""A checkpoint with a deeper transformer decoder, grown from a trained one: the new layers are
copies of the old ones in order (layer i of the grown decoder is layer i mod L of the old), so a
decoder of one cycle over the 3 feature levels becomes two or three cycles of the same
refinement, and every other weight (backbone, pixel decoder, queries, heads, the BatchNorm
statistics) is the old model's. A start for `autolabel train --init OUT.pt`: a fine-tune that
can use the extra depth without learning the rest again (docs/experiments/2026-12-22-decoder-depth.md).

    .venv/bin/python experiments/grow_decoder.py IN.pt OUT.pt --layers 6

The grown model before any training is judged like any checkpoint (bench/accuracy.py --model).
"""

from __future__ import annotations

import argparse
import re
import sys
from dataclasses import replace
from pathlib import Path

# the decoder's per-layer module lists (autolabel/model/transformer_decoder.py)
LAYER_KEY = re.compile(r"^(decoder\.(?:cross|self_attn|ffn))\.(\d+)\.(.+)$")


def grow_state(state: dict, old_layers: int, new_layers: int) -> dict:
    """The state dict of the grown decoder: the old per-layer tensors repeated in order."""
    out = {k: v for k, v in state.items() if not LAYER_KEY.match(k)}
    per_layer = [
        (m.group(1), int(m.group(2)), m.group(3), v)
        for k, v in state.items()
        if (m := LAYER_KEY.match(k))
    ]
    if not per_layer:
        raise ValueError("no decoder layers found in the checkpoint's state dict")
    for i in range(new_layers):
        for head, j, rest, v in per_layer:
            if j == i % old_layers:
                out[f"{head}.{i}.{rest}"] = v.clone()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("src", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--layers", type=int, required=True, help="decoder layers of the grown model")
    args = ap.parse_args()

    from autolabel.model.checkpoint import read_checkpoint, save_checkpoint
    from autolabel.model.polymap import ModelConfig, build_model

    payload = read_checkpoint(args.src)
    cfg = ModelConfig.from_dict(payload["config"])
    if args.layers <= cfg.decoder_layers:
        sys.exit(
            f"--layers {args.layers} must exceed the checkpoint's {cfg.decoder_layers} decoder layers"
        )
    grown = replace(cfg, decoder_layers=args.layers)
    model = build_model(grown)
    model.load_state_dict(grow_state(payload["state_dict"], cfg.decoder_layers, args.layers))
    meta = dict(payload.get("meta", {}))
    meta["grown_from"] = f"{args.src} ({cfg.decoder_layers} -> {args.layers} decoder layers)"
    print(save_checkpoint(args.out, model, grown, meta=meta))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
