"""Draw cached keyframes as PNGs: a BEV channel (`intensity_mean` unless `--channel` names
another, e.g. `height_min` to see the kerbs) on the left, the same with the GT (thick: divider
green, crossing magenta, boundary blue) and the model's vectorized pieces (thin: divider red,
crossing yellow, boundary cyan) on the right. Unobserved cells are dark grey; x (forward) points
up. For looking at what `experiments/pieces.py` counts.

    .venv/bin/python experiments/draw_keyframes.py --val data/cache/val_av2_r_w2s [--token 7fab2350]
        [--model CKPT] [--class divider ...] [--every 8] [--scale 4] [--channel NAME] [--out runs/draw]
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from inference_knobs import predict_val, val_arguments  # noqa: E402

# BGR, per class id (divider, ped_crossing, boundary)
GT_COLOURS = ((0, 255, 0), (255, 0, 255), (255, 128, 0))
PRED_COLOURS = ((0, 0, 255), (0, 255, 255), (255, 255, 0))


def intensity_image(
    bev: np.ndarray, channels: list[str], scale: int, channel: str = "intensity_mean"
) -> np.ndarray:
    """`channel` stretched between the observed cells' 2nd and 99.5th percentiles, as a
    BGR image `scale` times the BEV's size."""
    import cv2

    inten = bev[channels.index(channel)]
    observed = bev[channels.index("observed")] > 0.5
    lo, hi = np.percentile(inten[observed], [2, 99.5]) if observed.any() else (0.0, 1.0)
    grey = np.clip((inten - lo) / max(hi - lo, 1e-6), 0, 1) * 255
    grey[~observed] = 40
    big = cv2.resize(
        grey.astype(np.uint8), None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST
    )
    return cv2.cvtColor(big, cv2.COLOR_GRAY2BGR)


def draw_elements(img: np.ndarray, elements, grid, scale: int, colours, thickness: int) -> None:
    """Polylines (crossings closed) of `elements` onto `img`, in place."""
    import cv2

    from autolabel.grid import POLYGON_CLASSES

    for e in elements:
        px = np.round(grid.to_px(e.points[:, :2]) * scale).astype(np.int32)
        closed = e.class_id in POLYGON_CLASSES
        cv2.polylines(img, [px], closed, colours[e.class_id], thickness, cv2.LINE_AA)


def main() -> int:
    import cv2

    from autolabel.grid import CLASSES, class_id
    from autolabel.tracing.vectorize import vectorize_instances

    ap = val_arguments(__doc__.split("\n")[0])
    ap.add_argument(
        "--class", dest="classes", action="append", choices=CLASSES, help="only these (repeatable)"
    )
    ap.add_argument("--every", type=int, default=8, help="draw every Nth keyframe")
    ap.add_argument("--scale", type=int, default=4, help="output pixels per BEV cell")
    ap.add_argument("--channel", default="intensity_mean", help="the BEV channel drawn")
    ap.add_argument("--out", type=Path, default=Path("runs/draw"))
    args = ap.parse_args()
    if args.every < 1 or args.scale < 1:
        ap.error("--every and --scale must be >= 1")
    keep = {class_id(c) for c in args.classes} if args.classes else set(range(len(CLASSES)))

    loaded, options, grid, samples, tiles = predict_val(args)
    channels = json.loads((args.val[0] / "channels.json").read_text())["channels"]
    if args.channel not in channels:
        ap.error(f"--channel {args.channel}: the cache has {', '.join(channels)}")
    args.out.mkdir(parents=True, exist_ok=True)
    for i, (s, t) in enumerate(zip(samples, tiles, strict=True)):
        if i % args.every:
            continue
        left = intensity_image(s.bev, channels, args.scale, args.channel)
        right = left.copy()
        gt = [e for e in s.elements if e.class_id in keep]
        pred = vectorize_instances(t.masks, t.class_ids, t.scores, grid, options=options)
        draw_elements(right, gt, grid, args.scale, GT_COLOURS, 2)
        draw_elements(
            right, [e for e in pred if e.class_id in keep], grid, args.scale, PRED_COLOURS, 1
        )
        path = args.out / (re.sub(r"[^A-Za-z0-9_.-]+", "_", s.token) + ".png")
        if not cv2.imwrite(str(path), np.concatenate([left, right], axis=1)):
            sys.exit(f"could not write {path}")
        print(path)
    print(
        f"model {loaded.version}: {len(range(0, len(samples), args.every))} keyframes drawn to {args.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
