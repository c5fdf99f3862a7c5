"""The shipped checkpoints, one per input setting, and which of them labels a given log.

`autolabel label` without `--model` reads what the log carries and takes the shipped model of
the setting it picks: LiDAR whenever the log has sweeps (the LiDAR model is the best measured
one, docs/MODEL.md), the camera model for a log with cameras only; `--input` forces a setting
(`--input fused` for the fused model on a log with both). The model cards are in docs/MODEL.md.
"""

from __future__ import annotations

from pathlib import Path

from autolabel.model_input import INPUT_KINDS, InputKind

ASSETS = Path(__file__).resolve().parents[1] / "assets"
SHIPPED: dict[InputKind, Path] = {
    "lidar": ASSETS / "polymap_default.pt",
    "camera": ASSETS / "polymap_camera.pt",
    "fused": ASSETS / "polymap_fused.pt",
}
DEFAULT_MODEL = SHIPPED["lidar"]
# with both sensors in the log, the first of these that the log can feed
AUTO_ORDER: tuple[InputKind, ...] = ("lidar", "fused", "camera")


def shipped_setting(requested: str, *, has_lidar: bool, has_cameras: bool, where: str) -> InputKind:
    """The setting whose shipped model labels a log with these sensors (`requested`: auto or a
    setting to force). ValueError names what the log lacks."""
    if requested != "auto":
        if requested not in INPUT_KINDS:
            raise ValueError(f"input must be auto or one of {INPUT_KINDS}, got {requested!r}")
        return requested  # type: ignore[return-value]  # the pipeline checks the log has it
    for kind in AUTO_ORDER:
        if (kind != "camera" and not has_lidar) or (kind != "lidar" and not has_cameras):
            continue
        return kind
    raise ValueError(f"{where} has neither LiDAR sweeps nor camera images")


def shipped_model_path(kind: InputKind) -> Path:
    """The shipped checkpoint of `kind`; FileNotFoundError when this install has none."""
    path = SHIPPED[kind]
    if not path.is_file():
        raise FileNotFoundError(f"no shipped {kind} model at {path}: pass --model CKPT")
    return path
