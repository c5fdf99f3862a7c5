"""Figures of the map sources for docs/MAPS.md: class counts and lengths, load times.

.venv/bin/python experiments/maps_figures.py [--shared ../shared/data] [--seeds 20]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from autolabel.grid import CLASSES
from autolabel.maps import load_world
from autolabel.maps.lanelet2 import way_stats


def _row(name: str, world, seconds: float) -> str:
    counts = world.gt.counts()
    lengths = {
        c: sum(e.length_m() for e in world.gt.of_class(i)) / 1000 for i, c in enumerate(CLASSES)
    }
    linked = sum(1 for v in world.successors.values() if v)
    return (
        f"| {name} | "
        + " | ".join(f"{counts[c]} / {lengths[c]:.2f}" for c in CLASSES)
        + f" | {len(world.lanes)} ({linked} with successors) | {len(world.obstacles)} | {seconds:.2f} |"
    )


def _av2_frame_stats(log: Path) -> None:
    import json

    from autolabel.maps.av2 import CityToLocal, find_log_files
    from autolabel.maps.geometry import dedupe_polylines, merge_polylines

    files = find_log_files(log)
    segs = json.loads(files.map_json.read_text())["lane_segments"].values()
    marked = [
        np.array([[p["x"], p["y"]] for p in s[side + "_lane_boundary"]])
        for s in segs
        for side in ("left", "right")
        if s[side + "_lane_mark_type"] != "NONE"
    ]
    keep = dedupe_polylines(marked)
    joined = merge_polylines([marked[i] for i in keep])
    proj = CityToLocal(files.city)
    xy = np.vstack(marked)
    shift = np.linalg.norm(proj(xy) - xy, axis=1)
    conv = np.degrees(proj.heading_offset_rad(xy)).mean()
    dist = np.linalg.norm(xy, axis=1).mean() / 1000
    print(
        f"  {log.name[:8]} {files.city}: {len(marked)} / {len(keep)} / {len(joined)}; "
        f"shift {shift.min():.1f}-{shift.max():.1f} m, convergence {conv:.3f} deg, {dist:.2f} km from origin"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument(
        "--shared", default=str(Path(__file__).resolve().parents[2] / "shared" / "data")
    )
    ap.add_argument("--seeds", type=int, default=20)
    args = ap.parse_args()
    shared = Path(args.shared)
    print(
        "| map | divider n / km | ped_crossing n / km (perimeter) | boundary n / km | lanes | obstacles | load s |"
    )
    print("|---|---|---|---|---|---|---|")
    if shared.is_dir():
        osm = shared / "lanelet2" / "mapping_example.osm"
        t = time.perf_counter()
        w = load_world(f"lanelet2:{osm}@49.0,8.4")
        print(_row("lanelet2 Karlsruhe", w, time.perf_counter() - t))
        for log in sorted((shared / "av2").iterdir()):
            t = time.perf_counter()
            w = load_world(f"av2:{log}")
            print(_row(f"av2 {log.name[:8]}", w, time.perf_counter() - t))
    seconds, cpu, worlds = [], [], []
    for seed in range(args.seeds):
        t, c = time.perf_counter(), time.process_time()
        worlds.append(load_world(f"procedural:{seed}"))
        seconds.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    for seed in range(min(3, args.seeds)):
        print(_row(f"procedural:{seed}", worlds[seed], seconds[seed]))
    counts = np.array([[w.gt.counts()[c] for c in CLASSES] for w in worlds])
    print(
        f"\nprocedural seeds 0..{args.seeds - 1}: per world divider/crossing/boundary counts "
        f"mean {counts.mean(0).round(1).tolist()}, min {counts.min(0).tolist()}, max {counts.max(0).tolist()}; "
        f"generation wall {np.mean(seconds):.3f} s mean, {np.max(seconds):.3f} s max; "
        f"CPU {np.mean(cpu):.3f} s mean, {np.median(cpu):.3f} s median"
    )
    if shared.is_dir():
        print("\nAV2 marked boundaries (raw / deduplicated / joined), city -> local frame:")
        for log in sorted((shared / "av2").iterdir()):
            _av2_frame_stats(log)
        st = way_stats(shared / "lanelet2" / "mapping_example.osm")
        print("\nLanelet2 way types (count, km):")
        for kind in (
            "curbstone",
            "road_border",
            "line_thin",
            "line_thick",
            "zebra_marking",
            "pedestrian_marking",
            "stop_line",
        ):
            n, m = st.get(kind, (0, 0.0))
            print(f"  {kind}: {n} ways, {m / 1000:.3f} km")


if __name__ == "__main__":
    main()
