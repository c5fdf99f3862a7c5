"""`autolabel eval`: Chamfer AP of a MapTR-format prediction file against a GT file."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def _threshold_set(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"thresholds must be comma-separated metres, got {text!r}"
        ) from None
    if not values or any(not (v > 0) for v in values):
        raise argparse.ArgumentTypeError(f"thresholds must be positive metres, got {text!r}")
    return values


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--pred", required=True, help="predictions (MapTR result JSON, with confidence_level)"
    )
    parser.add_argument(
        "--gt", required=True, help="ground truth (same shape, no confidence_level)"
    )
    parser.add_argument(
        "--thresholds",
        type=_threshold_set,
        action="append",
        metavar="T1,T2,...",
        help="a Chamfer threshold set in metres; repeat for several sets "
        "(default: both 0.5,1.0,1.5 and 0.2,0.5,1.0)",
    )
    parser.add_argument(
        "--num-points", type=int, default=100, help="arc-length resampling points (MapTR: 100)"
    )
    parser.add_argument(
        "--no-buffer-prefilter",
        action="store_true",
        help="score every pair (StreamMapNet); default: MapTR's 2 m buffer pre-filter",
    )
    parser.add_argument(
        "--canonical-order",
        action="store_true",
        help="restart each ring at its smallest vertex, counter-clockwise, and run each polyline "
        "from its smaller end before resampling (AP then ignores the writer's start vertex); "
        "default: MapTR's order, the vertices as written",
    )
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def _table(report: dict[str, Any]) -> str:
    order = "canonical" if report["options"]["canonical_order"] else "as written (MapTR)"
    lines = []
    for set_key, class_ap in report["class_ap"].items():
        thresholds = set_key.split(",")
        head = (
            f"{'class':<14}"
            + "".join(f"{'AP@' + t:>9}" for t in thresholds)
            + f"{'AP':>9}{'gt':>8}{'pred':>8}"
        )
        lines.append(head)
        lines.append("-" * len(head))
        for name, ap in class_ap.items():
            per_thr = "".join(f"{report['ap'][name][t]:>9.3f}" for t in thresholds)
            counts = f"{report['counts']['gt'][name]:>8}{report['counts']['pred'][name]:>8}"
            lines.append(f"{name:<14}{per_thr}{ap:>9.3f}{counts}")
        lines.append(
            f"{'mAP @ ' + set_key:<{14 + 9 * len(thresholds)}}{report['mAP'][set_key]:>9.3f}"
        )
        lines.append("")
    lines.append(
        f"{report['counts']['samples']} samples; "
        f"{report['counts']['samples_without_pred']} without predictions; "
        f"resampled to {report['options']['num_points']} points; "
        f"buffer pre-filter {'on' if report['options']['buffer_prefilter'] else 'off'}; "
        f"vertex order {order}"
    )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from autolabel.maptr_format import check_same_frame, read_results
    from autolabel.metrics import DEFAULT_THRESHOLD_SETS, chamfer_ap

    pred = read_results(args.pred, require_scores=True)
    gt = read_results(args.gt, require_scores=False)
    check_same_frame(pred, gt)
    unknown = sorted(set(pred.samples) - set(gt.samples))
    if unknown:
        raise ValueError(
            f"{len(unknown)} predicted sample(s) are not in the GT file {args.gt}, "
            f"e.g. {unknown[0]!r}: are these files from the same split?"
        )
    sets = tuple(args.thresholds) if args.thresholds else DEFAULT_THRESHOLD_SETS
    result = chamfer_ap(
        pred.samples,
        gt.samples,
        threshold_sets=sets,
        num_points=args.num_points,
        buffer_prefilter=not args.no_buffer_prefilter,
        canonical_order=args.canonical_order,
    )
    report = result.to_dict()
    report["counts"]["samples"] = len(gt.samples)
    report["counts"]["samples_without_pred"] = len(set(gt.samples) - set(pred.samples))
    if args.json:
        json.dump(report, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(_table(report))
    return 0
