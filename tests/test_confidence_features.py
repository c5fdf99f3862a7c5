"""The confidence features (autolabel/confidence/features.py) computed on small hand-made cases,
and calibrator files of both formats (autolabel/confidence/calibrator.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from autolabel.bev import BEV_CHANNELS, HEIGHT_SCALE_M
from autolabel.confidence.calibrator import (
    COLUMNS,
    FORMAT,
    FORMAT_1,
    fit_class_model,
    load_calibrator,
)
from autolabel.confidence.features import (
    FAR_M,
    FRAME_FEATURES,
    FRAME_SUBSETS,
    FUSED_FEATURES,
    FUSED_SUBSETS,
    HEIGHT_STEP,
    NEAR_M,
    PAINT,
    PAINT_SUPPORT,
    frame_features,
    fused_features,
    height_step,
    paint_support,
    straightness,
    with_bev_evidence,
)
from autolabel.elements import MapElement, Pose, VectorMap
from autolabel.grid import BOUNDARY, CLASSES, DIVIDER, PED_CROSSING, BevGrid
from autolabel.tracing.vectorize import CLASS_PROB, MASK_AREA, MASK_PROB, PIECES

GRID = BevGrid()  # 60 m x 30 m at 0.3 m/px, rows along x


def _bev() -> np.ndarray:
    """A flat, fully observed road: intensity 0.2 with a little texture, height 0."""
    rng = np.random.default_rng(0)
    bev = np.zeros((len(BEV_CHANNELS), *GRID.shape), np.float32)
    bev[BEV_CHANNELS.index("observed")] = 1.0
    bev[BEV_CHANNELS.index("intensity_mean")] = 0.2 + 0.01 * rng.standard_normal(GRID.shape)
    return bev


def _col_of_y(y: float) -> int:
    return int(GRID.cell_of(np.array([[0.0, y]]))[1][0])


def _f(x: np.ndarray, name: str, table: tuple[str, ...] = FRAME_FEATURES) -> np.ndarray:
    return x[:, table.index(name)]


def test_paint_support_is_the_share_of_the_line_on_paint():
    bev = _bev()
    col = _col_of_y(2.0)
    # paint under the x > 0 half of a line along x at y = 2 m
    rows = GRID.cell_of(np.array([[15.0, 2.0]]))[0][0]
    bev[BEV_CHANNELS.index("intensity_mean"), : rows + 50, col] = 0.8  # rows count down from x_max
    line = MapElement(DIVIDER, [[-25.0, 2.0 - 0.15], [25.0, 2.0 - 0.15]])
    painted = MapElement(DIVIDER, [[1.0, 2.0 - 0.15], [25.0, 2.0 - 0.15]])
    bare = MapElement(DIVIDER, [[-25.0, -4.0], [25.0, -4.0]])
    assert paint_support(painted, bev, GRID) == pytest.approx(1.0)
    assert 0.3 < paint_support(line, bev, GRID) < 0.7
    assert paint_support(bare, bev, GRID) < 0.2
    assert np.isnan(paint_support(line, bev[:3], GRID))  # no LiDAR channels: nan


def test_height_step_reads_a_curb_not_a_painted_line():
    bev = _bev()
    col = _col_of_y(5.0)
    step = 0.15
    # everything at y > 5 m (columns left of the curb: u grows as y falls) 0.15 m higher
    bev[BEV_CHANNELS.index("height_mean"), :, :col] = step / HEIGHT_SCALE_M
    curb = MapElement(BOUNDARY, [[-20.0, 5.0], [20.0, 5.0]])
    assert height_step(curb, bev, GRID) == pytest.approx(step, abs=1e-4)
    reversed_curb = MapElement(BOUNDARY, [[20.0, 5.0], [-20.0, 5.0]])
    assert height_step(reversed_curb, bev, GRID) == pytest.approx(step, abs=1e-4)
    flat = MapElement(DIVIDER, [[-20.0, -3.0], [20.0, -3.0]])
    assert height_step(flat, bev, GRID) == pytest.approx(0.0, abs=1e-6)
    crossing = MapElement(PED_CROSSING, [[0.0, 0.0], [3.0, 0.0], [3.0, 6.0], [0.0, 6.0]])
    assert np.isnan(height_step(crossing, bev, GRID))
    bev[BEV_CHANNELS.index("observed")] = 0.0
    assert np.isnan(height_step(curb, bev, GRID))  # nothing seen: nan, not 0
    # with_bev_evidence writes all three as attrs
    (e,) = with_bev_evidence([curb], _bev(), GRID)
    assert float(e.attrs[HEIGHT_STEP]) == 0.0 and PAINT in e.attrs and PAINT_SUPPORT in e.attrs


def test_straightness_of_lines_and_crossings():
    assert straightness(MapElement(DIVIDER, [[0.0, 0.0], [10.0, 0.0]])) == pytest.approx(1.0)
    hook = MapElement(DIVIDER, [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    assert straightness(hook) == pytest.approx(10 / 30)
    rect = MapElement(PED_CROSSING, [[0.0, 0.0], [4.0, 0.0], [4.0, 8.0], [0.0, 8.0]])
    assert straightness(rect) == pytest.approx(1.0)
    tri = MapElement(PED_CROSSING, [[0.0, 0.0], [4.0, 0.0], [0.0, 8.0]])
    assert straightness(tri) == pytest.approx(0.5)


def _frame() -> list[MapElement]:
    """Two dividers 3.5 m apart, a weaker duplicate of the first 0.2 m off, a curb beside them
    and a slanted divider; query attrs on the first."""
    q = {CLASS_PROB: "0.9000", MASK_PROB: "0.8000", MASK_AREA: "400", PIECES: "2"}
    return [
        MapElement(DIVIDER, [[-20.0, 0.0], [20.0, 0.0]], score=0.72, attrs=q),
        MapElement(DIVIDER, [[-20.0, 0.2], [20.0, 0.2]], score=0.6),
        MapElement(DIVIDER, [[-20.0, 3.5], [20.0, 3.5]], score=0.8),
        MapElement(BOUNDARY, [[-25.0, 7.0], [25.0, 7.0]], score=0.9),
        MapElement(DIVIDER, [[-5.0, -12.0], [5.0, -2.0]], score=0.7),
    ]


def test_frame_features_of_a_small_frame():
    els = _frame()
    fused = VectorMap(tuple(), frame="map")
    x = frame_features(els, Pose.identity(), GRID, fused)
    assert x.shape == (len(els), len(FRAME_FEATURES))
    # the query's factors, its mask area and pieces; none for elements without query attrs
    assert _f(x, "class_prob")[0] == pytest.approx(0.9)
    assert _f(x, "mask_prob")[0] == pytest.approx(0.8)
    assert _f(x, "log_mask_area")[0] == pytest.approx(np.log1p(400))
    assert _f(x, "log_pieces")[0] == pytest.approx(np.log(2))
    assert _f(x, "query_seen").tolist() == [1, 0, 0, 0, 0]
    assert _f(x, "class_prob")[1] == 0.0
    # dominated: the weaker duplicate has a stronger element 0.2 m away; the stronger has none
    # within FAR_M (the divider 3.5 m off scores higher but lies beyond it)
    dom = _f(x, "dominated_distance")
    assert dom[1] == pytest.approx(0.2, abs=1e-6) and dom[0] == pytest.approx(FAR_M)
    assert _f(x, "duplicate_distance")[0] == pytest.approx(0.2, abs=1e-6)
    # the lane spacing: the divider at 3.5 m has the 0.2 m one 3.3 m away
    assert _f(x, "neighbour_distance")[2] == pytest.approx(3.3, abs=1e-6)
    # to the curb: 3.5 m and parallel; the slanted one's samples lie 9-19 m from it: none near
    bd, bp = _f(x, "boundary_distance"), _f(x, "boundary_parallel")
    assert bd[2] == pytest.approx(3.5, abs=1e-6) and bp[2] == pytest.approx(1.0, abs=1e-6)
    assert bd[4] == pytest.approx(NEAR_M) and bp[4] == 0.0
    assert bd[3] == pytest.approx(NEAR_M)  # the curb itself: no other boundary
    assert _f(x, "straightness").tolist() == pytest.approx([1.0] * 5)


def test_boundary_parallel_reads_the_angle():
    els = [
        MapElement(BOUNDARY, [[-25.0, 0.0], [25.0, 0.0]]),
        MapElement(DIVIDER, [[-2.0, -1.0], [2.0, 3.0]]),  # 45 degrees, within NEAR_M of it
    ]
    x = frame_features(els, Pose.identity(), GRID, VectorMap(tuple(), frame="map"))
    assert _f(x, "boundary_parallel")[1] == pytest.approx(np.cos(np.pi / 4), abs=1e-6)


def test_fused_features_read_the_frames_holding_an_element():
    fused_el = MapElement(DIVIDER, [[-10.0, 0.0], [10.0, 0.0]], score=0.8, element_id="s/0")
    scene_map = VectorMap((fused_el,), frame="map")
    poses = {"a": Pose.identity(), "b": Pose.identity(), "c": Pose.identity()}

    def held(score: float, cp: str) -> MapElement:
        attrs = {CLASS_PROB: cp, MASK_PROB: "0.5", PAINT_SUPPORT: "0.4", HEIGHT_STEP: "0.02"}
        return MapElement(DIVIDER, [[-10.0, 0.1], [10.0, 0.1]], score=score, attrs=attrs)

    frames = {"a": [held(0.6, "0.9")], "b": [held(0.8, "0.7")], "c": []}
    x = fused_features(scene_map, frames, poses, GRID)[0]
    get = dict(zip(FUSED_FEATURES, x, strict=True))
    assert get["agreement"] == pytest.approx(2 / 3)
    assert get["frame_score_mean"] == pytest.approx(0.7)
    assert get["frame_score_spread"] == pytest.approx(0.1)
    assert get["frame_class_prob"] == pytest.approx(0.8)
    assert get["frame_mask_prob"] == pytest.approx(0.5)
    assert get["frame_paint_support"] == pytest.approx(0.4)
    assert get["frame_height_step"] == pytest.approx(0.02)
    assert get["dominated_distance"] == pytest.approx(FAR_M)


def test_every_subset_names_known_features():
    for subsets, names in ((FRAME_SUBSETS, FRAME_FEATURES), (FUSED_SUBSETS, FUSED_FEATURES)):
        for cols in subsets.values():
            assert set(cols) <= set(names)


def _v1_file(path, names: tuple[str, ...]) -> None:
    """A format-1 calibrator (one feature list per level, models over all of it)."""
    w = np.zeros(len(names))
    w[names.index("score")] = 2.0
    model = {
        "mean": [0.5] * len(names),
        "std": [0.25] * len(names),
        "weights": w.tolist(),
        "bias": -0.5,
        "iso_x": [0.0, 1.0],
        "iso_y": [0.0, 1.0],
        "curve": [[0.985, 0.99, 30.0]],
    }
    obj = {
        "format": FORMAT_1,
        "model_version": "v1-model",
        "features": {"frame": list(names), "fused": list(FUSED_FEATURES[:11])},
        "fitted_on": ["a", "b"],
        "notes": {},
        "models": {
            "frame": {c: model for c in CLASSES},
            "fused": {c: None for c in CLASSES},
        },
    }
    path.write_text(json.dumps(obj))


def test_a_format_1_calibrator_is_read_by_feature_name(tmp_path):
    old = FRAME_FEATURES[:13]  # the features a format-1 file listed
    path = tmp_path / "old.calibrator.json"
    _v1_file(path, old)
    cal = load_calibrator(path, model_version="v1-model")
    x = np.random.default_rng(1).random((7, len(COLUMNS["frame"])))
    got = cal.predict("frame", DIVIDER, x)
    z = 2.0 * (x[:, FRAME_FEATURES.index("score")] - 0.5) / 0.25 - 0.5
    np.testing.assert_allclose(got, 1 / (1 + np.exp(-z)), atol=1e-12)
    assert cal.predict("fused", DIVIDER, x) is None
    assert cal.thresholds("frame", 0.98)["divider"] == 0.985
    # a feature this version does not compute: refused, named
    obj = json.loads(path.read_text())
    obj["features"]["frame"][3] = "moon_phase"
    path.write_text(json.dumps(obj))
    with pytest.raises(ValueError, match=r"does not compute \(moon_phase\): refit it"):
        load_calibrator(path)
    # a format-1 model whose weights do not match its level's list: malformed
    obj["features"]["frame"] = obj["features"]["frame"][:5]
    path.write_text(json.dumps(obj))
    with pytest.raises(ValueError, match="malformed calibrator at frame"):
        load_calibrator(path)
    obj["format"] = "autolabel-calibrator/9"
    path.write_text(json.dumps(obj))
    with pytest.raises(ValueError, match="calibrator/9"):
        load_calibrator(path)


def test_a_format_2_model_names_its_own_features(tmp_path):
    from autolabel.confidence.calibrator import Calibrator

    rng = np.random.default_rng(2)
    cols = ("score", "dominated_distance")
    x = rng.random((400, 2))
    y = rng.random(400) < x[:, 0]
    model, _ = fit_class_model(x, y, np.arange(400) % 4, cols)
    cal = Calibrator("v2", {"frame": {c: model for c in CLASSES}, "fused": dict.fromkeys(CLASSES)})
    path = tmp_path / "new.calibrator.json"
    cal.save(path)
    assert json.loads(path.read_text())["format"] == FORMAT
    back = load_calibrator(path)
    rows = np.zeros((400, len(FRAME_FEATURES)))
    rows[:, FRAME_FEATURES.index("score")] = x[:, 0]
    rows[:, FRAME_FEATURES.index("dominated_distance")] = x[:, 1]
    np.testing.assert_allclose(back.predict("frame", BOUNDARY, rows), model.predict(x))
    assert back.models["frame"]["boundary"].features == cols
    with pytest.raises(ValueError, match="1 feature names for 2 columns"):
        fit_class_model(x, y, np.arange(400) % 4, ("score",))


def test_the_feature_set_with_the_lowest_drive_loss_is_chosen_without_the_excluded():
    from autolabel.confidence.calibrator import fit_calibrator

    rng = np.random.default_rng(3)
    n = 2400
    names = ("score", "dominated_distance", "paint_contrast")
    x = rng.normal(size=(n, 3))
    # rightness follows the first two features; the third is noise
    y = rng.random(n) < 1 / (1 + np.exp(-(1.5 * x[:, 0] - 1.5 * x[:, 1])))
    cls = np.where(np.arange(n) % 2, BOUNDARY, DIVIDER)
    groups = np.arange(n) % 8
    subsets = {"one": ("score",), "two": ("score", "dominated_distance"), "three": names}
    data = {lv: (x, cls, y, groups) for lv in ("frame", "fused")}
    cal, _ = fit_calibrator(
        "v",
        {"frame": names, "fused": names},
        data,
        subsets={"frame": subsets},
        excluded={"boundary": ("paint_contrast",)},
    )
    chosen = cal.notes["chosen"]["frame"]
    # the informative pair beats the score alone
    assert chosen["divider"]["features"] in ("two", "three")
    assert chosen["divider"]["drive_log_loss"] < 0.6
    # a curb's model never reads the excluded feature: "three" is "two"'s twin without it
    assert chosen["boundary"]["features"] == "two"
    assert cal.models["frame"]["boundary"].features == ("score", "dominated_distance")
