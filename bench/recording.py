"""Review-recording benchmark: what the Rerun recording costs a labeling run, its size,
and what re-logging it with review states costs the server (the first GET recording.rrd after a
review; later GETs are served from the watermark cache).

    .venv/bin/python bench/recording.py [--seconds 20] [--points 20000]

Oracle labels on the straight test road (tests/helpers/scenes.py), with and without a recording.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from autolabel.pipeline import LabelConfig, label_scene  # noqa: E402
from autolabel.rerun_log import relog_review  # noqa: E402
from tests.helpers.scenes import write_straight_road_log  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--points", type=int, default=20_000, help="LiDAR points per sweep")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        log = write_straight_road_log(
            d / "road.mcap", seconds=args.seconds, points_per_sweep=args.points
        )
        runs = {}
        for write in (False, True):
            t0 = time.perf_counter()
            res = label_scene(
                log,
                model=None,
                config=LabelConfig(oracle=True, write_recording=write),
                out_dir=d / f"out-{write}",
            )
            runs[write] = (time.perf_counter() - t0, res)
        (t_off, _), (t_on, res) = runs[False], runs[True]
        rrd = res.files["recording"]
        n = res.summary["keyframes"]
        print(f"scene: {args.seconds:.0f} s, {args.points} points/sweep, {n} keyframes")
        print(f"label_scene without recording: {t_off:.2f} s; with: {t_on:.2f} s "
              f"(+{t_on - t_off:.2f} s, {(t_on - t_off) / n * 1000:.0f} ms/keyframe)")  # fmt: skip
        print(
            f"recording stage (summary timings_s.recording): {res.summary['timings_s'].get('recording', 0):.2f} s"
        )
        print(
            f"recording.rrd: {rrd.stat().st_size / 1e6:.1f} MB ({rrd.stat().st_size / n / 1e3:.0f} kB/keyframe)"
        )
        states = {e.element_id: "accepted" for e in res.scene_map}
        t0 = time.perf_counter()
        relog_review(rrd, d / "reviewed.rrd", res.scene_map, states)
        print(f"relog_review (first GET after a review): {time.perf_counter() - t0:.2f} s, "
              f"{(d / 'reviewed.rrd').stat().st_size / 1e6:.1f} MB")  # fmt: skip


if __name__ == "__main__":
    main()
