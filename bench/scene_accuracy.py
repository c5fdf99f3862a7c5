"""Protocols 1 and 2 side by side on whole scene logs (DESIGN.md): each log is labeled as
`autolabel label` does (every keyframe predicted, then fused into one scene map), and scored
twice with the same Chamfer AP code, pooled over all the logs given:

- per frame (protocol 1): each keyframe's own prediction against the GT on its patch;
- fused (protocol 2, what a labeling customer gets): the fused scene map cut to each
  keyframe's 60 x 30 m patch, against the GT map cut the same way.

    .venv/bin/python bench/scene_accuracy.py runs/p2/sim_*/ [--model CKPT | --oracle] [--per-log]
        [--keyframe-hz 2] [--fusion-threshold 0.5] [--json out.json]

Logs are MCAP files or folders of them, with a GT map (simulated drives: `autolabel simulate
--map av2:LOGDIR ... --lidar av2 --seconds 30 --seed 900` gives the AV2 validation drives as
logs). The fused patches are cut at the keyframes too, so both protocols see the same poses.
Scored in the canonical vertex order (`chamfer_ap(canonical_order=True)`), as `autolabel label`
scores a scene with a GT map; `autolabel eval` defaults to MapTR's order.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from autolabel.commands.bev_input import add_bev_arguments, bev_config

ROOT = Path(__file__).resolve().parents[1]
SETS = ("0.5,1.0,1.5", "0.2,0.5,1.0")


def _logs(paths: list[Path]) -> list[Path]:
    out = []
    for p in paths:
        found = sorted(p.glob("*.mcap")) if p.is_dir() else [p]
        if not found or not all(f.is_file() for f in found):
            sys.exit(f"{p}: no MCAP scene log there")
        out += found
    return out


def _row(name: str, protocol: str, n: int, ap: dict) -> str:
    from autolabel.metrics import ap_row_cells

    maps, cls = ap_row_cells(ap, SETS)
    return f"{name[:24]:<24}{protocol:<11}{n:>7}" + "".join(f"{m:>19}" for m in maps) + f"  {cls}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "logs", type=Path, nargs="+", help="MCAP scene logs with GT, or folders of them"
    )
    who = ap.add_mutually_exclusive_group()
    who.add_argument("--model", type=Path, help="checkpoint (default: the shipped LiDAR model)")
    who.add_argument(
        "--oracle", action="store_true", help="the logs' rasterized GT instead of a model"
    )
    ap.add_argument(
        "--keyframe-hz", type=float, default=2.0, help="keyframes per second (label's default 2)"
    )
    ap.add_argument(
        "--fusion-threshold",
        type=float,
        help="fused probability that makes an instance cell (default FusionConfig's)",
    )
    ap.add_argument(
        "--range-scale",
        type=float,
        help="fusion vote weight 1 / (1 + (d / M)^2) by distance d from the ego (default FusionConfig's)",
    )
    ap.add_argument(
        "--tracked",
        help="classes fused per instance, comma-separated names or 'none' (default FusionConfig's)",
    )
    ap.add_argument(
        "--fusion",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="set any FusionConfig field (numbers only; repeatable), e.g. --fusion boundary_seam_share=0",
    )
    add_bev_arguments(ap)  # --window S, --moving drop|keep: label's
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument(
        "--flip-tta",
        action="store_true",
        help="label with the test-time flip (LabelConfig.flip_tta)",
    )
    ap.add_argument("--per-log", action="store_true", help="also each log's figures apart")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args()

    import torch

    from autolabel.io.mcap_reader import SceneLogReader
    from autolabel.metrics import chamfer_ap, scene_patches
    from autolabel.pipeline import LabelConfig, label_scene
    from autolabel.predict import load_checkpoint

    torch.set_num_threads(args.threads)
    logs = _logs(args.logs)
    cfg = LabelConfig(
        write_recording=False,
        keyframe_hz=args.keyframe_hz,
        oracle=args.oracle,
        bev=bev_config(args),
        flip_tta=args.flip_tta,
    )
    if args.fusion_threshold is not None:
        cfg = replace(cfg, fusion=replace(cfg.fusion, threshold=args.fusion_threshold))
    if args.tracked is not None:
        from autolabel.grid import class_id

        names = [] if args.tracked == "none" else args.tracked.split(",")
        cfg = replace(
            cfg, fusion=replace(cfg.fusion, tracked_classes=tuple(class_id(n) for n in names))
        )
    if args.range_scale is not None:
        cfg = replace(cfg, fusion=replace(cfg.fusion, range_scale_m=args.range_scale))
    for item in args.fusion:
        field, _, value = item.partition("=")
        current = getattr(cfg.fusion, field, None)
        if not isinstance(current, (int, float)) or not value:
            sys.exit(f"--fusion {item!r}: expected FIELD=VALUE with a numeric FusionConfig field")
        cfg = replace(cfg, fusion=replace(cfg.fusion, **{field: type(current)(float(value))}))
    loaded = None
    if not args.oracle:
        loaded = load_checkpoint(args.model or ROOT / "autolabel" / "assets" / "polymap_default.pt")
    who_label = "oracle" if args.oracle else f"model {loaded.version}"
    print(
        f"{who_label}, {len(logs)} logs, keyframes at {cfg.keyframe_hz} Hz, window +-{cfg.bev.window_s} s{', moving objects dropped' if cfg.bev.drop_moving else ''}, fusion threshold {cfg.fusion.threshold}, range scale {cfg.fusion.range_scale_m} m, tracked classes {cfg.fusion.tracked_classes}"
        + "".join(f", {a}" for a in args.fusion)
    )

    per_frame: tuple[dict, dict] = ({}, {})
    fused: tuple[dict, dict] = ({}, {})
    logs_out = {}
    for log in logs:
        t0 = time.perf_counter()
        res = label_scene(log, model=loaded, config=cfg, out_dir=None)
        with SceneLogReader(log, require_lidar=False) as reader:
            gt_map = reader.gt_map()
        if gt_map is None or res.gt_frames is None:
            sys.exit(f"{log}: the log has no GT map")
        name = res.scene_id
        if name in logs_out:
            name = f"{name}@{log}"
        pf = (
            {f"{name}/{t}": v for t, v in res.frames.items()},
            {f"{name}/{t}": v for t, v in res.gt_frames.items()},
        )
        fp, fg = scene_patches(res.scene_map, gt_map, res.keyframe_poses, cfg.grid)
        fu = ({f"{name}/{t}": v for t, v in fp.items()}, {f"{name}/{t}": v for t, v in fg.items()})
        for pool, part in ((per_frame, pf), (fused, fu)):
            pool[0].update(part[0])
            pool[1].update(part[1])
        logs_out[name] = {
            "log": str(log),
            "keyframes": len(res.frames),
            "seconds": round(time.perf_counter() - t0, 1),
            "per_frame": chamfer_ap(*pf, canonical_order=True).to_dict(),
            "fused": chamfer_ap(*fu, canonical_order=True).to_dict(),
        }
        print(
            f"  {name}: {len(res.frames)} keyframes, {len(res.scene_map)} fused elements, {logs_out[name]['seconds']} s"
        )

    out = {
        "who": who_label,
        "keyframe_hz": cfg.keyframe_hz,
        "fusion": cfg.fusion.__dict__,
        "per_frame": chamfer_ap(*per_frame, canonical_order=True).to_dict(),
        "fused": chamfer_ap(*fused, canonical_order=True).to_dict(),
    }
    if args.per_log:
        out["per_log"] = logs_out
    print(
        f"\n{'logs':<24}{'protocol':<11}{'frames':>7}"
        + "".join(f"{'mAP@{' + s + '}':>18}" for s in SETS)
        + "   AP divider / crossing / boundary {"
        + SETS[0]
        + "}"
    )
    rows = [("all", out)] + (list(logs_out.items()) if args.per_log else [])
    for name, r in rows:
        short = name.removeprefix("av2-")
        short = short if len(short) <= 22 else f"{short[:14]}..{short[-6:]}"  # keep the seed
        print(
            _row(
                short,
                "per frame",
                len([t for t in per_frame[0] if name == "all" or t.startswith(name + "/")]),
                r["per_frame"],
            )
        )
        print(
            _row(
                short,
                "fused",
                len([t for t in fused[0] if name == "all" or t.startswith(name + "/")]),
                r["fused"],
            )
        )
    from autolabel.metrics import AP_ROW_LEGEND, ap_row_cells

    if any("*" in ap_row_cells(r[p], SETS)[0][0] for _, r in rows for p in ("per_frame", "fused")):
        print(AP_ROW_LEGEND)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
