"""Multi-frame fusion: per-keyframe instance masks -> one map-frame canvas -> scene instances.

Offline labeling sees every stretch of road from many keyframes. Rather than associating
vectors across frames (brittle for polylines that each frame sees only in part), we stay in
PolyMap's raster representation: each keyframe's per-class instance probabilities are warped
into a map-frame canvas and averaged over the keyframes whose patch covered the cell, each
vote weighted by the cell's distance from the ego (the model sees best close by). The fused
canvas is thresholded, split into connected instances and vectorized with the same per-class
rules as a single frame. Each real element then comes out once, at full length.

- `config`: FusionConfig, each default with the figure that chose it;
- `canvas`: MapCanvas, the tiled map-frame canvas: keyframes in, fused instances out;
- `instances`: FusedInstance(s), each a mask on a crop of the canvas;
- `boundary`: the curbs: cells near the covered edge are no evidence of a curb (off-road
  regions are carried a few cells past it and their outlines there dropped, as the
  single-frame rule replicates and drops the image edges), and two off-road regions meeting
  along a curb are kept apart by the seam their keyframes' instances leave between them;
- `tracks`: per-instance fusion of chosen classes (off by default; why, there);
- `scene`: vectorize_scene, the fused instances as the scene's map elements;
- `cells`: the canvas's cell arithmetic.
"""

from autolabel.fusion.boundary import drop_uncovered_runs
from autolabel.fusion.canvas import MapCanvas
from autolabel.fusion.config import FusionConfig
from autolabel.fusion.instances import FusedInstance, FusedInstances
from autolabel.fusion.scene import vectorize_scene

__all__ = [
    "FusedInstance",
    "FusedInstances",
    "FusionConfig",
    "MapCanvas",
    "drop_uncovered_runs",
    "vectorize_scene",
]
