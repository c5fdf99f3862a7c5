"""`autolabel calibrate DRIVE... --model CKPT`: refit the checkpoint's confidence calibrator.

Labels each drive (scene logs with a GT map: simulated drives that are neither training nor
evaluation drives, recipes/calibration_drives.sh) with the model, scores every per-frame and
fused element against the GT, fits the calibrator (autolabel/confidence/calibrator.py) and
writes it beside the checkpoint (`<stem>.calibrator.json`) unless -o says where.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import pickle
from pathlib import Path
from typing import TYPE_CHECKING

from autolabel.cli import UserError

if TYPE_CHECKING:
    from autolabel.confidence.drives import LabeledDrive


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "drives", type=Path, nargs="+", help="scene logs (MCAP with GT) or directories of them"
    )
    p.add_argument("--model", type=Path, required=True, help="checkpoint to calibrate")
    p.add_argument(
        "-o", "--out", type=Path, help="calibrator file (default: beside the checkpoint)"
    )
    p.add_argument(
        "--cache",
        type=Path,
        default=Path("runs/calibration_cache"),
        help="where each drive's rows are cached (per log and model version)",
    )
    p.add_argument(
        "--precision", type=float, default=0.98, help="auto-accept precision target to report"
    )


# the cache key's version: 2 = per-frame elements carry their paint contrast; 3 = and their
# paint support, height step, query attrs (class and mask probability, mask area) and pieces
_CACHE_VERSION = "3"


def _key(log_path: Path, model_version: str) -> str:
    st = log_path.stat()
    ident = f"{_CACHE_VERSION}|{log_path.resolve()}|{st.st_size}|{model_version}"
    return hashlib.sha1(ident.encode()).hexdigest()[:16]


def labeled_drive(log_path: Path, model, *, cache_dir: Path | None = None) -> LabeledDrive:  # type: ignore[no-untyped-def]
    """Label one log with GT as `autolabel label` does (raw scores, no recording; `model` a
    LoadedModel), cached per (log, model version) under `cache_dir` (a pickle of our own
    labels: the cache is this machine's, never shipped)."""
    log_path = Path(log_path)
    cached = (
        cache_dir / f"{log_path.stem}-{_key(log_path, model.version)}.pkl" if cache_dir else None
    )
    if cached is not None and cached.exists():
        with cached.open("rb") as f:
            return pickle.load(f)  # noqa: S301 (our own cache file)
    from autolabel.confidence.drives import LabeledDrive
    from autolabel.io.mcap_reader import SceneLogReader
    from autolabel.pipeline import LabelConfig, label_scene

    config = LabelConfig(write_recording=False, calibrated=False, auto_accept_precision=None)
    result = label_scene(log_path, model=model, config=config, out_dir=None)
    with SceneLogReader(log_path, require_lidar=False) as reader:
        gt_map = reader.gt_map()
    if gt_map is None or result.gt_frames is None:
        raise ValueError(f"{log_path}: calibration needs a log with a ground-truth map")
    drive = LabeledDrive(
        log_path.stem,
        result.frames,
        result.gt_frames,
        result.scene_map,
        gt_map,
        result.keyframe_poses,
    )
    if cached is not None:
        cached.parent.mkdir(parents=True, exist_ok=True)
        tmp = cached.with_name(f".{cached.name}.tmp")
        with tmp.open("wb") as f:
            pickle.dump(drive, f)
        tmp.replace(cached)
    return drive


def drive_logs(paths: list[Path]) -> list[Path]:
    """Scene logs named directly or found (*.mcap) in the directories given, in order."""
    logs: list[Path] = []
    for p in paths:
        if p.is_dir():
            found = sorted(p.glob("*.mcap"))
            if not found:
                raise UserError(f"{p}: no scene log (*.mcap) in it")
            logs += found
        elif p.is_file():
            logs.append(p)
        else:
            raise UserError(f"no such drive: {p}")
    return logs


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from autolabel.confidence.calibrator import calibrator_path, fit_calibrator
    from autolabel.confidence.drives import drive_rows
    from autolabel.confidence.features import (
        EXCLUDED,
        FRAME_FEATURES,
        FRAME_SUBSETS,
        FUSED_FEATURES,
        FUSED_SUBSETS,
    )
    from autolabel.confidence.report import level_report
    from autolabel.predict import load_checkpoint

    if not args.model.is_file():
        raise UserError(f"no checkpoint at {args.model}")
    logs = drive_logs(args.drives)
    model = load_checkpoint(args.model)
    drives = []
    for k, log in enumerate(logs):
        print(f"[{k + 1}/{len(logs)}] {log}", flush=True)
        drives.append(drive_rows(labeled_drive(log, model, cache_dir=args.cache)))
    data = {}
    for level in ("frame", "fused"):
        rows = [getattr(d, level) for d in drives]
        data[level] = (
            np.concatenate([r.x for r in rows]),
            np.concatenate([r.class_ids for r in rows]),
            np.concatenate([r.right for r in rows]),
            np.concatenate([np.full(len(r.right), i) for i, r in enumerate(rows)]),
        )
    cal, oof = fit_calibrator(
        model.version,
        {"frame": FRAME_FEATURES, "fused": FUSED_FEATURES},
        data,
        subsets={"frame": FRAME_SUBSETS, "fused": FUSED_SUBSETS},
        excluded=EXCLUDED,
        fitted_on=[d.name for d in drives],
    )
    out = args.out or calibrator_path(args.model)
    cal.save(out)
    report = {}
    for level in ("frame", "fused"):
        x, cls, right, _ = data[level]
        report[level] = level_report(cal, level, oof[level], cls, right, args.precision)
    summary = {
        "calibrator": str(out),
        "model_version": model.version,
        "drives": len(drives),
        "chosen": cal.notes["chosen"],
        "leave_one_drive_out": report,
    }
    print(json.dumps(summary, indent=1))
    return 0
