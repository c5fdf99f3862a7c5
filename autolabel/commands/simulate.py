"""`autolabel simulate --map SPEC [--scenes N] [--seconds S] [--lidar vlp32|hdl64|av2]
[--cameras [--camera-size WxH] [--camera-hz HZ]] -o DIR`.

One MCAP scene log per scene (docs/SCENE_LOGS.md), named `<map>_s<seed>.mcap`. Scene k uses
seed `--seed + k` (drive, traffic, clutter, sensor noise). For `av2:LOGDIR` maps the drive
follows the log's recorded ego trajectory.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from autolabel.cli import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--map",
        required=True,
        help="procedural[:SEED] | urban[:SEED] | skewed[:SEED] | bikelane[:SEED] | sheared[:SEED] "
        "| unmarked[:SEED] | wide[:SEED] | lanelet2:PATH | av2:LOGDIR",
    )
    p.add_argument("--scenes", type=int, default=1, help="number of scenes (default 1)")
    p.add_argument("--seconds", type=float, default=20.0, help="seconds per scene (default 20)")
    p.add_argument("--lidar", default="vlp32", help="sensor preset: vlp32 | hdl64 | av2")
    p.add_argument("--seed", type=int, default=0, help="seed of the first scene (default 0)")
    p.add_argument("-o", "--out", type=Path, required=True, help="output directory")
    p.add_argument(
        "--cameras", action="store_true", help="also the 6-camera rig (JPEG images, off by default)"
    )
    p.add_argument("--camera-size", default="480x270", help="camera image WxH (default 480x270)")
    p.add_argument(
        "--camera-hz", type=float, default=2.0, help="camera frame rate, divides 10 (default 2)"
    )
    add_terrain_arguments(p)
    add_drive_arguments(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def add_terrain_arguments(p: argparse.ArgumentParser) -> None:
    """Terrain options (maps without a recorded ground), for simulate and datagen."""
    p.add_argument(
        "--terrain",
        action="store_true",
        help="off-road terrain (embankments, slopes) per scene on procedural and Lanelet2 maps",
    )
    p.add_argument(
        "--road-relief",
        type=float,
        default=0.0,
        metavar="M",
        help="with --terrain: relief under the road too, up to M metres (0.3-1 x M per scene)",
    )


def road_relief(args: argparse.Namespace) -> float:
    """--road-relief, checked against --terrain; UserError names a bad one."""
    if args.road_relief < 0 or (args.road_relief > 0 and not args.terrain):
        raise UserError(f"--road-relief must be >= 0 and needs --terrain, got {args.road_relief}")
    return float(args.road_relief)


def add_drive_arguments(p: argparse.ArgumentParser) -> None:
    """The ego drive's options (maps without a recorded trajectory), for simulate and datagen."""
    p.add_argument(
        "--speed",
        default="5:15",
        help="ego target speed range LOW:HIGH in m/s (default 5:15; the AV2 logs drive at 0-11)",
    )
    p.add_argument(
        "--stop-prob",
        type=float,
        default=0.0,
        help="chance that a drive comes to rest once on the way, for 2-8 s (default 0)",
    )


def drive_options(args: argparse.Namespace) -> dict:
    """{speed_mps, stop_prob} from add_drive_arguments' flags; UserError names a bad one."""
    m = re.fullmatch(r"\s*(\d+(?:\.\d*)?)\s*:\s*(\d+(?:\.\d*)?)\s*", args.speed)
    if not m or not 0 < float(m[1]) <= float(m[2]) <= 40:
        raise UserError(
            f"--speed must be LOW:HIGH m/s with 0 < LOW <= HIGH <= 40, got {args.speed!r}"
        )
    if not 0.0 <= args.stop_prob <= 1.0:
        raise UserError(f"--stop-prob must be in [0, 1], got {args.stop_prob}")
    return {"speed_mps": (float(m[1]), float(m[2])), "stop_prob": float(args.stop_prob)}


def parse_size(text: str) -> tuple[int, int]:
    """'480x270' -> (480, 270); UserError for anything else."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m or not (8 <= int(m[1]) <= 8192 and 8 <= int(m[2]) <= 8192):
        raise UserError(f"--camera-size must be WxH with 8..8192 pixels each, got {text!r}")
    return int(m[1]), int(m[2])


def scene_file_name(spec: str, seed: int) -> str:
    """A file-system-safe scene name from the map spec and the seed."""
    kind, _, arg = spec.partition(":")
    tail = Path(arg).stem if kind in ("lanelet2", "av2") else arg
    slug = re.sub(r"[^A-Za-z0-9]+", "-", f"{kind}-{tail}" if tail else kind).strip("-")
    return f"{slug}_s{seed:04d}"


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from autolabel.logs.simulated import write_simulated_log
    from autolabel.maps import load_world
    from autolabel.sim.lidar import LIDAR_PRESETS
    from autolabel.sim.scene_sim import SimConfig
    from autolabel.sim.terrain import TerrainConfig, with_terrain

    if args.scenes < 1:
        raise UserError(f"--scenes must be >= 1, got {args.scenes}")
    if not args.seconds > 0:
        raise UserError(f"--seconds must be positive, got {args.seconds}")
    if args.lidar not in LIDAR_PRESETS:
        raise UserError(f"unknown --lidar {args.lidar!r}; expected one of {sorted(LIDAR_PRESETS)}")
    size = parse_size(args.camera_size)
    every = round(10.0 / args.camera_hz) if args.camera_hz > 0 else 0
    if args.cameras and not (every >= 1 and abs(10.0 / every - args.camera_hz) < 1e-6):
        raise UserError(
            f"--camera-hz must divide the 10 Hz sweep rate (10, 5, 2, 1, ...), got {args.camera_hz}"
        )
    sim = SimConfig(**drive_options(args))
    relief = road_relief(args)
    terrain = TerrainConfig(road_relief_m=(0.3 * relief, relief))
    world = load_world(args.map, seed=args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    per_scene = int(args.seconds * 10) + 1  # the drive has a pose at both ends
    bar = tqdm(total=args.scenes * per_scene, unit="sweep", disable=args.quiet)
    try:
        for k in range(args.scenes):
            seed = args.seed + k
            name = scene_file_name(args.map, seed)
            bar.set_description(name)
            scene_world = with_terrain(world, seed=seed, cfg=terrain) if args.terrain else world
            log = write_simulated_log(
                scene_world,
                args.out / f"{name}.mcap",
                lidar_name=args.lidar,
                seconds=args.seconds,
                seed=seed,
                name=name,
                progress=lambda: bar.update(1),
                cameras=args.cameras,
                camera_hz=args.camera_hz,
                camera_size_px=size,
                sim=sim,
            )
            images = f", {log.images} images" if args.cameras else ""
            bar.write(
                f"{log.path}: {log.sweeps} sweeps, {log.points} points{images}, "
                f"{log.gt_elements} GT elements"
            )
    finally:
        bar.close()
    return 0
