"""The model choice shared by `serve` and `worker`: a checkpoint, the shipped model, or oracle."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_model_arguments(parser: argparse.ArgumentParser) -> None:
    """`--checkpoint` and `--oracle`, mutually exclusive; neither: the shipped model."""
    model = parser.add_mutually_exclusive_group()
    model.add_argument(
        "--checkpoint",
        type=Path,
        help="model checkpoint for every log (default: AUTOLABEL_CHECKPOINT, else the shipped "
        "model of the input setting each log feeds, as `autolabel label` picks it)",
    )
    model.add_argument(
        "--oracle",
        action="store_true",
        help="label from each log's own GT map instead of a model (pipeline checks; a log "
        "without a map fails; default: AUTOLABEL_ORACLE)",
    )
