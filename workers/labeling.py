"""The ONE place the job runner calls the labeling library: `autolabel.pipeline.label_scene`.

What labels (`Models`): a given checkpoint, else the shipped model of the setting each log feeds
(the selection `autolabel label` makes, autolabel/model/shipped.py), or, asked for explicitly,
oracle labels (`LabelConfig(oracle=True)`: the log's GT map rasterized, vectorized and fused like
predictions), which is what the service tests run. The runner only sees a `LabelOutcome`, so a
change of the pipeline's result touches this file.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from autolabel.elements import GeoOrigin, VectorMap

log = logging.getLogger(__name__)

Progress = Callable[[float, str], None]


@dataclass(frozen=True)
class LabelOutcome:
    """What one successful run hands to the store. `vector_map` is in the map frame."""

    vector_map: VectorMap
    origin: GeoOrigin | None
    summary: dict[str, Any]
    # file name (map.geojson, frames.json, recording.rrd, ...) -> path in the run's directory
    files: dict[str, Path]
    model_version: str
    config: dict[str, Any] = field(default_factory=dict)
    # (min_x, min_y, max_x, max_y) map-frame metres that the drive observed.
    extent_m: tuple[float, float, float, float] | None = None


class Models:
    """The models of one worker process, each loaded once: `checkpoint` for every log, or with
    none the shipped model of each log's setting (LiDAR, camera; loaded at its first log), or
    nothing with `oracle`."""

    def __init__(
        self, *, oracle: bool, checkpoint: Path | None, device: str = "auto", index: int = 0
    ) -> None:
        if oracle and checkpoint is not None:
            raise ValueError("oracle labels and a checkpoint exclude each other: pick one")
        self.oracle = oracle
        self.checkpoint = checkpoint
        self.device = device
        self.index = index
        self._loaded: dict[Path, Any] = {}
        if checkpoint is not None:
            self._load(checkpoint)

    def describe(self) -> str:
        if self.oracle:
            return "oracle labels from the log's GT map"
        if self.checkpoint is not None:
            return f"checkpoint {self.checkpoint}"
        return "the shipped model of each log's input setting (autolabel/model/shipped.py)"

    def for_log(self, log_path: Path) -> Any | None:
        """The model that labels `log_path` (None: oracle). A log that feeds no shipped model
        raises ValueError / FileNotFoundError: bad input for the runner."""
        if self.oracle:
            return None
        if self.checkpoint is not None:
            return self._loaded[self.checkpoint]
        from autolabel.model.shipped import shipped_model_for

        return self._load(shipped_model_for(log_path))

    def configured_checkpoint(self) -> Any | None:
        """The model loaded from `checkpoint` (None without one)."""
        return None if self.checkpoint is None else self._loaded[self.checkpoint]

    def _load(self, path: Path) -> Any:
        if path not in self._loaded:
            model = load_model(path, device=self.device, index=self.index)
            assert model is not None
            log.info("model %s loaded on %s", path.name, next(model.model.parameters()).device)
            self._loaded[path] = model
        return self._loaded[path]


def load_model(checkpoint: Path | None, *, device: str = "auto", index: int = 0) -> Any | None:
    """Load the segmentation model once per worker process (None: oracle labels), on `device`
    (auto | cpu | cuda | cuda:N; `index` = this process's number on the machine, which spreads
    `auto`/`cuda` processes over the GPUs)."""
    if checkpoint is None:
        return None
    # torch lives behind these imports
    from autolabel.model.checkpoint import load_checkpoint
    from autolabel.model.device import resolve_device

    return load_checkpoint(checkpoint, device=resolve_device(device, index=index))


def label_log(
    log_path: Path,
    *,
    model: Any | None,
    out_dir: Path,
    progress: Progress | None = None,
    batch_size: int = 8,
    scene_key: str | None = None,
    version: int = 1,
    grpc_url: str | None = None,
    auto_accept_precision: float | None = None,
) -> LabelOutcome:
    """Label one scene log into `out_dir`, `batch_size` keyframes per model call. Bad input
    raises ValueError (SceneLogError).

    `scene_key` names the scene in element ids and the Rerun recording id (`<scene_key>:v<version>`;
    default: the log's name); with `grpc_url` the recording is also streamed live to that hub.
    `auto_accept_precision`: fused elements confident enough for it come out auto-accepted
    (None: none does)."""
    from autolabel.pipeline import LabelConfig, label_scene

    config = LabelConfig(
        oracle=model is None, batch_size=batch_size, auto_accept_precision=auto_accept_precision
    )
    result = label_scene(
        log_path,
        model=model,
        config=config,
        out_dir=out_dir,
        progress=progress,
        scene_id=scene_key,
        version=version,
        grpc_url=grpc_url,
    )
    grid = config.grid
    # The observed area: every keyframe's patch (its half-diagonal around the ego position).
    reach_m = math.hypot(
        max(abs(grid.x_min_m), abs(grid.x_max_m)), max(abs(grid.y_min_m), abs(grid.y_max_m))
    )
    xy = [p.translation[:2] for p in result.keyframe_poses.values()]
    extent = (
        (
            min(float(p[0]) for p in xy) - reach_m,
            min(float(p[1]) for p in xy) - reach_m,
            max(float(p[0]) for p in xy) + reach_m,
            max(float(p[1]) for p in xy) + reach_m,
        )
        if xy
        else None
    )
    return LabelOutcome(
        vector_map=result.scene_map,
        origin=result.scene_map.origin,
        summary=dict(result.summary),
        files={Path(p).name: Path(p) for p in result.files.values()},
        model_version=str(result.model_version),
        config=json.loads(json.dumps(config.to_dict(), default=str)),
        extent_m=extent,
    )
