"""experiments/grow_decoder.py: the grown decoder repeats the trained layers, so its predictions up
to the old depth are the old model's, and the checkpoint it writes loads as the deeper config."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from autolabel.model.checkpoint import load_checkpoint, save_checkpoint
from autolabel.model.polymap import build_model, tiny_config

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location(
    "grow_decoder", ROOT / "experiments" / "grow_decoder.py"
)
grow = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(grow)


@pytest.fixture()
def trained(tmp_path: Path) -> Path:
    torch.manual_seed(0)
    model = build_model(tiny_config()).eval()
    path = tmp_path / "small.pt"
    save_checkpoint(path, model, tiny_config(), meta={"channels": ["a"] * 8})
    return path


def test_grown_model_repeats_the_old_refinement(trained: Path, tmp_path: Path) -> None:
    out = tmp_path / "grown.pt"
    subprocess.run(
        [
            sys.executable,
            str(ROOT / "experiments" / "grow_decoder.py"),
            str(trained),
            str(out),
            "--layers",
            "6",
        ],
        check=True,
        capture_output=True,
    )
    old, new = load_checkpoint(trained), load_checkpoint(out)
    assert new.config.decoder_layers == 6 and old.config.decoder_layers == 3
    assert "3 -> 6" in new.meta["grown_from"] and new.meta["channels"] == ["a"] * 8
    state = new.model.state_dict()
    for k, v in old.model.state_dict().items():
        assert torch.equal(state[k], v), k
    for rest in ("q_proj.weight", "norm.bias"):
        assert torch.equal(state[f"decoder.cross.4.{rest}"], state[f"decoder.cross.1.{rest}"])
    bev = torch.randn(2, 8, 64, 32)
    with torch.no_grad():
        p_old = old.model.eval()(bev, all_layers=True)
        p_new = new.model.eval()(bev, all_layers=True)
    assert len(p_old) == 4 and len(p_new) == 7
    for a, b in zip(p_old, p_new[:4], strict=False):
        assert torch.allclose(a["pred_logits"], b["pred_logits"], atol=1e-6)
        assert torch.allclose(a["pred_masks"], b["pred_masks"], atol=1e-5)
    assert not torch.allclose(p_new[4]["pred_masks"], p_new[3]["pred_masks"])


def test_refuses_a_shallower_decoder(trained: Path, tmp_path: Path) -> None:
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "experiments" / "grow_decoder.py"),
            str(trained),
            str(tmp_path / "x.pt"),
            "--layers",
            "3",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode != 0 and "must exceed the checkpoint's 3 decoder layers" in r.stderr
    assert not (tmp_path / "x.pt").exists()


def test_grow_state_needs_decoder_layers() -> None:
    with pytest.raises(ValueError, match="no decoder layers"):
        grow.grow_state({"backbone.x": torch.zeros(1)}, 3, 6)
