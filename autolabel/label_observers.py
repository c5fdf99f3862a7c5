"""What watches a labeling run without changing it: the seam between `label_scene` and the
Rerun review recording, the stage timings and the progress report.

An observer is told when the scene starts (its keyframes and GT map), sees the sweep stream
pass by (and may tap it, passing every sweep on unchanged), is told of each keyframe once it is
labeled, in keyframe order, then of the fused scene map, and last that the run is done. Each
stage of the run (`Stage`) runs inside every observer's `stage(name)` context, which is how the
timings are taken. `label_scene(observers=)` adds observers of the caller's own.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager, ExitStack, contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal, TypeVar

import numpy as np

from autolabel.elements import MapElement, Pose, VectorMap
from autolabel.grid import BevGrid

if TYPE_CHECKING:
    import rerun as rr

    from autolabel.keyframe_lidar import KeyframeLidarTap

Stage = Literal[
    "decode",  # the log's header, poses and GT map, then its sweeps and images as they stream
    "bev",  # the keyframes' model inputs, less the decoding they pull
    "inference",  # the model, a batch at a time
    "rasterize_gt",  # the oracle's instances instead of the model's
    "vectorize",  # each keyframe's instances to vectors
    "fusion",  # the keyframes on the map canvas, then the fused map vectorized
    "confidence",  # each element's calibrated confidence and its features (autolabel/confidence)
    "recording",  # the Rerun recording's own work
    "evaluate",  # both protocols against the log's GT
    "write",  # map.geojson, frames.json, gt_frames.json
]
Sweep = tuple[int, Pose, np.ndarray]  # timestamp_ns, ego pose, points in that ego frame
Progress = Callable[[float, str], None]
T = TypeVar("T")


@dataclass(frozen=True, eq=False)
class SceneStart:
    """The scene as the run knows it before its first keyframe."""

    scene_id: str
    keyframes: Sequence[tuple[int, Pose]]  # (timestamp_ns, ego pose), in time order
    gt_map: VectorMap | None
    grid: BevGrid  # each keyframe's ego patch


@dataclass(frozen=True, eq=False)
class LabeledKeyframe:
    """One keyframe, labeled: its model input, its instances and their vectors (ego frame)."""

    index: int  # into SceneStart.keyframes
    timestamp_ns: int
    pose: Pose
    bev: np.ndarray  # the model input [C, H, W]
    masks: np.ndarray  # bool [K, H, W] on the grid
    class_ids: np.ndarray  # [K]
    scores: np.ndarray  # [K]
    elements: list[MapElement]

    @property
    def token(self) -> str:
        """The keyframe's key in frames.json."""
        return str(self.timestamp_ns)


class LabelObserver:
    """An observer that does nothing; subclasses override the hooks they need."""

    # the stage an observer's own hooks are timed as (None: not timed apart)
    own_stage: Stage | None = None

    def stage(self, name: Stage) -> AbstractContextManager[object]:
        """The run is in stage `name` inside this context."""
        return nullcontext()

    def started(self, scene: SceneStart) -> None:
        """Before the first keyframe."""

    def sweeps(self, sweeps: Iterator[Sweep]) -> Iterator[Sweep]:
        """The sweep stream the keyframe inputs are built from: return it, or an iterator that
        yields every sweep of it unchanged, in order."""
        return sweeps

    def keyframe(self, frame: LabeledKeyframe) -> None:
        """Once per keyframe, in keyframe order, after it was added to the fusion canvas."""

    def fused(self, scene_map: VectorMap) -> None:
        """The fused scene map (map frame), after the last keyframe."""

    def finished(self) -> None:
        """The outputs are written."""


class StageTimings(LabelObserver):
    """Wall-clock seconds per stage. A stage entered inside another (the sweeps the BEV stream
    pulls are decoded inside "bev") counts for itself only, so every second is counted once."""

    def __init__(self, clock: Callable[[], float] = time.perf_counter) -> None:
        self.seconds: dict[str, float] = {}
        self._clock = clock
        self._inner = [0.0]  # per open stage, the seconds of the stages inside it

    @contextmanager
    def stage(self, name: Stage) -> Iterator[None]:
        self._inner.append(0.0)
        t0 = self._clock()
        try:
            yield
        finally:
            dt = self._clock() - t0
            own = dt - self._inner.pop()
            self.seconds[name] = self.seconds.get(name, 0.0) + own
            self._inner[-1] += dt


class ProgressReport(LabelObserver):
    """`progress(fraction, what)`: 0.95 spread over the keyframes, 1.0 when done."""

    def __init__(self, progress: Progress) -> None:
        self._progress = progress
        self._done = self._total = 0

    def started(self, scene: SceneStart) -> None:
        self._done, self._total = 0, len(scene.keyframes)

    def keyframe(self, frame: LabeledKeyframe) -> None:
        self._done += 1
        self._progress(0.95 * self._done / self._total, f"keyframe {self._done}/{self._total}")

    def finished(self) -> None:
        self._progress(1.0, "done")


class RerunRecording(LabelObserver):
    """The review recording (autolabel/rerun_log.py), written to `path` and/or streamed to a
    gRPC hub: the trajectory and the GT map, each keyframe (input, masks, vectors and the LiDAR
    accumulated around it, thinned), then the fused map; closed with the map."""

    own_stage: Stage | None = "recording"

    def __init__(
        self, *, version: int | str, path: Path | None, grpc_url: str | None, lidar_window_s: float
    ) -> None:
        self.path = path
        self._version, self._grpc_url, self._window_s = version, grpc_url, lidar_window_s
        self._rec: rr.RecordingStream | None = None
        self._scene: SceneStart | None = None
        self._lidar: KeyframeLidarTap | None = None

    def started(self, scene: SceneStart) -> None:
        from autolabel import rerun_log

        self._scene = scene
        self._rec = rec = rerun_log.open_recording(
            scene.scene_id,
            self._version,
            path=self.path,
            grpc_url=self._grpc_url,
            bounds_m=rerun_log.scene_bounds([p for _, p in scene.keyframes], scene.grid),
        )
        rerun_log.log_trajectory(rec, [p for _, p in scene.keyframes])
        if scene.gt_map is not None:
            rerun_log.log_gt_map(rec, scene.gt_map)

    def sweeps(self, sweeps: Iterator[Sweep]) -> Iterator[Sweep]:
        from autolabel.keyframe_lidar import KeyframeLidarTap

        assert self._scene is not None, "sweeps before started"
        self._lidar = KeyframeLidarTap(self._scene.keyframes, window_s=self._window_s)
        return self._lidar.wrap(sweeps)

    def keyframe(self, frame: LabeledKeyframe) -> None:
        from autolabel import rerun_log

        assert self._rec is not None and self._scene is not None, "keyframe before started"
        rerun_log.log_keyframe(
            self._rec,
            frame.index,
            frame.timestamp_ns,
            frame.pose,
            self._scene.grid,
            bev=frame.bev,
            masks=frame.masks,
            class_ids=frame.class_ids,
            scores=frame.scores,
            elements=frame.elements,
            points_ego=self._lidar.take(frame.index) if self._lidar is not None else None,
        )

    def fused(self, scene_map: VectorMap) -> None:
        from autolabel import rerun_log

        assert self._rec is not None, "fused before started"
        rerun_log.log_scene_map(self._rec, scene_map)
        rerun_log.close_recording(self._rec)
        self._rec = None


class Observers:
    """A run's observers together: each hook goes to all of them, in order, each observer's
    own work timed as its `own_stage`."""

    def __init__(self, observers: Sequence[LabelObserver]) -> None:
        self._all = tuple(observers)

    @contextmanager
    def stage(self, name: Stage) -> Iterator[None]:
        with ExitStack() as stack:
            for o in self._all:
                stack.enter_context(o.stage(name))
            yield

    def timed(self, name: Stage, items: Iterator[T]) -> Iterator[T]:
        """`items`, the work of producing each one done in stage `name`."""
        while True:
            with self.stage(name):
                try:
                    item = next(items)
                except StopIteration:
                    return
            yield item

    def sweeps(self, sweeps: Iterator[Sweep]) -> Iterator[Sweep]:
        for o in self._all:
            sweeps = o.sweeps(sweeps)
        return sweeps

    def started(self, scene: SceneStart) -> None:
        for o in self._all:
            with self._own(o):
                o.started(scene)

    def keyframe(self, frame: LabeledKeyframe) -> None:
        for o in self._all:
            with self._own(o):
                o.keyframe(frame)

    def fused(self, scene_map: VectorMap) -> None:
        for o in self._all:
            with self._own(o):
                o.fused(scene_map)

    def finished(self) -> None:
        for o in self._all:
            with self._own(o):
                o.finished()

    def _own(self, o: LabelObserver) -> AbstractContextManager[object]:
        return self.stage(o.own_stage) if o.own_stage is not None else nullcontext()
