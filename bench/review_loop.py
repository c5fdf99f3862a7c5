"""Learning from reviews, end to end: label drives of one world style with the shipped model,
let a simulated reviewer complete their reviews from each log's GT map, fine-tune through the
service on the first N reviewed scenes, and score unseen drives of the style (and the tuning
drives, for regressions) before and after.

    .venv/bin/python bench/review_loop.py --style unmarked --tune-drives 10 --test-drives 4 \
        --curve 1,2,5,10 --seconds 20 --steps 300 --work runs/review_loop [--json out.json]

The reviewer sees what the drive observed (the union of the keyframes' patches) and, per
labeled element, the nearest GT element of its class (symmetric mean distance, 0.5 m samples):
within `--accept-m` (1 m) it accepts, within `--edit-m` (3 m) it edits the element to that GT
piece, otherwise it rejects; GT pieces no kept element matches are added. Each fine-tune is a
`POST /models` from the shipped model on the first N scenes (`--steps` optimizer steps), all
queued at once; its time is the job's own run (started -> finished: samples, training, scoring
on the held-out completed scenes). Per-frame mAP (Chamfer AP, thresholds 0.5, 1.0, 1.5 m,
canonical order) pooled over the drives, labeled by `label_scene` as `autolabel label` does,
from raw scores (a candidate has no calibrator). The service runs as `autolabel serve --workers
1 --finetune-workers 1` in a subprocess on this machine (a fine-tune never holds the labeling
worker); `--sim-data CACHE` has each fine-tune mix simulated samples in (`autolabel datagen`).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import shapely.geometry

ROOT = Path(__file__).resolve().parents[1]
TOKEN = "bench-admin"
SET = "0.5,1.0,1.5"


def simulate(style: str, seed: int, seconds: float, out: Path) -> Path:
    from autolabel.logs.simulated import write_simulated_log
    from autolabel.maps import load_world

    path = out / f"{style}-{seed:05d}.mcap"
    if not path.exists():
        out.mkdir(parents=True, exist_ok=True)
        write_simulated_log(load_world(f"{style}:{seed}"), path, seconds=seconds, seed=seed)
    return path


def observed_area(log: Path) -> shapely.Geometry:
    """The union of the keyframes' ego patches (map frame): what a reviewer sees."""
    from autolabel.grid import BevGrid
    from autolabel.io.mcap_reader import SceneLogReader
    from autolabel.pipeline import LabelConfig

    grid, hz = BevGrid(), LabelConfig().keyframe_hz
    x0, y0, x1, y1 = grid.bounds_m
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    with SceneLogReader(log) as reader:
        poses = [reader.pose_at(t) for t in reader.keyframe_times(hz=hz)]
    return shapely.union_all([shapely.Polygon(p.apply(corners)) for p in poses]).buffer(-0.5)


def _samples(g: shapely.Geometry, step_m: float = 0.5) -> np.ndarray:
    line = g.exterior if g.geom_type == "Polygon" else g
    n = max(2, math.ceil(line.length / step_m) + 1)
    return np.array(
        [line.interpolate(t, normalized=True).coords[0][:2] for t in np.linspace(0, 1, n)]
    )


def _outline(g: shapely.Geometry) -> shapely.Geometry:
    return g.boundary if g.geom_type in ("Polygon", "MultiPolygon") else g


def strays_m(a: shapely.Geometry, b: shapely.Geometry) -> float:
    """How far element `a` strays from `b`: the mean distance of a's outline samples (0.5 m
    apart) to b's outline. 0 for a piece of b, whatever b's length."""
    return float(np.mean(shapely.distance(_outline(b), shapely.points(_samples(a)))))


def _longest(g: shapely.Geometry) -> shapely.Geometry | None:
    parts = [
        p
        for p in getattr(g, "geoms", [g])
        if p.geom_type in ("LineString", "Polygon") and not p.is_empty
    ]
    return max(parts, key=lambda p: p.length) if parts else None


def gt_pieces(log: Path, area: shapely.Geometry) -> list[tuple[int, shapely.Geometry]]:
    """The log's GT elements cut to the observed area, pieces of at least 2 m."""
    from autolabel.io.mcap_reader import SceneLogReader

    with SceneLogReader(log) as reader:
        gt = reader.gt_map()
    assert gt is not None, f"{log} has no GT map"
    out = []
    for e in gt:
        cut = e.geometry().intersection(area)
        parts = getattr(cut, "geoms", [cut])
        for p in parts:
            if p.geom_type in ("LineString", "Polygon") and not p.is_empty and p.length >= 2.0:
                out.append((e.class_id, shapely.simplify(p, 0.05)))
    return out


def _geojson(class_id: int, g: shapely.Geometry) -> dict[str, Any]:
    if g.geom_type == "Polygon":
        return {"type": "Polygon", "coordinates": [[list(c[:2]) for c in g.exterior.coords]]}
    return {"type": "LineString", "coordinates": [list(c[:2]) for c in g.coords]}


@dataclass(frozen=True)
class Decision:
    """The simulated reviewer's verdict on one labeled element: "accept", "edit" (to
    `geometry`) or "reject"; `kept` is what the reviewed map holds of it (None: rejected)."""

    decision: str
    kept: shapely.Geometry | None


def decide(
    elements: list[tuple[int, shapely.Geometry]],
    gts: list[tuple[int, shapely.Geometry]],
    *,
    accept_m: float,
    edit_m: float,
) -> tuple[list[Decision], list[tuple[int, shapely.Geometry]]]:
    """The simulated reviewer on labeled elements (class id, map-frame geometry): accept /
    edit to the GT piece near it / reject each by how far it strays from the GT of its class;
    then the GT pieces no kept element covers, to add."""
    decisions = []
    kept: list[tuple[int, shapely.Geometry]] = []
    for class_id, geom in elements:
        same = [g for c, g in gts if c == class_id]
        truth = shapely.union_all(same) if same else None
        dist = strays_m(geom, truth) if truth is not None else math.inf
        d = Decision("reject", None)
        if dist <= accept_m:
            d = Decision("accept", geom)
        elif dist <= edit_m and truth is not None:
            near = _longest(truth.intersection(geom.buffer(edit_m + 1.0)))
            if near is not None and near.length >= 2.0:
                d = Decision("edit", near)
        decisions.append(d)
        if d.kept is not None:
            kept.append((class_id, d.kept))
    adds = []
    for c, g in gts:
        mine = [k for kc, k in kept if kc == c]
        if mine and strays_m(g, shapely.union_all(mine)) <= accept_m:
            continue
        adds.append((c, g))
    return decisions, adds


def review(
    client: Any, scene_id: int, log: Path, *, accept_m: float, edit_m: float
) -> dict[str, int]:
    """The simulated reviewer through the API (`decide`), then complete."""
    from autolabel.grid import CLASSES

    gts = gt_pieces(log, observed_area(log))
    elements = client.get(f"/scenes/{scene_id}/map").json()["elements"]
    decisions, adds = decide(
        [(el["class_id"], shapely.geometry.shape(el["geometry"])) for el in elements],
        gts,
        accept_m=accept_m,
        edit_m=edit_m,
    )
    counts = {"accept": 0, "edit": 0, "reject": 0, "add": 0}
    for el, d in zip(elements, decisions, strict=True):
        body: dict[str, Any] = {"decision": d.decision}
        if d.decision == "edit":
            body |= {"crs": "local", "geometry": _geojson(el["class_id"], d.kept)}
        r = client.post(f"/elements/{el['id']}/review", json=body)
        if r.status_code != 201 and d.decision == "edit":  # an edit the API refuses
            body = {"decision": "reject"}
            r = client.post(f"/elements/{el['id']}/review", json=body)
        r.raise_for_status()
        counts[body["decision"]] += 1
    for c, g in adds:
        r = client.post(
            f"/scenes/{scene_id}/elements",
            json={"class_name": CLASSES[c], "crs": "local", "geometry": _geojson(c, g)},
        )
        if r.status_code == 201:
            counts["add"] += 1
    client.post(
        f"/scenes/{scene_id}/review-complete", json={"comment": "simulated reviewer"}
    ).raise_for_status()
    return counts


_FRAMES: dict[tuple[str, str], tuple[dict[str, list], dict[str, list]]] = {}


def per_frame_map(model_path: Path, logs: list[Path]) -> float:
    """Per-frame mAP of a checkpoint over the drives, pooled (each drive labeled once per
    checkpoint and kept), from its raw scores."""
    from autolabel.metrics import chamfer_ap
    from autolabel.model.checkpoint import load_checkpoint
    from autolabel.pipeline import LabelConfig, label_scene

    model = None
    pred: dict[str, list] = {}
    gt: dict[str, list] = {}
    for log in logs:
        key = (str(model_path), str(log))
        if key not in _FRAMES:
            model = model or load_checkpoint(model_path)
            # raw scores for every checkpoint: a candidate has no calibrator, and the shipped
            # model's moves its per-frame mAP (0.406 raw, 0.418 calibrated on 2 median drives)
            config = LabelConfig(write_recording=False, calibrated=False)
            res = label_scene(log, model=model, config=config, out_dir=None)
            assert res.gt_frames is not None
            _FRAMES[key] = (
                {f"{log.stem}/{t}": v for t, v in res.frames.items()},
                {f"{log.stem}/{t}": v for t, v in res.gt_frames.items()},
            )
        pred |= _FRAMES[key][0]
        gt |= _FRAMES[key][1]
    return float(chamfer_ap(pred, gt, canonical_order=True).to_dict()["mAP"][SET])


def wait_job(client: Any, job_id: int, timeout_s: float) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        job = client.get(f"/jobs/{job_id}").json()
        if job["status"] in ("succeeded", "failed", "cancelled"):
            return job  # type: ignore[no-any-return]
        if time.monotonic() > deadline:
            raise SystemExit(f"job {job_id} still {job['status']} after {timeout_s} s")
        time.sleep(1.0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--style", default="unmarked", help="procedural world style (autolabel.maps)")
    ap.add_argument("--tune-drives", type=int, default=10)
    ap.add_argument("--test-drives", type=int, default=4)
    ap.add_argument("--curve", default="1,2,5,10", help="numbers of reviewed scenes to tune on")
    ap.add_argument("--seconds", type=float, default=20.0, help="seconds per drive")
    ap.add_argument("--steps", type=int, default=300, help="fine-tune optimizer steps")
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--lr", type=float, default=3e-5, help="the shipped models' fine-tune rate")
    ap.add_argument("--accept-m", type=float, default=1.0)
    ap.add_argument("--edit-m", type=float, default=3.0)
    ap.add_argument("--seed", type=int, default=7000, help="seed of the first drive")
    ap.add_argument(
        "--sim-data",
        type=Path,
        help="a simulated sample cache or mix each fine-tune "
        "mixes in (serve's AUTOLABEL_FINETUNE_SIM_DATA); default: reviewed samples only",
    )
    ap.add_argument("--work", type=Path, default=ROOT / "runs" / "review_loop")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    import httpx

    from autolabel.model.shipped import shipped_model_path
    from autolabel.service_process import service_env, start_serve, stop

    curve = sorted({int(n) for n in args.curve.split(",")})
    if curve[-1] > args.tune_drives:
        ap.error(f"--curve goes to {curve[-1]} scenes, --tune-drives is {args.tune_drives}")
    base_ckpt = shipped_model_path("lidar")
    logs_dir = args.work / "logs"
    t0 = time.perf_counter()
    tune = [
        simulate(args.style, args.seed + k, args.seconds, logs_dir) for k in range(args.tune_drives)
    ]
    test = [
        simulate(args.style, args.seed + 1000 + k, args.seconds, logs_dir)
        for k in range(args.test_drives)
    ]
    print(f"{len(tune)} tuning + {len(test)} unseen {args.style} drives of {args.seconds:g} s: "
          f"{time.perf_counter() - t0:.0f} s")  # fmt: skip

    env = service_env(keep_settings=False) | {"AUTOLABEL_CHECKPOINT": str(base_ckpt)}
    if args.sim_data is not None:
        env["AUTOLABEL_FINETUNE_SIM_DATA"] = str(args.sim_data.resolve())
    sp = start_serve(
        args.work / "data",
        args=["--workers", "1", "--finetune-workers", "1", "--token", f"{TOKEN}=admin", "--allowed-root", str(logs_dir.resolve()), "--no-rerun"],
        env=env, stdout=subprocess.DEVNULL, stderr=open(args.work / "serve.log", "wb"), timeout_s=300,  # noqa: SIM115
    )  # fmt: skip
    rows = []
    try:
        client = httpx.Client(
            base_url=sp.base_url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=120
        )
        submitted = []
        for log in tune:
            r = client.post("/scenes", json={"uri": str(log.resolve()), "name": log.stem})
            r.raise_for_status()
            submitted.append(r.json())
        # the shipped model's figures while the service labels the drives
        before_test = per_frame_map(base_ckpt, test)
        before_tune = per_frame_map(base_ckpt, tune)
        print(f"shipped model per-frame mAP: unseen {before_test:.3f}, tuning drives "
              f"{before_tune:.3f}", flush=True)  # fmt: skip
        for body in submitted:
            job = wait_job(client, body["job"]["id"], 3600)
            assert job["status"] == "succeeded", job
        scene_ids = [body["scene"]["id"] for body in submitted]
        t1 = time.perf_counter()
        decided = [review(client, sid, log, accept_m=args.accept_m, edit_m=args.edit_m)
                   for sid, log in zip(scene_ids, tune, strict=True)]  # fmt: skip
        total = {k: sum(d[k] for d in decided) for k in decided[0]}
        print(
            f"simulated reviews of {len(tune)} scenes: {total} ({time.perf_counter() - t1:.0f} s)",
            flush=True,
        )
        base_id = next(
            m["id"] for m in client.get("/models").json()["models"] if m["status"] == "active"
        )
        # every fine-tune queued at once: the fine-tune worker runs them one after the other
        # while this process scores the candidates already made
        jobs = {}
        for n in curve:
            body = {"base_model": base_id, "scenes": scene_ids[:n], "max_steps": args.steps,
                    "batch_size": args.batch, "lr": args.lr}  # fmt: skip
            r = client.post("/models", json=body)
            r.raise_for_status()
            jobs[n] = r.json()["job"]["id"]
        import datetime as dt

        for n in curve:
            job = wait_job(client, jobs[n], 6 * 3600)
            assert job["status"] == "succeeded", job
            # the job's own run time (started -> finished: samples, training, scoring)
            took = (
                dt.datetime.fromisoformat(job["finished_at"])
                - dt.datetime.fromisoformat(job["started_at"])
            ).total_seconds()
            cand = next(
                m for m in client.get("/models").json()["models"] if m["job_id"] == job["id"]
            )
            ckpt = args.work / "data" / "artifacts" / "models" / f"model-job-{job['id']}.pt"
            after_test = per_frame_map(ckpt, test)
            after_tune = per_frame_map(ckpt, tune[:n])
            ref_tune = per_frame_map(base_ckpt, tune[:n])
            row = {"n": n, "finetune_s": round(took, 1), "steps": cand["train"]["steps"],
                   "train_s": cand["train"]["seconds"],
                   "unseen_before": before_test, "unseen_after": after_test,
                   "tuning_before": ref_tune, "tuning_after": after_tune}  # fmt: skip
            rows.append(row)
            print(f"N={n:>2}: fine-tune {took:7.1f} s ({row['steps']} steps, training "
                  f"{row['train_s']} s); unseen mAP {before_test:.3f} -> {after_test:.3f} "
                  f"({after_test - before_test:+.3f}); tuning drives {ref_tune:.3f} -> "
                  f"{after_tune:.3f} ({after_tune - ref_tune:+.3f})", flush=True)  # fmt: skip
    finally:
        stop(sp.proc)
    if args.json:
        args.json.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()},
                                         "reviews": decided, "rows": rows}, indent=2))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
