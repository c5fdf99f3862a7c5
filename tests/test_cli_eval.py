"""`autolabel eval` end to end on files: the worked case, thresholds, options and errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ap_cases import rect, worked_case

from autolabel.cli import main
from autolabel.elements import MapElement
from autolabel.grid import PED_CROSSING
from autolabel.maptr_format import write_results
from autolabel.metrics_reference import reference_chamfer_ap


@pytest.fixture
def files(tmp_path: Path) -> tuple[Path, Path]:
    pred, gt = worked_case()
    write_results(tmp_path / "pred.json", pred, with_scores=True)
    write_results(tmp_path / "gt.json", gt, with_scores=False)
    return tmp_path / "pred.json", tmp_path / "gt.json"


def test_json_report_of_the_worked_case(files, capsys):
    pred, gt = files
    assert main(["eval", "--pred", str(pred), "--gt", str(gt), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["mAP"]["0.5,1.0,1.5"] == pytest.approx(0.611, abs=5e-4)
    assert report["mAP"]["0.2,0.5,1.0"] == pytest.approx(0.278, abs=5e-4)
    assert report["ap"]["divider"] == {"0.2": 0.0, "0.5": 0.5, "1.0": 1.0, "1.5": 1.0}
    assert report["counts"]["gt"] == {"divider": 1, "ped_crossing": 1, "boundary": 1}
    assert report["counts"]["pred"]["divider"] == 2
    assert report["options"] == {
        "num_points": 100,
        "buffer_prefilter": True,
        "canonical_order": False,
    }


def test_table_and_custom_thresholds(files, capsys):
    pred, gt = files
    assert main(["eval", "--pred", str(pred), "--gt", str(gt), "--thresholds", "1.0,1.5"]) == 0
    out = capsys.readouterr().out
    assert "AP@1.0" in out and "AP@0.5" not in out
    # divider 1, crossing 1, boundary 0.5 -> mAP 0.833
    assert "mAP @ 1.0,1.5" in out and "0.833" in out


def test_maptr_order_by_default_and_canonical_on_request(tmp_path, capsys):
    """A crossing predicted with its ring started at the opposite corner (CD 0.080 m as
    written, 0 once both rings restart at their smallest vertex): at 0.05 m it misses in
    MapTR's order and hits in the canonical one, and each agrees with the per-pair reference."""
    gt = {"s0": [rect(0.0, 0.0, 4.0, 4.0)]}
    ring = np.roll(gt["s0"][0].points[::-1], -1, axis=0)
    pred = {"s0": [MapElement(PED_CROSSING, ring, score=0.9)]}
    write_results(tmp_path / "pred.json", pred, with_scores=True)
    write_results(tmp_path / "gt.json", gt, with_scores=False)
    args = ["eval", "--pred", str(tmp_path / "pred.json"), "--gt", str(tmp_path / "gt.json")]
    args += ["--thresholds", "0.05,1.0", "--json"]
    for extra, canonical, at_005 in (([], False, 0.0), (["--canonical-order"], True, 1.0)):
        assert main(args + extra) == 0
        report = json.loads(capsys.readouterr().out)
        assert report["options"]["canonical_order"] is canonical
        assert report["ap"]["ped_crossing"] == {"0.05": at_005, "1.0": 1.0}
        ref = reference_chamfer_ap(pred, gt, thresholds=(0.05, 1.0), canonical_order=canonical)
        assert ref["ped_crossing"] == {0.05: at_005, 1.0: 1.0}
    assert main(args[:-1] + ["--canonical-order"]) == 0
    assert "vertex order canonical" in capsys.readouterr().out
    assert main(args[:-1]) == 0
    assert "vertex order as written (MapTR)" in capsys.readouterr().out


def test_malformed_prediction_is_reported_by_sample_and_field(files, tmp_path, capsys):
    pred, gt = files
    obj = json.loads(pred.read_text())
    del obj["results"]["s0"][1]["confidence_level"]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(obj))
    assert main(["eval", "--pred", str(bad), "--gt", str(gt)]) == 2
    err = capsys.readouterr().err
    assert "sample 's0' vector 1: missing field 'confidence_level'" in err


def test_unknown_prediction_sample_is_an_error(files, tmp_path, capsys):
    pred, gt = files
    obj = json.loads(pred.read_text())
    obj["results"]["elsewhere"] = obj["results"]["s0"]
    other = tmp_path / "other.json"
    other.write_text(json.dumps(obj))
    assert main(["eval", "--pred", str(other), "--gt", str(gt)]) == 2
    assert "'elsewhere'" in capsys.readouterr().err


def test_console_script_runs(files):
    pred, gt = files
    exe = Path(sys.executable).with_name("autolabel")
    out = subprocess.run(
        [str(exe), "eval", "--pred", str(pred), "--gt", str(gt), "--json", "--no-buffer-prefilter"],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    report = json.loads(out.stdout)
    assert report["options"]["buffer_prefilter"] is False
    assert report["mAP"]["0.5,1.0,1.5"] == pytest.approx(0.611, abs=5e-4)
