"""`autolabel import av2 LOGDIR -o scene.mcap`: a real Argoverse 2 log as a scene log.

Real LiDAR sweeps and ego poses plus the GT map from the log's map archive
(autolabel/logs/av2.py; docs/SCENE_LOGS.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from autolabel.cli import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    sources = p.add_subparsers(dest="source", required=True, metavar="SOURCE")
    av2 = sources.add_parser("av2", help="an Argoverse 2 sensor-dataset log directory")
    av2.add_argument(
        "log_dir",
        type=Path,
        help="the log directory (map/, city_SE3_egovehicle.feather, sensors/lidar/)",
    )
    av2.add_argument("-o", "--out", type=Path, required=True, help="output scene log (.mcap)")
    av2.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from autolabel.logs.av2 import import_av2

    if args.source != "av2":  # argparse enforces the choice; kept for a future source
        raise UserError(f"unknown import source {args.source!r}")
    if not args.log_dir.is_dir():
        raise UserError(f"{args.log_dir}: not a directory")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    bar = tqdm(unit="sweep", disable=args.quiet, desc=args.log_dir.name[:8])

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    try:
        summary = import_av2(args.log_dir, args.out, progress=progress)
    finally:
        bar.close()
    print(
        f"{summary.path}: {summary.sweeps} sweeps, {summary.poses} poses, "
        f"{summary.gt_elements} GT elements"
        + (
            f" ({summary.skipped_sweeps} sweeps outside the pose range skipped)"
            if summary.skipped_sweeps
            else ""
        )
    )
    return 0
