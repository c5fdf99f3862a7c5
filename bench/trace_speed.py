"""Tracing speed per instance mask: our Potrace, the `potrace` program, OpenCV contours.

Same corpus for all (tests/helpers/potrace_corpus.py: 200 x 100 frame masks), in one run:
- ours: trace_bitmap + flatten (first JIT compile excluded: one warm-up call);
- potrace program, end to end: subprocess start + PBM in + SVG out + our SVG parsing;
- potrace program, without process start-up: one process traces a PBM holding all masks
  stacked (each separated by white rows), total time divided by the number of masks, minus
  the start-up of the same program on a 1 x 1 bitmap;
- OpenCV: findContours (RETR_CCOMP, CHAIN_APPROX_NONE) + approxPolyDP (0.5 px).
Also prints the agreement with the program (same segments, control points within 0.5 px).
With --frames N: whole frames through `vectorize_instances` (Algorithm 2 with the frame-level
junction split, pinch merge and de-duplication), per backend, median and p95 over N frames of
Algorithm 1 GT masks (0.3 m/px, 200 x 100) cut from Argoverse 2, Lanelet2 and procedural maps
(bench/oracle.py's patches, N/3 per source; sources without data are skipped).

    .venv/bin/python bench/trace_speed.py [--repeat 5] [--stress 300]
    .venv/bin/python bench/trace_speed.py --frames 30 [--repeat 3]    # whole frames only
    .venv/bin/python bench/trace_speed.py --frames 30 --elements-out /tmp/a.npz   # at commit A
    .venv/bin/python bench/trace_speed.py --frames 30 --elements-ref /tmp/a.npz   # at commit B
The last pair checks that a speed-up changed no output: every element of every frame, both
backends, bit for bit (run the same script against both trees, e.g. PYTHONPATH=<old tree>).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from autolabel.tracing.potrace import flatten, trace_bitmap

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root, for tests.helpers
from tests.helpers.potrace_corpus import mask_corpus  # noqa: E402
from tests.helpers.potrace_oracle import compare, potrace_available, run_potrace, to_pbm  # noqa: E402


def _times_ms(fn, masks: list[np.ndarray], repeat: int) -> np.ndarray:
    out = []
    for m in masks:
        best = np.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            fn(m)
            best = min(best, time.perf_counter() - t0)
        out.append(best * 1e3)
    return np.array(out)


def _ours(m: np.ndarray) -> None:
    for p in trace_bitmap(m):
        flatten(p, tolerance_px=0.1)


def _opencv(m: np.ndarray) -> None:
    contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    for c in contours:
        cv2.approxPolyDP(c, 0.5, True)


def _potrace_batch_ms(masks: list[np.ndarray], repeat: int) -> float:
    """Per-mask time inside one potrace process (start-up subtracted)."""
    gap = np.zeros((4, masks[0].shape[1]), bool)
    stacked = np.vstack([x for m in masks for x in (m, gap)])
    tiny = to_pbm(np.zeros((1, 1), bool))
    args = ["potrace", "-b", "svg", "-u", "1000", "-o", "-", "-"]

    def run(data: bytes) -> float:
        best = np.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            subprocess.run(args, input=data, capture_output=True, check=True)
            best = min(best, time.perf_counter() - t0)
        return best * 1e3

    return (run(to_pbm(stacked)) - run(tiny)) / len(masks)


def frame_corpus(n: int, resolution_m: float = 0.3) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(token, masks [K, H, W], class_ids [K]) of n GT frames, n/3 per source (seeded)."""
    from oracle import iter_patches

    from autolabel.elements import clip_to_patch
    from autolabel.grid import BevGrid
    from autolabel.raster import rasterize_instances

    grid = BevGrid().with_resolution(resolution_m)
    per = max(n // 3, 1)
    out = []
    for patch in iter_patches(["av2", "lanelet2", "procedural"], max_patches=per, seed=0):
        r = rasterize_instances(clip_to_patch(patch.world.gt, patch.pose, grid), grid)
        out.append((patch.token, r.masks, r.class_ids))
    return out


def frame_times_ms(frames, backend: str, repeat: int) -> tuple[np.ndarray, np.ndarray]:
    """Best-of-`repeat` wall and CPU (this process) time, ms, of `vectorize_instances` per
    frame. On shared cores CPU time is the steadier of the two (waiting for a core is not in
    it)."""
    from autolabel.grid import BevGrid
    from autolabel.tracing.vectorize import vectorize_instances

    wall, cpu = [], []
    for _, masks, class_ids in frames:
        grid = BevGrid().with_resolution(60.0 / masks.shape[1])
        scores = np.ones(len(class_ids))
        best_w = best_c = np.inf
        for _ in range(repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            vectorize_instances(masks, class_ids, scores, grid, backend=backend)
            best_w = min(best_w, time.perf_counter() - t0)
            best_c = min(best_c, time.process_time() - c0)
        wall.append(best_w * 1e3)
        cpu.append(best_c * 1e3)
    return np.array(wall), np.array(cpu)


def frame_elements(frames) -> dict[str, np.ndarray]:
    """Every element vectorize_instances gives for every frame, both backends, as arrays:
    {"<backend>/<token>/<k>": [N + 1, 2] float64 (row 0: class id, score; then the points)}."""
    from autolabel.grid import BevGrid
    from autolabel.tracing.vectorize import vectorize_instances

    out = {}
    for backend in ("potrace", "opencv"):
        for token, masks, class_ids in frames:
            grid = BevGrid().with_resolution(60.0 / masks.shape[1])
            els = vectorize_instances(
                masks, class_ids, np.ones(len(class_ids)), grid, backend=backend
            )
            for k, e in enumerate(els):
                head = np.array([[float(e.class_id), float(e.score)]])
                out[f"{backend}/{token}/{k}"] = np.vstack([head, e.points])
    return out


def _check_elements(frames, ref_path: str) -> None:
    ref = dict(np.load(ref_path))
    new = frame_elements(frames)
    differ = sorted(
        k
        for k in set(ref) | set(new)
        if k not in ref or k not in new or not np.array_equal(ref[k], new[k])
    )
    print(
        f"elements vs {ref_path}: {len(new)} now, {len(ref)} there; "
        + ("identical, bit for bit" if not differ else f"DIFFER: {len(differ)}, e.g. {differ[:3]}")
    )


def _frames(n: int, repeat: int, elements_out: str | None, elements_ref: str | None) -> None:
    frames = frame_corpus(n)
    if elements_out:
        np.savez_compressed(elements_out, **frame_elements(frames))
        print(f"elements of {len(frames)} frames written to {elements_out}")
    if elements_ref:
        _check_elements(frames, elements_ref)
    if not frames:
        print("frames: no map data (../shared/data) and no procedural maps")
        return
    sizes = [len(c) for _, _, c in frames]
    print(
        f"frames: {len(frames)} of {frames[0][1].shape[1:]} (0.3 m/px), instances per frame "
        f"median {np.median(sizes):.0f} (min {min(sizes)}, max {max(sizes)}); best of {repeat}"
    )
    for backend in ("potrace", "opencv"):
        frame_times_ms(frames[:1], backend, 1)  # JIT / caches, not timed
        wall, cpu = frame_times_ms(frames, backend, repeat)
        print(
            f"whole frame, vectorize_instances ({backend}): wall median {np.median(wall):.1f} "
            f"ms, p95 {np.percentile(wall, 95):.1f}; CPU median {np.median(cpu):.1f} ms, p95 "
            f"{np.percentile(cpu, 95):.1f}; load average {os.getloadavg()[0]:.1f}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="best of N per mask / frame")
    ap.add_argument("--stress", type=int, default=0, help="also compare on N random noise bitmaps")
    ap.add_argument("--frames", type=int, default=0, help="only time N whole frames")
    ap.add_argument("--elements-out", help="with --frames: save the frames' elements (npz)")
    ap.add_argument("--elements-ref", help="with --frames: compare the elements to a saved npz")
    args = ap.parse_args()
    if args.frames:
        _frames(args.frames, args.repeat, args.elements_out, args.elements_ref)
        return
    corpus = mask_corpus()
    names = [n for n, _ in corpus]
    masks = [m for _, m in corpus]
    t0 = time.perf_counter()
    _ours(masks[0])
    print(
        f"corpus: {len(masks)} masks of {masks[0].shape}; first call (JIT / cache load) "
        f"{(time.perf_counter() - t0) * 1e3:.0f} ms"
    )
    rows = [("ours (trace_bitmap + flatten)", _times_ms(_ours, masks, args.repeat))]
    rows.append(("opencv findContours+approxPolyDP", _times_ms(_opencv, masks, args.repeat)))
    if potrace_available():
        rows.append(("potrace program, with start-up", _times_ms(run_potrace, masks, args.repeat)))
    print(f"{'per instance, ms':34s} {'median':>8s} {'p95':>8s} {'max':>8s}")
    for label, t in rows:
        print(f"{label:34s} {np.median(t):8.3f} {np.percentile(t, 95):8.3f} {t.max():8.3f}")
    if potrace_available():
        print(
            f"{'potrace program, no start-up':34s} {_potrace_batch_ms(masks, args.repeat):8.3f}"
            "    (mean; one process for the whole corpus)"
        )
        slow = rows[0][1]
        worst = np.argsort(slow)[-3:][::-1]
        print("slowest for ours:", ", ".join(f"{names[i]} {slow[i]:.2f} ms" for i in worst))
        for opticurve in (True, False):
            bad = []
            for name, m in corpus:
                ok, why = compare(
                    trace_bitmap(m, opticurve=opticurve), run_potrace(m, opticurve=opticurve)
                )
                if not ok:
                    bad.append(f"{name} ({why})")
            n_ok = len(corpus) - len(bad)
            print(
                f"agreement with the program, opticurve={opticurve}: {n_ok}/{len(corpus)} "
                f"= {n_ok / len(corpus):.1%}; disagree: {'; '.join(bad) or 'none'}"
            )

        if args.stress:
            _stress(args.stress)


def _stress(n: int) -> None:
    """Agreement on random noise bitmaps, 1-24 px a side, density 0.1-0.9 (seed 1)."""
    rng = np.random.default_rng(1)
    masks = []
    for _ in range(n):
        h, w = rng.integers(1, 25, 2)
        masks.append(rng.random((h, w)) < rng.uniform(0.1, 0.9))
    for opticurve in (True, False):
        n_ok = sum(
            compare(trace_bitmap(m, opticurve=opticurve), run_potrace(m, opticurve=opticurve))[0]
            for m in masks
        )
        print(f"stress, {n} random bitmaps, opticurve={opticurve}: {n_ok}/{n} = {n_ok / n:.1%}")


if __name__ == "__main__":
    main()
