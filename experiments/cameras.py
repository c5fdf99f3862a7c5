"""Camera speed: render time per 6-camera frame, and camera BEV ms per keyframe.

1. Render: the nuScenes-like rig (autolabel.sim.camera) along a simulated drive through
   `--map` (clutter and 6 moving cars on, as `autolabel simulate --cameras` renders), one
   capture per 2 Hz keyframe pose; wall and CPU seconds per capture (6 images + JPEG).
2. Camera BEV: the same captures written to an MCAP log, read back, and the camera BEV of each
   keyframe (images within +-1 s, 6 cameras, 0.3 m grid 200 x 100); JPEG decode and the
   BEV (remap + accumulation) are timed apart.

    .venv/bin/python experiments/cameras.py [--map procedural:0] [--seconds 10] [--size 480x270]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from autolabel.camera_bev import CameraBevProjector, ImageWindow
from autolabel.grid import BevGrid
from autolabel.io import SceneLogReader
from autolabel.logs.simulated import write_simulated_log
from autolabel.maps import load_world
from autolabel.sim.camera import CameraSimulator, nuscenes_rig
from autolabel.sim.lidar import build_lidar
from autolabel.sim.scene_sim import iter_scene


def _render(world, rig, seconds: float, seed: int) -> list[tuple[float, float]]:
    sim = CameraSimulator(world, rig)
    rng = np.random.default_rng(seed)
    out = []
    scene = iter_scene(world, seconds=seconds, lidar=build_lidar("vlp32"), seed=seed)
    for k, (pose, _sweep, obstacles) in enumerate(scene):
        if k % 5:
            continue
        w0, c0 = time.perf_counter(), time.process_time()
        sim.capture(pose, obstacles=obstacles, rng=rng)
        out.append((time.perf_counter() - w0, time.process_time() - c0))
    return out


def _camera_bev(path: Path) -> tuple[list[float], list[float], list[float], list[float], int, int]:
    """Per keyframe: decode wall / CPU s, BEV wall / CPU s; images per keyframe, JPEG bytes."""
    with SceneLogReader(path) as r:
        proj = CameraBevProjector(BevGrid(), r.cameras)
        images = list(r.iter_images(decode=False))
        keyframes = sorted({i.timestamp_ns for i in images})
        decode_s, decode_cpu_s, bev_s, bev_cpu_s, n_used = [], [], [], [], []
        for kt in keyframes:
            t0, c0 = time.perf_counter(), time.process_time()
            window = ImageWindow(proj)
            sel = list(r.iter_images(start_ns=kt - 1_000_000_000, end_ns=kt + 1_000_000_001))
            for img in sel:
                window.push(img, r.pose_at(img.timestamp_ns))
            t1, c1 = time.perf_counter(), time.process_time()
            window.features_at(kt, r.pose_at(kt))
            t2, c2 = time.perf_counter(), time.process_time()
            decode_s.append(t1 - t0)
            decode_cpu_s.append(c1 - c0)
            bev_s.append(t2 - t1)
            bev_cpu_s.append(c2 - c1)
            n_used.append(len(sel))
    jpeg = sum(len(i.data) for i in images)
    return decode_s, decode_cpu_s, bev_s, bev_cpu_s, int(np.median(n_used)), jpeg


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--map", default="procedural:0")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--size", default="480x270")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.size.lower().split("x"))
    world = load_world(args.map, seed=args.seed)
    rig = nuscenes_rig(w, h)
    times = np.array(_render(world, rig, args.seconds, args.seed))
    print(
        f"render {args.map} {w}x{h} x {len(rig)} cameras: {len(times)} captures, "
        f"wall s per capture mean {times[:, 0].mean():.3f} / p95 {np.percentile(times[:, 0], 95):.3f}, "
        f"CPU s per capture mean {times[:, 1].mean():.3f} "
        f"(per camera image {times[:, 1].mean() / len(rig) * 1000:.0f} ms CPU)"
    )
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "cams.mcap"
        log = write_simulated_log(
            world, path, seconds=args.seconds, seed=args.seed, cameras=True, camera_size_px=(w, h)
        )
        size_mb = path.stat().st_size / 1e6
        decode_s, decode_cpu_s, bev_s, bev_cpu_s, n, jpeg_bytes = _camera_bev(path)
    print(
        f"log: {log.sweeps} sweeps, {log.images} images, {size_mb:.1f} MB in all, of which "
        f"JPEG {jpeg_bytes / 1e6:.1f} MB ({jpeg_bytes / max(log.images, 1) / 1e3:.1f} kB per image)"
    )
    print(
        f"camera BEV per keyframe ({n} images, 200x100 grid): decode+read "
        f"{np.mean(decode_s) * 1000:.1f} ms (CPU {np.mean(decode_cpu_s) * 1000:.1f} ms), remap+accumulate {np.mean(bev_s) * 1000:.1f} ms "
        f"(median {np.median(bev_s) * 1000:.1f} ms, CPU {np.mean(bev_cpu_s) * 1000:.1f} ms; "
        f"{len(bev_s)} keyframes)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
