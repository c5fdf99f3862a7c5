"""Reviewed samples against datagen's samples of the same drive, keyframe by keyframe: BEV input
(max abs difference), per-class mask IoU, and the ignore mask (share of cells, share of observed
cells it covers), for the reviewed map = the log's GT map, and = the GT cut to the observed area
as bench/review_loop.py's simulated reviewer adds it.

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python experiments/review_samples_vs_datagen.py \
        --style unmarked --seed 7000 [--seconds 15]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

import review_loop as rl  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--style", default="unmarked")
    ap.add_argument("--seed", type=int, default=7000)
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--work", type=Path, default=ROOT / "runs" / "review_diag")
    args = ap.parse_args()

    from autolabel.datagen import DatagenConfig, scene_samples
    from autolabel.elements import MapElement, VectorMap
    from autolabel.grid import CLASSES
    from autolabel.io.mcap_reader import SceneLogReader
    from autolabel.maps import load_world
    from autolabel.review_samples import ReviewedScene, reviewed_samples

    log = rl.simulate(args.style, args.seed, args.seconds, args.work / "logs")
    world = load_world(f"{args.style}:{args.seed}")
    datagen = {
        s.token.split("/")[-1]: s
        for s in scene_samples(world, seed=args.seed, cfg=DatagenConfig(seconds=args.seconds))
    }
    with SceneLogReader(log) as reader:
        gt = reader.gt_map()
    assert gt is not None
    cut = []
    for c, g in rl.gt_pieces(log, rl.observed_area(log)):
        pts = np.array(g.exterior.coords if g.geom_type == "Polygon" else g.coords)[:, :2]
        cut.append(MapElement(c, pts, 1.0, None))
    maps = {"gt": gt, "cut": VectorMap(tuple(cut), frame="map")}

    def union(s, c: int) -> np.ndarray:  # type: ignore[no-untyped-def]
        m = s.masks[s.class_ids == c]
        return m.any(0) if len(m) else np.zeros(s.bev.shape[1:], bool)

    for name, vm in maps.items():
        samples = reviewed_samples(ReviewedScene("s:v1:c1", log, vm, 0))
        iou: dict[int, list[float]] = {c: [] for c in range(len(CLASSES))}
        diff, ign, ign_obs = [], [], []
        for s in samples:
            d = datagen.get(s.token.split("/")[-1])
            if d is None:
                continue
            diff.append(float(np.abs(d.bev - s.bev).max()))
            for c in iou:
                a, b = union(d, c), union(s, c)
                if a.any() or b.any():
                    iou[c].append(float((a & b).sum() / (a | b).sum()))
            ignore = s.ignore if s.ignore is not None else np.zeros(s.bev.shape[1:], bool)
            observed = s.bev[7] > 0
            ign.append(float(ignore.mean()))
            ign_obs.append(float((ignore & observed).sum() / max(1, observed.sum())))
        print(f"{name}: {len(diff)} keyframes, BEV max abs diff {max(diff):.2g}, IoU "
              + ", ".join(f"{CLASSES[c]} {np.mean(v):.3f} (min {np.min(v):.2f})" for c, v in iou.items() if v)
              + f"; ignored {np.mean(ign):.2%} of cells, {np.mean(ign_obs):.2%} of observed ones")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
