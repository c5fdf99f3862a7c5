"""recipes/report_table.py: the report table reads each bench's figures as the bench wrote them
(scene_accuracy / accuracy JSON, the real_vs_sim and infer_speed logs), puts the real sweeps
beside the mean of the simulated logs at the same window, and marks what is not measured."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from ap_cases import worked_case

from autolabel.metrics import chamfer_ap
from autolabel.model.checkpoint import save_checkpoint
from autolabel.model.polymap import build_model, tiny_config

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("report_table", ROOT / "recipes" / "report_table.py")
rt = importlib.util.module_from_spec(_spec)
sys.modules["report_table"] = rt  # dataclasses look their module up
_spec.loader.exec_module(rt)

# two real rows and two simulated ones per window, as experiments/real_vs_sim.py prints them
REAL_LOG = """\
moving objects drop; model 01f82d0c7bba; mAP {0.5,1.0,1.5} / {0.2,0.5,1.0}, AP divider / crossing / boundary {0.5,1.0,1.5}
log                                window sweeps offset m   mAP A   mAP B   div / ped / bnd   GT / pred per class   false curb m
runs/eval_sim2/real/7fab2350.mcap     0.00      1     0.00   0.236   0.111   0.000 / 0.042 / 0.667   4/14 4/3 4/9   12.0
runs/eval_sim2/real/7fab2350.mcap     0.15      2     0.00   0.120   0.037   0.000 / 0.139 / 0.222   4/10 4/5 4/26   30.5
-3b7e-a39d-6937a4c1bede_s0900.mcap    0.00      1     0.01   0.463   0.263   0.554 / 0.000 / 0.833   4/12 4/4 4/8   0.0
-3b7e-a39d-6937a4c1bede_s0900.mcap    0.15      3     0.01   0.465   0.302   0.395 / 0.000 / 1.000   4/13 4/4 4/4   0.0
-3b7e-a39d-6937a4c1bede_s0901.mcap    0.00      1     0.01   0.321   0.176   0.379 / 0.000 / 0.583   4/10 4/4 4/5   1.5
-3b7e-a39d-6937a4c1bede_s0901.mcap    0.15      3     0.01   0.509   0.324   0.528 / 0.000 / 1.000   4/11 4/4 4/4   nan
"""


@pytest.fixture()
def ap() -> dict:
    return chamfer_ap(*worked_case(), canonical_order=True).to_dict()


def test_real_rows_and_ratio(tmp_path: Path) -> None:
    rows = rt.real_rows(REAL_LOG)
    assert [(r.window_s, r.sweeps) for r in rows[:2]] == [(0.0, 1), (0.15, 2)]
    assert rows[0].classes == (0.0, 0.042, 0.667)
    (tmp_path / "v_real.log").write_text(REAL_LOG)
    text = "\n".join(rt.table(tmp_path, "v"))
    # one sweep: 0.236 against the mean (0.463 + 0.321) / 2 = 0.392
    assert "| real sweeps of 7fab2350, +-0 s (1 real sweep) | one keyframe | 0.236 |" in text
    assert "(2, 1/1 sweeps), mean; real / simulated | one keyframe | 0.392; ratio 0.60 |" in text
    assert "(2, 3/3 sweeps), mean; real / simulated | one keyframe | 0.487; ratio 0.25 |" in text


def test_real_log_without_rows_is_an_error() -> None:
    with pytest.raises(ValueError, match="no figure rows"):
        rt.real_rows("moving objects drop\nlog window\n")


def test_scene_and_frame_figures_and_missing_rows(tmp_path: Path, ap: dict) -> None:
    (tmp_path / "v_tune.json").write_text(json.dumps({"per_frame": ap, "fused": ap}))
    (tmp_path / "v_acc_r.json").write_text(
        json.dumps({"num_frames": 96, "model": {"chamfer_ap": ap}})
    )
    lines = rt.table(tmp_path, "v")
    cells = f"{ap['mAP'][rt.A]:.3f} | " + " / ".join(
        f"{ap['class_ap'][rt.A][c]:.3f}" for c in rt.CLASSES
    )
    assert f"| tuning drives (4 unseen procedural worlds) | per frame | {cells} |" in lines
    assert f"| tuning drives (4 unseen procedural worlds) | fused scene | {cells} |" in lines
    assert f"| `val_av2_r_w2s` (AV2 validation, seed 900), 96 kf | per frame | {cells} |" in lines
    missing = [line for line in lines if "not measured yet" in line]
    assert len(missing) == 5  # Lanelet2, AV2 logs, pooled, real, inference
    assert all(line.count("|") == 5 for line in lines)  # four columns in every row


def test_frame_figures_of_several_models_is_an_error(tmp_path: Path, ap: dict) -> None:
    path = tmp_path / "x.json"
    path.write_text(json.dumps([{"model": {"chamfer_ap": ap}}] * 2))
    with pytest.raises(ValueError, match="2 models"):
        rt.frame_figures(path)


def test_infer_speed_log_of_the_bench(tmp_path: Path) -> None:
    torch.manual_seed(0)
    ckpt = tmp_path / "tiny.pt"
    save_checkpoint(
        ckpt, build_model(tiny_config()).eval(), tiny_config(), meta={"channels": ["a"] * 8}
    )
    out = subprocess.run(
        [
            sys.executable,
            "bench/infer_speed.py",
            "--model",
            str(ckpt),
            "--batch",
            "1",
            "--repeats",
            "1",
            "--threads",
            "1",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    ms = rt.infer_ms(out)
    assert {"forward", "predict_instances (score > 0.5)"} <= set(ms)
    (tmp_path / "v_infer.log").write_text(out)
    (row,) = [line for line in rt.table(tmp_path, "v") if line.startswith("| inference")]
    assert f"{ms['forward']:.1f} / {ms['predict_instances (score > 0.5)']:.1f}" in row
