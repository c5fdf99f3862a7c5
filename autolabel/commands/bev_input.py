"""How the commands that build inputs (datagen, label) build a keyframe's LiDAR input:
`--window S` (the sweeps within +-S seconds of it, BevConfig.window_s) and `--moving
drop|keep` (leave out the returns of objects that move through the window, or keep them,
BevConfig.drop_moving). The defaults are resolved when the command runs, so building the CLI
does not import the BEV code."""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from typing import TYPE_CHECKING

from autolabel.cli import UserError

if TYPE_CHECKING:
    from autolabel.bev import BevConfig


def add_bev_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--window",
        type=float,
        metavar="S",
        help="LiDAR sweeps within +-S seconds of each keyframe make its input "
        "(default: autolabel.bev.BevConfig's window_s, 2 s)",
    )
    p.add_argument(
        "--moving",
        choices=("drop", "keep"),
        help="leave out the LiDAR returns of objects that move through the window, or keep "
        "them (default: autolabel.bev.BevConfig's drop_moving)",
    )


def bev_config(args: argparse.Namespace) -> BevConfig:
    """BevConfig from --window and --moving (the default config without them); UserError
    names a bad window."""
    from autolabel.bev import BevConfig

    cfg = BevConfig()
    if args.window is not None:
        if not (math.isfinite(args.window) and 0 <= args.window <= 30):
            raise UserError(f"--window must be 0-30 seconds, got {args.window}")
        cfg = replace(cfg, window_s=float(args.window))
    if args.moving is not None:
        cfg = replace(cfg, drop_moving=args.moving == "drop")
    return cfg
