"""The two vertex orders of `autolabel eval` on random crossings in MapTR's format.

Each frame holds 1-3 GT crossings (rotated 3-6 x 8-15 m rectangles) and a noisy copy of ~85%
of them (Gaussian noise per vertex) plus the odd false positive; every ring, GT and prediction,
is written from a random corner, as writers do. The files are scored by `autolabel eval` as
written (MapTR's order, the default) and with `--canonical-order`:

    .venv/bin/python experiments/eval_vertex_order.py [--frames 30] [--seed 3] [--noise 1.0]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from autolabel.elements import MapElement
from autolabel.grid import PED_CROSSING
from autolabel.maptr_format import write_results


def _ring(rng: np.random.Generator) -> np.ndarray:
    w, h, a = rng.uniform(3, 6), rng.uniform(8, 15), rng.uniform(0, np.pi)
    box = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return box @ rot.T + rng.uniform([-25, -10], [25, 10])


def make_case(frames: int, seed: int, noise_m: float) -> tuple[dict, dict]:
    rng = np.random.default_rng(seed)
    gt: dict[str, list[MapElement]] = {}
    pred: dict[str, list[MapElement]] = {}
    for f in range(frames):
        g, p = [], []
        for _ in range(int(rng.integers(1, 4))):
            ring = _ring(rng)
            g.append(MapElement(PED_CROSSING, np.roll(ring, -int(rng.integers(4)), axis=0)))
            if rng.random() < 0.85:
                noisy = ring + rng.normal(0, noise_m, ring.shape)
                start = -int(rng.integers(4))
                p.append(
                    MapElement(PED_CROSSING, np.roll(noisy, start, axis=0), score=rng.random())
                )
        if rng.random() < 0.3:
            fp = rng.uniform([-25, -10], [25, 10]) + np.array([[0, 0], [4, 0], [4, 10], [0, 10.0]])
            p.append(MapElement(PED_CROSSING, fp, score=float(rng.random())))
        gt[f"f{f}"], pred[f"f{f}"] = g, p
    return pred, gt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--noise", type=float, default=1.0, help="vertex noise sigma, metres")
    args = ap.parse_args()
    pred, gt = make_case(args.frames, args.seed, args.noise)
    with tempfile.TemporaryDirectory() as tmp:
        write_results(Path(tmp) / "pred.json", pred, with_scores=True)
        write_results(Path(tmp) / "gt.json", gt, with_scores=False)
        base = [sys.executable, "-m", "autolabel.cli", "eval", "--json"]
        base += ["--pred", f"{tmp}/pred.json", "--gt", f"{tmp}/gt.json"]
        base += ["--thresholds", "0.5,1.0,1.5"]
        print(f"{args.frames} frames, seed {args.seed}, vertex noise {args.noise} m")
        print(f"{'order':<22}{'AP@0.5':>8}{'AP@1.0':>8}{'AP@1.5':>8}{'AP':>8}")
        for name, extra in (("as written (MapTR)", []), ("canonical", ["--canonical-order"])):
            out = subprocess.run(base + extra, capture_output=True, text=True, check=True)
            report = json.loads(out.stdout)
            per = report["ap"]["ped_crossing"]
            cls = report["class_ap"]["0.5,1.0,1.5"]["ped_crossing"]
            print(
                f"{name:<22}"
                + "".join(f"{per[t]:>8.3f}" for t in ("0.5", "1.0", "1.5"))
                + f"{cls:>8.3f}"
            )


if __name__ == "__main__":
    main()
