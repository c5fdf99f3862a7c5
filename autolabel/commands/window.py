"""`--window S`: the LiDAR sweeps within +-S seconds of each keyframe make its BEV input
(BevConfig.window_s), for the commands that build inputs (datagen, label). The default is
resolved when the command runs, so building the CLI does not import the BEV code."""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING

from autolabel.cli import UserError

if TYPE_CHECKING:
    from autolabel.bev import BevConfig


def add_window_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--window",
        type=float,
        metavar="S",
        help="LiDAR sweeps within +-S seconds of each keyframe make its input "
        "(default: autolabel.bev.BevConfig's window_s, 2 s since session 15)",
    )


def bev_config(args: argparse.Namespace) -> BevConfig:
    """BevConfig from --window (the default config without it); UserError names a bad one."""
    from autolabel.bev import BevConfig

    if args.window is None:
        return BevConfig()
    if not (math.isfinite(args.window) and 0 <= args.window <= 30):
        raise UserError(f"--window must be 0-30 seconds, got {args.window}")
    return BevConfig(window_s=float(args.window))
