"""The oracle ceiling (DESIGN.md evaluation protocol 4): GT -> rasterize (Algorithm 1) ->
vectorize (Algorithm 2) -> Chamfer AP against the same GT. What post-processing allows a
perfect segmentation model.

Patches (60 x 30 m, ego frame) are cut along ego trajectories: Argoverse 2's recorded poses, poses
sampled along the lanelet centerlines of the Lanelet2 Karlsruhe map (it has no trajectory), and
along the lanes of procedural maps. Every patch is run at each resolution with each backend.

    .venv/bin/python bench/oracle.py                       # the table of docs/ORACLE.md
    .venv/bin/python bench/oracle.py --max-patches 40 --sources av2
    .venv/bin/python bench/oracle.py --failures 5          # worst elements per class

Needs ../shared/data for the real maps (sources without data are skipped, with a note).
Scored in the canonical vertex order (`chamfer_ap(canonical_order=True)`), the order of the
figures in docs/ORACLE.md; `autolabel eval` defaults to MapTR's order.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from autolabel.elements import MapElement, Pose, clip_to_patch
from autolabel.grid import CLASSES, BevGrid
from autolabel.metrics import chamfer_ap, chamfer_matrix, resample_elements
from autolabel.tracing.vectorize import VectorizeOptions, vectorize_instances
from autolabel.world import World

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
SETS = ((0.5, 1.0, 1.5), (0.2, 0.5, 1.0))


@dataclass(frozen=True)
class Patch:
    source: str
    token: str
    world: World
    pose: Pose


def _poses_along_trajectory(traj: tuple[Pose, ...], spacing_m: float) -> list[Pose]:
    out, last = [], None
    for p in traj:
        if last is None or np.hypot(*(p.translation[:2] - last.translation[:2])) >= spacing_m:
            out.append(p)
            last = p
    return out


def _poses_along_lanes(lanes: tuple[np.ndarray, ...], spacing_m: float) -> list[Pose]:
    """Ego poses every `spacing_m` along each lane centerline, heading along the lane."""
    out = []
    for lane in lanes:
        seg = np.diff(lane, axis=0)
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*seg.T))])
        if s[-1] < 1.0:
            continue
        for t in np.arange(0.5 * min(spacing_m, s[-1]), s[-1], spacing_m):
            i = min(int(np.searchsorted(s, t, side="right")) - 1, len(seg) - 1)
            frac = (t - s[i]) / max(s[i + 1] - s[i], 1e-9)
            xy = lane[i] + frac * seg[i]
            out.append(
                Pose.from_xy_yaw(
                    float(xy[0]), float(xy[1]), float(np.arctan2(seg[i, 1], seg[i, 0]))
                )
            )
    return out


def _subsample(items: list, n: int | None, seed: int) -> list:
    if n is None or len(items) <= n:
        return items
    idx = np.sort(np.random.default_rng(seed).choice(len(items), n, replace=False))
    return [items[i] for i in idx]


def iter_patches(sources: list[str], *, max_patches: int | None, seed: int) -> Iterator[Patch]:
    from autolabel.maps import load_world

    if "av2" in sources:
        logs = sorted((SHARED / "av2").glob("*")) if (SHARED / "av2").is_dir() else []
        if not logs:
            print("# av2: no data under", SHARED / "av2", file=sys.stderr)
        poses_by_log = []
        for log in logs:
            world = load_world(f"av2:{log}")
            poses_by_log += [
                (world, log.name[:8], p)
                for p in _poses_along_trajectory(world.trajectory or (), 5.0)
            ]
        for world, name, pose in _subsample(poses_by_log, max_patches, seed):
            yield Patch("av2", f"av2:{name}:{pose.timestamp_ns}", world, pose)
    if "lanelet2" in sources:
        osm = SHARED / "lanelet2" / "mapping_example.osm"
        if not osm.is_file():
            print("# lanelet2: no data at", osm, file=sys.stderr)
        else:
            world = load_world(f"lanelet2:{osm}")
            poses = _subsample(_poses_along_lanes(world.lanes, 25.0), max_patches, seed)
            for k, pose in enumerate(poses):
                yield Patch("lanelet2", f"lanelet2:{k}", world, pose)
    if "procedural" in sources:
        try:
            worlds = [load_world(f"procedural:{s}") for s in range(4)]
        except ImportError as exc:
            print(f"# procedural: not available ({exc})", file=sys.stderr)
            worlds = []
        poses = [(w, s, p) for s, w in enumerate(worlds) for p in _poses_along_lanes(w.lanes, 20.0)]
        for k, (world, s, pose) in enumerate(_subsample(poses, max_patches, seed)):
            yield Patch("procedural", f"procedural:{s}:{k}", world, pose)


def rasterize_patch(
    gt_ego, grid: BevGrid, polyline: bool = False, raster_kwargs: dict | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm 1 (autolabel/raster.py) on an ego-frame VectorMap: masks [K, H, W], class_ids [K]."""
    from autolabel.raster import BoundaryMode, rasterize_instances

    mode = BoundaryMode.POLYLINE if polyline else BoundaryMode.POLYGON
    r = rasterize_instances(gt_ego, grid, boundary_mode=mode, **(raster_kwargs or {}))
    return np.asarray(r.masks, dtype=bool), np.asarray(r.class_ids)


@dataclass
class Run:
    pred: dict[str, list[MapElement]]
    gt: dict[str, list[MapElement]]
    seconds_raster: float = 0.0
    seconds_vector: float = 0.0
    instances: int = 0


def run_oracle(
    patches: list[Patch],
    grid: BevGrid,
    backend: str,
    options: VectorizeOptions,
    gt_cache: dict,
    polyline: bool = False,
    raster_kwargs: dict | None = None,
) -> Run:
    run = Run(pred={}, gt={})
    for patch in patches:
        key = (patch.token, grid.resolution_m)
        if key not in gt_cache:
            gt = clip_to_patch(patch.world.gt, patch.pose, grid)
            t0 = time.perf_counter()
            masks, class_ids = rasterize_patch(gt, grid, polyline, raster_kwargs)
            gt_cache[key] = (gt, masks, class_ids, time.perf_counter() - t0)
        gt, masks, class_ids, t_raster = gt_cache[key]
        t0 = time.perf_counter()
        pred = vectorize_instances(
            masks, class_ids, np.ones(len(masks)), grid, backend=backend, options=options
        )
        run.seconds_vector += time.perf_counter() - t0
        run.seconds_raster += t_raster
        run.instances += len(masks)
        run.pred[patch.token] = pred
        run.gt[patch.token] = list(gt.elements)
    return run


def oracle_ap(run: Run, draws: int) -> tuple[dict, dict]:
    """Class AP and mAP per threshold set, averaged over `draws` random tie-breaks.

    Every oracle prediction has score 1.0, and AP depends on where the false positives fall in
    the ranking; with all scores tied that is the input order (the metric sorts stably), which
    is arbitrary. So each draw perturbs the scores by < 1e-6 in a seeded random order."""
    class_ap = {s: defaultdict(float) for s in SETS}
    m_ap = dict.fromkeys(SETS, 0.0)
    for seed in range(draws):
        rng = np.random.default_rng(seed)
        pred = {
            tok: [replace(e, score=1.0 - 1e-6 * rng.random()) for e in els]
            for tok, els in run.pred.items()
        }
        result = chamfer_ap(pred, run.gt, threshold_sets=SETS, canonical_order=True)
        for s in SETS:
            for c, v in result.class_ap(s).items():
                class_ap[s][c] += v / draws
            m_ap[s] += result.mean_ap(s) / draws
    return class_ap, m_ap


def failures(run: Run, n: int) -> list[str]:
    """The n worst GT elements per class: nearest prediction's Chamfer distance (m)."""
    lines = []
    for cls, name in enumerate(CLASSES):
        worst = []
        for tok, gts in run.gt.items():
            g = [e for e in gts if e.class_id == cls]
            p = [e for e in run.pred[tok] if e.class_id == cls]
            if not g:
                continue
            if not p:
                worst += [(np.inf, tok, e, None) for e in g]
                continue
            cd = chamfer_matrix(
                resample_elements(p, canonical_order=True),
                resample_elements(g, canonical_order=True),
            )  # [P, G]
            for j, e in enumerate(g):
                i = int(np.argmin(cd[:, j]))
                worst.append((float(cd[i, j]), tok, e, p[i]))
            # predictions that match nothing well (false positives)
            for i, e in enumerate(p):
                if cd[i].min() > 1.5:
                    worst.append((float(cd[i].min()), tok, None, e))
        worst.sort(key=lambda w: -w[0])
        for cd, tok, g, p in worst[:n]:
            what = "FP pred" if g is None else "GT"
            el = p if g is None else g
            lines.append(
                f"  {name:12s} CD {cd:6.2f} m  {what} {el.element_id or ''} len {el.length_m():6.1f} m"
                f"  at {tok}  first {np.round(el.points[0], 1).tolist()} last {np.round(el.points[-1], 1).tolist()}"
            )
    return lines


def _tree_state() -> str:
    """The commit and whether the modules the oracle depends on differ from it."""
    import subprocess

    root = Path(__file__).resolve().parents[1]
    paths = ["autolabel/raster.py", "autolabel/tracing", "autolabel/metrics.py", "autolabel/maps"]
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--short", "--", *paths], cwd=root, capture_output=True, text=True
        ).stdout.split()
    except OSError:
        return "unknown (no git)"
    changed = [d for d in dirty if "/" in d]
    return f"{head}" + (f" + uncommitted {changed}" if changed else " (clean)")


def _warm_up(backend: str, grid: BevGrid, options: VectorizeOptions) -> None:
    """One small trace first, so a JIT compile is not timed."""
    m = np.zeros((1, *grid.shape), bool)
    m[0, 10:20, 10:30] = True
    for cls in range(len(CLASSES)):
        vectorize_instances(m, [cls], [1.0], grid, backend=backend, options=options)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sources", nargs="+", default=["av2", "lanelet2", "procedural"])
    ap.add_argument("--resolutions", nargs="+", type=float, default=[0.3, 0.15])
    ap.add_argument("--backends", nargs="+", default=["potrace", "opencv"])
    ap.add_argument("--max-patches", type=int, default=60, help="per source (subsampled, seeded)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tie-draws", type=int, default=5, help="random tie-breaks averaged (AP)")
    ap.add_argument("--failures", type=int, default=0, help="print the N worst elements per class")
    ap.add_argument("--crossing-fit", default=None, choices=["trace", "rectangle", "auto"])
    ap.add_argument("--boundary-offset", type=float, default=None)
    ap.add_argument("--alphamax", type=float, default=None, help="Potrace alphamax of boundaries")
    ap.add_argument("--crossing-alphamax", type=float, default=None)
    ap.add_argument("--crossing-offset", type=float, default=None)
    ap.add_argument("--boundary-rule", default=None, choices=["region", "line", "auto"])
    ap.add_argument(
        "--min-orphan-px",
        type=int,
        default=None,
        help="raster.py's smallest free curb piece kept as a line (a huge value: none, as before)",
    )
    ap.add_argument(
        "--divider-cut",
        choices=["on", "off"],
        default=None,
        help="cut dividers where crossing masks cover them (VectorizeOptions.divider_cut_at_crossings)",
    )
    ap.add_argument(
        "--divider-max-gap", type=float, default=None, help="metres (inf: chain every gap)"
    )
    ap.add_argument(
        "--polyline",
        action="store_true",
        help="the paper's ablation: boundaries rasterized as lines (and traced as lines)",
    )
    args = ap.parse_args(argv)

    options = VectorizeOptions()
    if args.crossing_fit:
        options = replace(options, crossing_fit=args.crossing_fit)
    if args.boundary_offset is not None:
        options = replace(options, boundary_offset_px=args.boundary_offset)
    if args.crossing_offset is not None:
        options = replace(options, crossing_offset_px=args.crossing_offset)
    if args.boundary_rule is not None:
        options = replace(options, boundary_rule=args.boundary_rule)
    if args.alphamax is not None:
        options = replace(options, alphamax=args.alphamax)
    if args.crossing_alphamax is not None:
        options = replace(options, crossing_alphamax=args.crossing_alphamax)

    if args.divider_cut is not None:
        options = replace(options, divider_cut_at_crossings=args.divider_cut == "on")
    if args.divider_max_gap is not None:
        options = replace(options, divider_max_gap_m=args.divider_max_gap)
    if args.polyline:
        options = replace(options, boundary_rule="line")
    raster_kwargs = {}
    if args.min_orphan_px is not None:
        raster_kwargs["min_orphan_px"] = args.min_orphan_px
    print(f"# raster options: {raster_kwargs or 'defaults'}")
    patches = list(iter_patches(args.sources, max_patches=args.max_patches, seed=args.seed))
    by_source: dict[str, list[Patch]] = defaultdict(list)
    for p in patches:
        by_source[p.source].append(p)
    print(f"# oracle: GT -> rasterize -> vectorize -> Chamfer AP; {options}")
    print(f"# tree: {_tree_state()}")
    head = "| source | patches | m/px | backend | " + " | ".join(
        f"{c} {s}" for s in ("A", "B") for c in ("div", "ped", "bnd")
    )
    print("# A = AP@{0.5,1.0,1.5}, B = AP@{0.2,0.5,1.0}; ms = vectorize per instance")
    print(f"# all oracle scores tie at 1.0: AP is the mean over {args.tie_draws} random tie-breaks")
    print(head + " | mAP A | mAP B | ms/inst |")
    print("|" + "---|" * (head.count("|") + 3))
    gt_cache: dict = {}
    for res in args.resolutions:
        grid = BevGrid().with_resolution(res)
        for backend in args.backends:
            _warm_up(backend, grid, options)
            groups = (
                [*by_source.items(), ("all", patches)]
                if len(by_source) > 1
                else list(by_source.items())
            )
            for source, group in groups:
                run = run_oracle(
                    group, grid, backend, options, gt_cache, args.polyline, raster_kwargs
                )
                class_ap, m_ap = oracle_ap(run, args.tie_draws)
                cells = [f"{v:.3f}" for s in SETS for v in class_ap[s].values()]
                ms = 1000 * run.seconds_vector / max(run.instances, 1)
                print(
                    f"| {source} | {len(group)} | {res} | {backend} | "
                    + " | ".join(cells)
                    + f" | {m_ap[SETS[0]]:.3f} | {m_ap[SETS[1]]:.3f} | {ms:.2f} |"
                )
                if args.failures and source != "all":
                    print("\n".join(failures(run, args.failures)))
            sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
