"""What a worker labels with: the shipped model of each log's setting by default (as `autolabel
label`), a given checkpoint, or oracle labels only when asked for."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from autolabel.model.shipped import SHIPPED
from server.settings import Settings
from workers.labeling import Models

fx = sys.modules["autolabel_service_fixtures"]


def test_the_default_is_the_shipped_model_not_the_oracle(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path)
    assert settings.oracle is False and settings.checkpoint is None
    models = Models(oracle=settings.oracle, checkpoint=settings.checkpoint, device="cpu")
    log = fx.write_scene(tmp_path / "lidar.mcap", seconds=1.0)
    model = models.for_log(log)
    assert model is not None and model.channels is not None
    assert list(models._loaded) == [SHIPPED["lidar"]]
    assert models.for_log(log) is model  # loaded once per process


def test_oracle_only_when_asked_and_never_with_a_checkpoint(tmp_path: Path) -> None:
    log = fx.write_scene(tmp_path / "s.mcap", seconds=1.0)
    assert Models(oracle=True, checkpoint=None).for_log(log) is None
    with pytest.raises(ValueError, match="exclude each other"):
        Models(oracle=True, checkpoint=SHIPPED["lidar"])


def test_a_log_that_feeds_no_model_is_bad_input(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap")
    with pytest.raises(ValueError):
        Models(oracle=False, checkpoint=None).for_log(bad)


@pytest.mark.parametrize("command", ["serve", "worker"])
def test_help_names_the_shipped_default_and_the_oracle_flag(command: str) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "autolabel.cli", command, "--help"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=fx.REPO,
    ).stdout
    flat = " ".join(out.split())
    assert "--oracle" in flat and "shipped model" in flat
    assert "default: oracle" not in flat
