"""Model checkpoints: weights with the ModelConfig embedded and a content hash as version.

A checkpoint file is a torch pickle of plain types only (loaded with weights_only=True):
  {"format": 1, "config": ModelConfig.to_dict(), "state_dict": ..., "model_version": str,
   "meta": dict of str -> JSON-able values, "train_state": optional, train.py's}
meta["channels"], when present, names the input channels the model was trained on (a list of
str, autolabel.model_input.INPUT_CHANNELS), so labeling builds that input and never feeds a
13-channel model 8 channels.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from autolabel.model.polymap import ModelConfig, PolyMapModel, build_model

CHECKPOINT_FORMAT = 1


def model_version(cfg: ModelConfig, state_dict: dict[str, torch.Tensor]) -> str:
    """A 12-hex-digit SHA-256 of the config and the weights: equal weights, equal version, so a
    re-run with the same model can be recognised and a changed model never reuses a version."""
    h = hashlib.sha256(json.dumps(cfg.to_dict(), sort_keys=True).encode())
    for name in sorted(state_dict):
        t = state_dict[name].detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}".encode())
        if t.numel():
            h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()[:12]


@dataclass(frozen=True)
class LoadedModel:
    model: PolyMapModel  # in eval mode
    config: ModelConfig
    version: str
    meta: dict[str, Any] = field(default_factory=dict)
    # the checkpoint file it was read from (its calibrator lives beside it: autolabel/confidence)
    path: Path | None = None

    @property
    def channels(self) -> tuple[str, ...] | None:
        """The input channel names recorded at training (meta["channels"]), or None."""
        ch = self.meta.get("channels")
        return tuple(ch) if ch is not None else None


def save_checkpoint(
    path: str | Path,
    model: PolyMapModel,
    cfg: ModelConfig,
    *,
    meta: dict[str, Any] | None = None,
    train_state: dict[str, Any] | None = None,
    channels: Sequence[str] | None = None,
) -> str:
    """Write the checkpoint atomically (temp file + rename, so a killed run never leaves a
    truncated file under the final name). Returns the model version. `channels`: the input
    channel names, stored as meta["channels"] (their count must be cfg.in_channels)."""
    if channels is not None and len(channels) != cfg.in_channels:
        raise ValueError(
            f"{len(channels)} channel names for a model with {cfg.in_channels} input channels"
        )
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    version = model_version(cfg, state)
    payload: dict[str, Any] = {
        "format": CHECKPOINT_FORMAT,
        "config": cfg.to_dict(),
        "state_dict": state,
        "model_version": version,
        "meta": dict(meta or {}),
    }
    if channels is not None:
        payload["meta"]["channels"] = [str(c) for c in channels]
    if train_state is not None:
        payload["train_state"] = train_state
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    return version


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The raw payload; ValueError when the file is not one of our checkpoints."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a torn or foreign file: say which, not a pickle traceback
        raise ValueError(f"{path} is not a readable checkpoint: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not an autolabel checkpoint (format {CHECKPOINT_FORMAT})")
    return payload


def load_checkpoint(path: str | Path, *, device: str | torch.device = "cpu") -> LoadedModel:
    """Build the model from the embedded config and load its weights (strictly), in eval mode,
    on `device` (a torch.device, or a name: cpu, cuda, cuda:N, auto; see autolabel.model.device).
    The weights are read on the CPU first, so a checkpoint saved on any device loads anywhere."""
    if not isinstance(device, torch.device):
        from autolabel.model.device import resolve_device

        device = resolve_device(device)
    payload = read_checkpoint(path)
    cfg = ModelConfig.from_dict(payload["config"])
    model = build_model(cfg)
    model.load_state_dict(payload["state_dict"])
    model.to(device)
    model.eval()
    return LoadedModel(
        model=model,
        config=cfg,
        version=payload["model_version"],
        meta=payload.get("meta", {}),
        path=Path(path),
    )
