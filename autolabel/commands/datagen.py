"""`autolabel datagen --map SPEC [--map SPEC ...] --scenes N -o CACHE_DIR`: simulated training data.

Each scene is a simulated drive through the named map; each of its keyframes becomes one
training sample (BEV input + Algorithm 1 GT masks), one shard per scene. Existing shards are
kept, so an interrupted run resumes where it stopped. With `--cameras` the 6-camera rig is
simulated too and each input is LiDAR + camera BEV (13 channels, docs/CAMERAS.md); the cache's
channel names are in CACHE_DIR/channels.json. With `--window-range MIN MAX` every keyframe's
LiDAR window is drawn from that range (datagen.WindowRange), instead of one `--window` for all.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from autolabel.cli import UserError
from autolabel.commands.bev_input import add_bev_arguments, bev_config
from autolabel.commands.simulate import (
    add_drive_arguments,
    add_terrain_arguments,
    drive_options,
    road_relief,
)

if TYPE_CHECKING:
    from autolabel.datagen import WindowRange


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--map",
        action="append",
        required=True,
        dest="maps",
        help="procedural[:SEED] | procedural:A-B (a seed range) | urban[:SEED] | urban:A-B "
        "| skewed[:SEED] | skewed:A-B | bikelane[:SEED] | bikelane:A-B | sheared[:SEED] "
        "| sheared:A-B | unmarked[:SEED] | unmarked:A-B | wide[:SEED] | wide:A-B | lanelet2:PATH "
        "| av2:LOGDIR; repeatable",
    )
    p.add_argument("--scenes", type=int, default=1, help="scenes per map")
    p.add_argument("--seconds", type=float, default=20.0, help="seconds per scene")
    p.add_argument("--lidar", default="vlp32", help="vlp32 | hdl64 | av2")
    p.add_argument("--seed", type=int, default=0, help="base seed of the drives")
    p.add_argument("--boundary-mode", choices=("polygon", "polyline"), default="polygon")
    p.add_argument(
        "--cameras",
        action="store_true",
        help="also simulate the 6-camera rig: inputs are LiDAR + camera BEV (13 channels)",
    )
    p.add_argument("--camera-hz", type=float, default=2.0, help="camera rate (divides 10 Hz)")
    p.add_argument(
        "--camera-size",
        default="480x270",
        help="camera image size WIDTHxHEIGHT (with --cameras)",
    )
    add_terrain_arguments(p)
    add_drive_arguments(p)
    add_bev_arguments(p)
    p.add_argument(
        "--window-range",
        nargs=2,
        type=float,
        metavar=("MIN", "MAX"),
        help="draw each keyframe's LiDAR window (+-S s) from MIN-MAX seconds, 0 = one sweep: "
        "a quarter of keyframes 1-5 sweeps, a quarter MAX, the rest log-uniform between "
        "(datagen.WindowRange); instead of --window",
    )
    p.add_argument("-o", "--out", type=Path, required=True, help="cache directory")
    p.add_argument(
        "--jobs", type=int, default=1, help="scenes simulated at once, one process each (default 1)"
    )
    p.add_argument("--quiet", action="store_true")


def _expand(spec: str) -> list[str]:
    from autolabel.maps import GENERATED_KINDS  # here: the CLI's import stays light (no scipy)

    kind, _, arg = spec.partition(":")
    if kind in GENERATED_KINDS and "-" in arg:
        lo, _, hi = arg.partition("-")
        if not (lo.isdigit() and hi.isdigit() and int(lo) <= int(hi)):
            raise ValueError(f"bad seed range in {spec!r}: expected {kind}:A-B with A <= B")
        return [f"{kind}:{s}" for s in range(int(lo), int(hi) + 1)]
    return [spec]


def _size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    if not (sep and w.isdigit() and h.isdigit() and int(w) > 0 and int(h) > 0):
        raise ValueError(f"bad --camera-size {text!r}: expected WIDTHxHEIGHT, e.g. 480x270")
    return int(w), int(h)


def _window_range(args: argparse.Namespace) -> WindowRange | None:
    """The --window-range, UserError naming a bad one or one given with --window."""
    from autolabel.datagen import WindowRange

    if args.window_range is None:
        return None
    if args.window is not None:
        raise UserError("give --window S or --window-range MIN MAX, not both")
    lo, hi = args.window_range
    try:
        return WindowRange(lo, hi)
    except ValueError as exc:
        raise UserError(f"--window-range: {exc}") from None


def run(args: argparse.Namespace) -> int:
    from autolabel.datagen import DatagenConfig, build_cache
    from autolabel.maps import load_world

    if args.jobs < 1:
        raise UserError(f"--jobs must be >= 1, got {args.jobs}")
    window_range = _window_range(args)
    bev = bev_config(args)
    if window_range is not None:
        if args.cameras:
            raise UserError("--window-range is for LiDAR caches, not with --cameras")
        bev = replace(bev, window_s=window_range.max_s)  # the sweeps buffered
    specs = [s for spec in args.maps for s in _expand(spec)]
    worlds = [(spec, load_world(spec)) for spec in specs]
    cfg = DatagenConfig(
        bev=bev,
        window_range=window_range,
        seconds=args.seconds,
        lidar=args.lidar,
        boundary_mode=args.boundary_mode,
        cameras=args.cameras,
        camera_hz=args.camera_hz,
        camera_size_px=_size(args.camera_size),
        terrain=args.terrain,
        road_relief_m=road_relief(args),
        **drive_options(args),
    )
    paths = build_cache(
        worlds,
        args.out,
        scenes_per_world=args.scenes,
        cfg=cfg,
        base_seed=args.seed,
        progress=not args.quiet,
        jobs=args.jobs,
    )
    print(f"{len(paths)} shards of {len(cfg.channels)}-channel samples in {args.out}")
    return 0
