"""`autolabel label SCENE.mcap -o OUT_DIR`: label one scene log without the service."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from autolabel.cli import UserError
from autolabel.commands.bev_input import add_bev_arguments, bev_config


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", type=Path, help="scene log (MCAP)")
    p.add_argument("-o", "--out", type=Path, required=True, help="output directory")
    p.add_argument(
        "--model",
        type=Path,
        help="checkpoint (default: the shipped model of the input setting the log feeds: "
        "LiDAR when it has sweeps, else camera; see --input)",
    )
    p.add_argument(
        "--oracle",
        action="store_true",
        help="vectorize the log's rasterized GT instead of predicting",
    )
    p.add_argument(
        "--input",
        choices=("auto", "lidar", "camera", "fused"),
        default="auto",
        help="model input: auto = what the model was trained on (its checkpoint's channels or "
        "input channel count), or without --model what the log has; lidar (8 channels), "
        "camera (5), fused (13) to force one",
    )
    p.add_argument(
        "--crs", choices=("wgs84", "local"), default="wgs84", help="map.geojson coordinates"
    )
    p.add_argument("--backend", choices=("potrace", "opencv"), default="potrace", help="tracer")
    p.add_argument("--batch", type=int, default=8, help="inference batch size")
    p.add_argument(
        "--flip-tta",
        action="store_true",
        help="also predict every keyframe mirrored in y and merge the two (twice the inference)",
    )
    add_bev_arguments(p)
    p.add_argument("--no-recording", action="store_true", help="skip the Rerun recording")
    p.add_argument(
        "--auto-accept-precision",
        type=float,
        default=0.98,
        help="auto-accept fused elements whose calibrated confidence reaches their class's "
        "threshold for this precision on the calibration drives (0: off)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def resolve_model(path: Path | None, scene: Path, requested: str = "auto"):
    """The checkpoint to label `scene` with (a LoadedModel): `path`, else the shipped model of
    the setting that the scene's sensors (and `requested`) pick (autolabel/model/shipped.py)."""
    from autolabel.predict import load_checkpoint

    if path is None:
        path = _shipped_for(scene, requested)
    if not path.is_file():
        raise UserError(f"no model at {path}: pass --model CKPT or use --oracle")
    return load_checkpoint(path)


def _shipped_for(scene: Path, requested: str) -> Path:
    from autolabel.io.errors import SceneLogError
    from autolabel.model.shipped import shipped_model_for

    try:
        return shipped_model_for(scene, requested)
    except (SceneLogError, ValueError, FileNotFoundError) as exc:
        raise UserError(str(exc)) from exc


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from autolabel.pipeline import LabelConfig, label_scene

    if not args.scene.is_file():
        raise UserError(f"{args.scene}: no such file")
    model = None if args.oracle else resolve_model(args.model, args.scene, args.input)
    cfg = LabelConfig(
        oracle=args.oracle,
        input=args.input,
        crs=args.crs,
        backend=args.backend,
        batch_size=args.batch,
        flip_tta=args.flip_tta,
        bev=bev_config(args),
        write_recording=not args.no_recording,
        auto_accept_precision=args.auto_accept_precision or None,
    )
    bar = tqdm(total=100, unit="%", disable=args.quiet, desc=args.scene.name)

    def progress(frac: float, what: str) -> None:
        bar.n = round(100 * frac)
        bar.set_postfix_str(what)
        bar.refresh()

    try:
        result = label_scene(
            args.scene, model=model, config=cfg, out_dir=args.out, progress=progress
        )
    finally:
        bar.close()
    s = result.summary
    print(
        f"{result.scene_id}: {s['keyframes']} keyframes ({s['input']} input), "
        f"{len(result.scene_map)} elements {s['counts']}"
    )
    conf, aa = s["confidence"], s["auto_accept"]
    print(
        f"confidence: {'calibrated' if conf['calibrated'] else 'raw scores'} ({conf['source']}); "
        f"auto-accepted {aa['accepted']} of {aa['accepted'] + aa['pending']}"
        + (f" at precision {aa['precision_target']}" if aa["enabled"] else "")
    )
    if "scene" in s:
        frame_map = s["per_frame"]["mAP"]["0.5,1.0,1.5"]
        scene_map = s["scene"]["mAP"]["0.5,1.0,1.5"]
        dup = s["scene"]["duplicate_rate"]
        print(
            f"mAP@{{0.5,1.0,1.5}} per frame {frame_map:.3f}, scene {scene_map:.3f}; duplicate rate {dup:.3f}"
        )
    print(json.dumps({k: str(v) for k, v in result.files.items()}, indent=2))
    return 0
