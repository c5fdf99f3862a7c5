"""The shipped checkpoints, one per input setting, and which of them labels a given log.

`autolabel label` without `--model` reads what the log carries and takes the shipped model of
the setting it picks: LiDAR whenever the log has sweeps (the LiDAR model is the best measured
one, docs/MODEL.md), the camera model for a log with cameras only; `--input` forces a setting
(`--input fused` for the fused model on a log with both). The model cards are in docs/MODEL.md.
"""

from __future__ import annotations

from pathlib import Path

from autolabel.model_input import InputKind

ASSETS = Path(__file__).resolve().parents[1] / "assets"
SHIPPED: dict[InputKind, Path] = {
    "lidar": ASSETS / "polymap_default.pt",
    "camera": ASSETS / "polymap_camera.pt",
    "fused": ASSETS / "polymap_fused.pt",
}
DEFAULT_MODEL = SHIPPED["lidar"]
# Which setting a log feeds: model_input.choose_input(requested, model_kind=None, ...), LiDAR
# first (a log with sweeps and cameras gets the LiDAR model unless --input says otherwise).


def shipped_model_for(scene: Path, requested: str = "auto") -> Path:
    """The shipped checkpoint that labels `scene`: the setting its sensors (and `requested`)
    pick, LiDAR first. SceneLogError (a ValueError) for an unreadable log, ValueError when it
    feeds no setting, FileNotFoundError when this install lacks that model. `autolabel label`
    and the service's workers both choose through here."""
    from autolabel.io.mcap_reader import SceneLogReader
    from autolabel.model_input import choose_input

    with SceneLogReader(scene, require_lidar=False) as reader:
        has_lidar, has_cameras = reader.has_lidar, bool(reader.image_topics)
    kind = choose_input(
        requested, model_kind=None, has_lidar=has_lidar, has_cameras=has_cameras, where=str(scene)
    )
    return shipped_model_path(kind)


def shipped_model_path(kind: InputKind) -> Path:
    """The shipped checkpoint of `kind`; FileNotFoundError when this install has none."""
    path = SHIPPED[kind]
    if not path.is_file():
        raise FileNotFoundError(f"no shipped {kind} model at {path}: pass --model CKPT")
    return path
