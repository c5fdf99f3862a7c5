"""The report table of recipes/report_table.sh: one markdown table from the figures its benches
wrote under the evaluation folder (bench/scene_accuracy.py and bench/accuracy.py --json, the
logs of experiments/real_vs_sim.py and bench/infer_speed.py). It computes no metric: every
cell is a figure a bench printed or wrote; the only arithmetic is the real / simulated ratio
and the mean of the simulated logs it is taken against.

    python recipes/report_table.py runs/eval_sim2 PREFIX [--model MODEL.pt]
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

A = "0.5,1.0,1.5"
CLASSES = ("divider", "ped_crossing", "boundary")
# (file stem, the set's name in the table)
SCENE_SETS = (
    ("tune", "tuning drives (4 unseen procedural worlds)"),
    ("l2", "Lanelet2 drives (Karlsruhe, 3)"),
    ("av2_logs", "AV2 scene logs (3 logs x sensor seeds 900, 901)"),
)
FRAME_SETS = (
    ("acc_r", "`val_av2_r_w2s` (AV2 validation, seed 900)"),
    ("acc_pool", "`val_av2_r_w2s` + seed 901 (the keep rule's pooled set)"),
)
REAL_ROW = re.compile(
    r"^(?P<log>\S+)\s+(?P<window>\d+\.\d+)\s+(?P<sweeps>\d+)\s+(?P<offset>\d+\.\d+)"
    r"\s+(?P<map_a>\d+\.\d+)\s+(?P<map_b>\d+\.\d+)\s+(?P<div>\d+\.\d+) / (?P<ped>\d+\.\d+) / (?P<bnd>\d+\.\d+)"
)
INFER_ROW = re.compile(r"^(?P<name>.+?)\s+wall median\s+(?P<median>\d+\.\d+)")


@dataclass(frozen=True)
class Figures:
    """mAP A and AP A per class of one protocol on one set."""

    m_ap: float
    classes: tuple[float, float, float]
    frames: int | None = None


@dataclass(frozen=True)
class RealRow:
    log: str
    window_s: float
    sweeps: int
    m_ap: float
    classes: tuple[float, float, float]


def figures(d: dict, frames: int | None = None) -> Figures:
    """The mAP A and per-class AP A of a chamfer_ap dict (autolabel.metrics ChamferAP.to_dict)."""
    return Figures(d["mAP"][A], tuple(d["class_ap"][A][c] for c in CLASSES), frames)  # type: ignore[arg-type]


def scene_figures(path: Path) -> tuple[Figures, Figures]:
    """(per frame, fused) of a bench/scene_accuracy.py --json file."""
    d = json.loads(path.read_text())
    return figures(d["per_frame"]), figures(d["fused"])


def frame_figures(path: Path) -> Figures:
    """The model's per-frame figures of a bench/accuracy.py --json file (one model)."""
    d = json.loads(path.read_text())
    if isinstance(d, list):
        raise ValueError(f"{path}: figures of {len(d)} models, expected one")
    return figures(d["model"]["chamfer_ap"], d["num_frames"])


def real_rows(text: str) -> list[RealRow]:
    """The rows of an experiments/real_vs_sim.py log, the real log first."""
    rows = []
    for line in text.splitlines():
        m = REAL_ROW.match(line)
        if m:
            rows.append(
                RealRow(
                    m["log"],
                    float(m["window"]),
                    int(m["sweeps"]),
                    float(m["map_a"]),
                    (float(m["div"]), float(m["ped"]), float(m["bnd"])),
                )
            )
    if not rows:
        raise ValueError("no figure rows in the real_vs_sim log")
    return rows


def infer_ms(text: str) -> dict[str, float]:
    """Wall median ms per tile of each row of a bench/infer_speed.py log."""
    out = {
        m["name"].strip(): float(m["median"]) for m in map(INFER_ROW.match, text.splitlines()) if m
    }
    if not out:
        raise ValueError("no timing rows in the infer_speed log")
    return out


def _cells(f: Figures) -> str:
    return f"{f.m_ap:.3f} | " + " / ".join(f"{v:.3f}" for v in f.classes)


def table(folder: Path, prefix: str) -> list[str]:
    """The markdown lines of the report table of the figures `folder/PREFIX_*` that exist; a set
    whose figures are missing gets a row saying so."""
    lines = [
        "| set | protocol | mAP {0.5,1.0,1.5} | AP divider / crossing / boundary |",
        "|---|---|---|---|",
    ]
    missing = "not measured yet | "
    for stem, name in SCENE_SETS:
        path = folder / f"{prefix}_{stem}.json"
        if not path.exists():
            lines.append(f"| {name} | per frame / fused | {missing} |")
            continue
        pf, fu = scene_figures(path)
        lines.append(f"| {name} | per frame | {_cells(pf)} |")
        lines.append(f"| {name} | fused scene | {_cells(fu)} |")
    for stem, name in FRAME_SETS:
        path = folder / f"{prefix}_{stem}.json"
        if not path.exists():
            lines.append(f"| {name} | per frame | {missing} |")
            continue
        f = frame_figures(path)
        lines.append(f"| {name}, {f.frames} kf | per frame | {_cells(f)} |")
    path = folder / f"{prefix}_real.log"
    if not path.exists():
        lines.append(f"| real sweeps of 7fab2350 against simulated | one keyframe | {missing} |")
    else:
        rows = real_rows(path.read_text())
        real = rows[0]
        for w in sorted({r.window_s for r in rows}):
            r = next(r for r in rows if r.window_s == w and r.log == real.log)
            sims = [s for s in rows if s.window_s == w and s.log != real.log]
            sim = statistics.mean(s.m_ap for s in sims)
            sweeps = "/".join(str(s.sweeps) for s in sims)
            lines.append(
                f"| real sweeps of 7fab2350, +-{w:g} s ({r.sweeps} real sweep{'s' if r.sweeps != 1 else ''}) | one keyframe | "
                f"{_cells(Figures(r.m_ap, r.classes))} |"
            )
            lines.append(
                f"| the simulated logs at its pose ({len(sims)}, {sweeps} sweeps), mean; real / simulated | "
                f"one keyframe | {sim:.3f}; ratio {r.m_ap / sim:.2f} | "
                + " / ".join(f"{statistics.mean(s.classes[i] for s in sims):.3f}" for i in range(3))
                + " |"
            )
    path = folder / f"{prefix}_infer.log"
    if not path.exists():
        lines.append(f"| inference, ms per tile (batch 8, 2 threads; limit 50) | | {missing} |")
    else:
        text = path.read_text()
        ms = infer_ms(text)
        load = re.search(r"load average (\S+)", text)
        lines.append(
            "| inference, ms per tile (batch 8, 2 threads, wall median; limit 50) | "
            f"forward / predict_instances | {ms['forward']:.1f} / "
            f"{ms['predict_instances (score > 0.5)']:.1f} | load average {load[1] if load else '?'} |"
        )
    return lines


def code_commits(stamps: list[str]) -> list[str]:
    """The last commit that changed autolabel/ (the simulator and the code that labels) at each
    stamp's commit: inputs built at different commits of the same code name one."""
    out = {
        subprocess.run(
            ["git", "log", "-1", "--format=%h", s, "--", "autolabel"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        for s in stamps
    }
    return sorted(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folder", type=Path, help="the evaluation folder (runs/eval_NAME)")
    ap.add_argument("prefix", help="the figures' prefix (recipes/report_table.sh PREFIX)")
    ap.add_argument("--model", help="the model's file, named above the table")
    args = ap.parse_args()
    if not args.folder.is_dir():
        sys.exit(f"no evaluation folder {args.folder}")
    stamps = sorted(
        {p.read_text().split()[0] for p in args.folder.glob("*/SIMULATOR")}
        | {
            p.read_text().split()[0]
            for p in Path("data/cache", args.folder.name).glob("*/SIMULATOR")
        }
    )
    print(
        f"model {args.model or args.prefix}; inputs built at commit "
        f"{', '.join(s[:12] for s in stamps) or '(none built)'}"
        f"{'; autolabel/ as of ' + ', '.join(code_commits(stamps)) if stamps else ''}\n"
    )
    print("\n".join(table(args.folder, args.prefix)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
