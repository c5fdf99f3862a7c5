"""Calibrated confidence (autolabel/confidence): the calibrator's parts, its file, the matching
it learns from, and the pipeline's scores, review states and summary with and without one."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from autolabel.confidence import AUTO_ACCEPTED, PENDING, assign_confidence, calibrator_for
from autolabel.confidence.calibrator import (
    LEVELS,
    auroc,
    calibrator_path,
    expected_calibration_error,
    fit_calibrator,
    fit_class_model,
    fit_isotonic,
    load_calibrator,
    precision_curve,
    threshold_from_curve,
)
from autolabel.confidence.features import FRAME_FEATURES, FUSED_FEATURES
from autolabel.elements import MapElement
from autolabel.grid import CLASSES
from autolabel.metrics import chamfer_ap, match_flags
from autolabel.model.shipped import DEFAULT_MODEL
from autolabel.pipeline import LabelConfig, label_scene
from tests.helpers.scenes import write_straight_road_log


def _synthetic(n: int, seed: int, f: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows whose rightness follows a known probability of the first two features."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, f))
    p = 1 / (1 + np.exp(-(2.0 * x[:, 0] - 1.0 * x[:, 1] + 0.5)))
    return x, rng.random(n) < p, p


def test_class_model_is_calibrated_on_fresh_rows():
    x, y, _ = _synthetic(3000, 0)
    model, oof = fit_class_model(x, y, np.arange(len(y)) % 5)
    xt, yt, pt = _synthetic(4000, 1)
    conf = model.predict(xt)
    assert expected_calibration_error(conf, yt) < 0.03
    assert np.abs(conf - pt).mean() < 0.05  # close to the true probability
    assert auroc(conf, yt) > 0.8
    # the leave-one-drive-out confidences are calibrated too (what thresholds are read from)
    assert expected_calibration_error(oof, y) < 0.04
    assert np.all(np.diff(model.iso_y) >= 0)


def test_isotonic_pools_violators():
    bx, by = fit_isotonic(np.array([0.1, 0.2, 0.3, 0.4]), np.array([0.0, 1.0, 0.0, 1.0]))
    assert by.tolist() == [0.0, 0.5, 1.0]
    assert bx.tolist() == pytest.approx([0.1, 0.25, 0.4])


def test_threshold_is_the_lowest_confidence_meeting_the_target_above_it():
    conf = np.r_[np.full(100, 0.99), np.full(100, 0.9), np.full(100, 0.5)]
    right = np.r_[np.ones(99), 0, np.ones(97), np.zeros(3), np.ones(50), np.zeros(50)].astype(bool)
    curve = precision_curve(conf, right)
    assert curve[:, 0].tolist() == [0.5, 0.9, 0.99]
    assert curve[:, 1].tolist() == pytest.approx([246 / 300, 196 / 200, 0.99])
    # 0.9 and up are right at 98 %, but an accepted element's own confidence must reach 0.98
    assert threshold_from_curve(curve, 0.98) == 0.99
    assert threshold_from_curve(curve, 0.9) == 0.9  # 196 of 200 at 0.9 and up
    assert threshold_from_curve(curve, 0.985) == 0.99
    assert threshold_from_curve(curve, 0.995) is None
    # all right at 0.9, but no element's confidence reaches 0.95: none is accepted
    assert threshold_from_curve(precision_curve(np.full(50, 0.9), np.ones(50, bool)), 0.95) is None
    # the cut is judged on all it accepts: a top block right at 93 % with 100 right below it
    top = precision_curve(
        np.r_[np.full(30, 1.0), np.full(100, 0.99)], np.r_[np.arange(30) > 1, np.ones(100)]
    )
    assert top[-1, 1] == pytest.approx(28 / 30) and threshold_from_curve(top, 0.98) == 0.99
    # too few elements above a confidence: no threshold there
    assert threshold_from_curve(precision_curve(conf[:10], right[:10]), 0.9) is None
    with pytest.raises(ValueError, match="precision target"):
        threshold_from_curve(curve, 1.5)


def test_auroc_and_ece_by_hand():
    r = np.array([False, False, True, True])
    assert auroc(np.array([0.1, 0.2, 0.8, 0.9]), r) == 1.0
    assert auroc(np.array([0.9, 0.8, 0.2, 0.1]), r) == 0.0
    assert auroc(np.full(4, 0.5), r) == 0.5
    assert (
        expected_calibration_error(np.array([0.25, 0.25, 0.25, 0.25]), np.array([1, 0, 0, 0]))
        == 0.0
    )
    assert expected_calibration_error(
        np.array([0.95] * 4), np.array([0, 0, 0, 0])
    ) == pytest.approx(0.95)


def _calibrator(version: str = "v-test"):  # type: ignore[no-untyped-def]
    data = {}
    for level, names in (("frame", FRAME_FEATURES), ("fused", FUSED_FEATURES)):
        x, y, _ = _synthetic(900, 3, len(names))
        cls = np.arange(900) % len(CLASSES)
        data[level] = (x, cls, y, np.arange(900) % 3)
    cal, _ = fit_calibrator(version, {"frame": FRAME_FEATURES, "fused": FUSED_FEATURES}, data)
    return cal


def test_calibrator_file_round_trips_and_refuses_another_model(tmp_path):
    cal = _calibrator()
    path = tmp_path / "m.calibrator.json"
    cal.save(path)
    back = load_calibrator(path, model_version="v-test")
    x, _, _ = _synthetic(50, 9, len(FUSED_FEATURES))
    for level in LEVELS:
        for c in range(len(CLASSES)):
            feats = x if level == "fused" else _synthetic(50, 9, len(FRAME_FEATURES))[0]
            np.testing.assert_allclose(
                back.predict(level, c, feats), cal.predict(level, c, feats), atol=1e-9
            )
    assert back.thresholds("fused", 0.9) == cal.thresholds("fused", 0.9)
    with pytest.raises(ValueError, match="fitted for model v-test, not v-other: refit it"):
        load_calibrator(path, model_version="v-other")
    path.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_calibrator(path)
    path.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(ValueError, match="not a calibrator file"):
        load_calibrator(path)
    assert calibrator_path(Path("a/b/polymap_default.pt")) == Path(
        "a/b/polymap_default.calibrator.json"
    )


def test_match_flags_follow_the_ap_matching():
    gt = {"t": [MapElement(0, [[0, 0], [10, 0]]), MapElement(0, [[0, 5], [10, 5]])]}
    pred = {
        "t": [
            MapElement(0, [[0, 0.2], [10, 0.2]], score=0.6),  # duplicate, lower score: FP
            MapElement(0, [[0, 0.1], [10, 0.1]], score=0.9),
            MapElement(0, [[0, 20], [10, 20]], score=0.95),  # nowhere near a GT
            MapElement(2, [[0, 5], [10, 5]], score=0.9),  # right place, class without GT
        ]
    }
    right, found = match_flags(pred, gt, threshold_m=1.0)
    assert right["t"].tolist() == [False, True, False, False]
    assert found["t"].tolist() == [True, False]
    # as many TPs as AP counts at 1.0 m: all-point AP with one TP among 3 dividers, 2 GT
    ap = chamfer_ap(pred, gt, threshold_sets=((1.0,),)).ap["divider"][1.0]
    assert ap == pytest.approx(0.5 * (1 / 2))


@pytest.fixture(scope="module")
def oracle(tmp_path_factory):  # type: ignore[no-untyped-def]
    d = tmp_path_factory.mktemp("conf")
    log = write_straight_road_log(d / "road.mcap", seconds=3.0, points_per_sweep=1500)
    return label_scene(
        log, model=None, config=LabelConfig(oracle=True, write_recording=False), out_dir=d / "out"
    )


def test_without_a_calibrator_the_raw_score_stays_and_summary_says_so(oracle):
    s = oracle.summary
    assert s["confidence"]["calibrated"] is False
    assert "oracle" in s["confidence"]["source"]
    assert s["auto_accept"]["enabled"] is False
    assert s["auto_accept"]["threshold"] == dict.fromkeys(CLASSES)
    assert s["auto_accept"]["accepted"] == 0 and s["auto_accept"]["pending"] == len(
        oracle.scene_map
    )
    fc = json.loads(oracle.files["geojson"].read_text())
    for f in fc["features"]:
        p = f["properties"]
        assert p["review_state"] == PENDING and p["confidence"] == p["score"]
    assert all(e.attrs["keyframes_covering"] != "0" for e in oracle.scene_map)


def test_a_calibrator_sets_confidence_and_review_states(oracle):
    cal = _calibrator()
    raw = {e.element_id: e.attrs["raw_score"] for e in oracle.scene_map}
    # the pipeline's output as input again: its scores are the raw ones (no calibrator)
    frames = {
        t: [replace(e, score=float(e.attrs["raw_score"])) for e in els]
        for t, els in oracle.frames.items()
    }
    out = assign_confidence(
        frames,
        oracle.scene_map,
        oracle.keyframe_poses,
        LabelConfig().grid,
        calibrator=cal,
        source="test",
        precision_target=0.6,
    )
    th = out.auto_accept["threshold"]
    assert out.confidence["calibrated"] and out.auto_accept["enabled"]
    assert th == cal.thresholds("fused", 0.6)
    for e in out.scene_map:
        assert e.attrs["raw_score"] == raw[e.element_id]
        t = th[e.class_name]
        assert e.attrs["review_state"] == (
            AUTO_ACCEPTED if t is not None and e.score >= t else PENDING
        )
    n = sum(e.attrs["review_state"] == AUTO_ACCEPTED for e in out.scene_map)
    assert out.auto_accept["accepted"] == n and out.auto_accept["pending"] == len(out.scene_map) - n
    scores = [e.score for els in out.frames.values() for e in els]
    assert scores != [e.score for els in frames.values() for e in els]
    assert all(0 <= s <= 1 for s in scores)
    off = assign_confidence(
        frames,
        oracle.scene_map,
        oracle.keyframe_poses,
        LabelConfig().grid,
        calibrator=cal,
        source="test",
        precision_target=None,
    )
    assert off.auto_accept["accepted"] == 0 and not off.auto_accept["enabled"]


def test_shipped_calibrator_belongs_to_the_shipped_model():
    from autolabel.predict import load_checkpoint

    model = load_checkpoint(DEFAULT_MODEL)
    cal, source = calibrator_for(model)
    assert cal is not None, source
    assert cal.model_version == model.version
    assert len(cal.fitted_on) >= 6
    # curbs are the class the calibration drives auto-accept at 98 % (docs/CONFIDENCE.md)
    assert cal.thresholds("frame", 0.98)["boundary"] is not None
    assert cal.thresholds("fused", 0.98)["boundary"] is not None


def test_shipped_model_labels_with_calibrated_confidence(tmp_path):
    import torch

    from autolabel.predict import load_checkpoint

    torch.set_num_threads(1)
    log = write_straight_road_log(tmp_path / "road.mcap", seconds=2.0, points_per_sweep=3000)
    model = load_checkpoint(DEFAULT_MODEL)
    r = label_scene(
        log, model=model, config=LabelConfig(write_recording=False), out_dir=tmp_path / "o"
    )
    s = r.summary
    assert s["confidence"]["calibrated"] is True
    aa = s["auto_accept"]
    assert aa["precision_target"] == 0.98 and set(aa["threshold"]) == set(CLASSES)
    assert aa["accepted"] + aa["pending"] == len(r.scene_map)
    frames = json.loads(r.files["frames"].read_text())["results"]
    got = [v["confidence_level"] for t in sorted(frames) for v in frames[t]]
    assert got == pytest.approx([e.score for t in sorted(r.frames) for e in r.frames[t]])
    assert any(
        abs(e.score - float(e.attrs["raw_score"])) > 1e-3 for els in r.frames.values() for e in els
    )
    fc = json.loads(r.files["geojson"].read_text())
    states = {f["properties"]["review_state"] for f in fc["features"]}
    assert states <= {AUTO_ACCEPTED, PENDING}
    # another model's checkpoint beside a calibrator fitted for this one is refused
    other = tmp_path / "other.pt"
    other.write_bytes(DEFAULT_MODEL.read_bytes())
    calibrator_path(other).write_text(
        calibrator_path(DEFAULT_MODEL).read_text().replace(model.version, "0123456789ab")
    )
    with pytest.raises(ValueError, match="fitted for model 0123456789ab"):
        calibrator_for(load_checkpoint(other))


def test_calibrate_cli_refits_beside_the_checkpoint_and_names_bad_drives(tmp_path, capsys):
    from autolabel.cli import main

    ckpt = tmp_path / "m.pt"
    ckpt.write_bytes(DEFAULT_MODEL.read_bytes())
    logs = tmp_path / "drives"
    logs.mkdir()
    for k in range(2):
        write_straight_road_log(logs / f"road{k}.mcap", seconds=2.0, points_per_sweep=3000, seed=k)
    cache = tmp_path / "cache"
    assert main(["calibrate", str(logs), "--model", str(ckpt), "--cache", str(cache)]) == 0
    out = capsys.readouterr().out
    report = json.loads(out[out.index("{") :])
    cal = load_calibrator(calibrator_path(ckpt))
    assert report["drives"] == 2 and cal.fitted_on == ("road0", "road1")
    assert cal.model_version == report["model_version"] and len(list(cache.glob("*.pkl"))) == 2
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["calibrate", str(empty), "--model", str(ckpt)]) == 2
    assert "no scene log (*.mcap)" in capsys.readouterr().err
    nogt = write_straight_road_log(
        tmp_path / "nogt.mcap", seconds=1.0, points_per_sweep=500, with_gt=False
    )
    assert main(["calibrate", str(nogt), "--model", str(ckpt), "--cache", str(cache)]) == 2
    assert "needs a log with a ground-truth map" in capsys.readouterr().err


def test_worker_labeling_passes_the_auto_accept_setting(tmp_path):
    import torch

    from autolabel.predict import load_checkpoint
    from workers.labeling import label_log

    torch.set_num_threads(1)
    log = write_straight_road_log(tmp_path / "road.mcap", seconds=2.0, points_per_sweep=3000)
    model = load_checkpoint(DEFAULT_MODEL)
    on = label_log(log, model=model, out_dir=tmp_path / "on", auto_accept_precision=0.98)
    off = label_log(log, model=model, out_dir=tmp_path / "off", auto_accept_precision=None)
    assert on.summary["auto_accept"]["enabled"] and on.config["auto_accept_precision"] == 0.98
    assert not off.summary["auto_accept"]["enabled"] and off.summary["auto_accept"]["accepted"] == 0
    assert {e.attrs["review_state"] for e in off.vector_map} == {PENDING}
    # the same labels: only the review states differ
    assert [e.score for e in on.vector_map] == [e.score for e in off.vector_map]
