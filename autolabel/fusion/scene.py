"""The fused scene map: the canvas's instances vectorized in the map frame."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from autolabel.elements import MapElement
from autolabel.fusion.boundary import drop_uncovered_runs
from autolabel.fusion.canvas import MapCanvas
from autolabel.grid import BOUNDARY

if TYPE_CHECKING:
    from autolabel.tracing.outline import Backend
    from autolabel.tracing.vectorize import VectorizeOptions


def vectorize_scene(
    canvas: MapCanvas, *, scene_id: str, backend: Backend, options: VectorizeOptions
) -> list[MapElement]:
    """Vectorize the fused instances (map-frame metres): dividers and crossings each on a crop
    around it, all boundary regions together (junction splits and de-duplication look across
    them); then cut boundaries where they run along uncovered cells. Each element is numbered
    `<scene_id>/<k>` and carries the keyframes that saw it (`frames_seen`)."""
    from autolabel.tracing.vectorize import vectorize_instances

    fused = canvas.fuse()
    options = replace(options, divider_min_branch_m=canvas.cfg.divider_branch_m)
    groups = [[k] for k, inst in enumerate(fused.instances) if inst.class_id != BOUNDARY]
    boundaries = [k for k, inst in enumerate(fused.instances) if inst.class_id == BOUNDARY]
    if boundaries:
        groups.append(boundaries)
    out: list[MapElement] = []
    for idx in groups:
        masks, grid = fused.stacked(idx)
        els = vectorize_instances(
            masks,
            np.array([fused.instances[k].class_id for k in idx]),
            np.array([fused.instances[k].score for k in idx]),
            grid,
            backend=backend,
            score_threshold=0.0,
            options=options,
        )
        for el in els:
            for piece in drop_uncovered_runs(
                el, fused.uncovered, fused.grid, margin_px=canvas.cfg.uncovered_margin_px
            ):
                out.append(_with_attrs(piece, frames_seen=str(fused.frames_seen(piece))))
    return [_with_attrs(el, element_id=f"{scene_id}/{i:05d}") for i, el in enumerate(out)]


def _with_attrs(el: MapElement, *, element_id: str | None = None, **attrs: str) -> MapElement:
    return replace(el, element_id=element_id or el.element_id, attrs={**el.attrs, **attrs})
