"""The shipped default model (autolabel/assets/polymap_default.pt, docs/MODEL.md): it loads,
and on a simulated drive through a map it never saw it finds elements of the right classes
where the ground truth has them."""

from __future__ import annotations

import pytest
import torch

from autolabel.datagen import DatagenConfig, scene_samples
from autolabel.grid import CLASSES, BevGrid
from autolabel.maps import load_world
from autolabel.metrics import chamfer_ap
from autolabel.model.shipped import DEFAULT_MODEL
from autolabel.predict import load_checkpoint, predict_elements


@pytest.fixture(scope="module")
def frames():
    torch.set_num_threads(1)
    world = load_world("procedural:1000")  # the demo's map; training used procedural:0-7
    return list(scene_samples(world, seed=5, cfg=DatagenConfig(seconds=4.0, lidar="vlp32")))


def test_shipped_model_loads_with_its_card_config():
    loaded = load_checkpoint(DEFAULT_MODEL)
    assert DEFAULT_MODEL.stat().st_size <= 25 * 2**20
    assert loaded.config.in_channels == 8 and len(loaded.version) == 12
    assert loaded.meta.get("step", 0) > 0  # a trained model, not an initialisation


def test_shipped_model_finds_the_boundaries_of_an_unseen_map(frames):
    assert frames, "the simulated drive gave no keyframe"
    loaded = load_checkpoint(DEFAULT_MODEL)
    grid = BevGrid()
    pred = {}
    for s in frames:
        els = predict_elements(loaded.model, s.bev[None], grid)[0]
        assert all(0 <= e.class_id < len(CLASSES) and 0 < e.score <= 1 for e in els)
        pred[s.token] = els
    assert sum(len(v) for v in pred.values()) > 0
    ap = chamfer_ap(pred, {s.token: list(s.elements) for s in frames}).to_dict()
    # The shipped model (cc849990948d) scores 0.770 on these 9 keyframes (e14d95428836: 0.615);
    # an untrained one 0.
    assert ap["class_ap"]["0.5,1.0,1.5"]["boundary"] > 0.4, ap["class_ap"]
