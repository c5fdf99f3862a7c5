"""Argoverse 2 log directory -> a scene log in our MCAP layout (real LiDAR, real poses, GT map).

The map, the ego trajectory and the frame conventions come from `autolabel.maps.av2.load_av2`
(local tmerc frame on the city's published origin, REFERENCE/README conventions for the GT).
Sweeps are `sensors/lidar/<timestamp_ns>.feather` (x, y, z in the EGO frame as float16,
intensity uint8, laser_number, offset_ns); they are written in the `lidar_top` frame through the
fitted AV2 roof-unit extrinsic (`autolabel.sim.lidar.av2_dual_vlp32c`), so the log has the
calibration a real one has, and read back into base_link by the reader. Per-point `offset_ns`
is dropped: the points are already in the ego frame at the sweep timestamp.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autolabel.elements import Pose
from autolabel.io.mcap_writer import SceneLogWriter
from autolabel.io.pose_track import PoseTrack
from autolabel.scene import POINT_DTYPE, LidarSweep, SceneInfo

AV2_LIDAR_COLUMNS = ("x", "y", "z", "intensity", "laser_number")


@dataclass(frozen=True)
class ImportSummary:
    """What an import wrote."""

    path: Path
    sweeps: int
    poses: int
    gt_elements: int
    skipped_sweeps: int  # sweeps outside the pose time range (no pose to place them)


def sweep_files(log_dir: Path) -> list[tuple[int, Path]]:
    """(timestamp_ns, path) of the log's LiDAR sweeps, sorted by time."""
    out = []
    for p in (log_dir / "sensors" / "lidar").glob("*.feather"):
        if p.stem.isdigit():
            out.append((int(p.stem), p))
    return sorted(out)


def read_av2_sweep(path: Path) -> np.ndarray:
    """One AV2 sweep feather -> POINT_DTYPE [N] in the ego frame. ValueError names a missing column."""
    import pyarrow.feather as feather

    table = feather.read_table(path)
    missing = [c for c in AV2_LIDAR_COLUMNS if c not in table.column_names]
    if missing:
        raise ValueError(f"{path}: AV2 sweep lacks columns {missing}")
    pts = np.empty(table.num_rows, dtype=POINT_DTYPE)
    for dst, src in zip(POINT_DTYPE.names, AV2_LIDAR_COLUMNS, strict=True):
        pts[dst] = table.column(src).to_numpy()
    return pts


def _to_sensor(points_ego: np.ndarray, sensor_to_ego: Pose) -> np.ndarray:
    xyz = np.stack([points_ego["x"], points_ego["y"], points_ego["z"]], axis=1).astype(np.float64)
    out = points_ego.copy()
    local = sensor_to_ego.inverse().apply(xyz)
    out["x"], out["y"], out["z"] = local[:, 0], local[:, 1], local[:, 2]
    return out


def import_av2(
    log_dir: str | Path,
    out_path: str | Path,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> ImportSummary:
    """Write `out_path` from the AV2 log at `log_dir`. `progress(done, total)` after each sweep.

    FileNotFoundError / autolabel.maps MapFormatError come from the map reader; ValueError
    when the log has no ego poses or no sweeps.
    """
    from autolabel.maps.av2 import find_log_files, load_av2
    from autolabel.sim.lidar import av2_dual_vlp32c

    log_dir = Path(log_dir)
    files = find_log_files(log_dir)
    world = load_av2(log_dir)
    if not world.trajectory:
        raise ValueError(f"{log_dir}: no ego poses ({files.poses.name} missing or empty)")
    sweeps = sweep_files(log_dir)
    if not sweeps:
        raise ValueError(f"{log_dir}: no LiDAR sweeps under sensors/lidar/")
    traj = world.trajectory
    track = PoseTrack.from_samples(
        np.array([p.timestamp_ns for p in traj]),
        np.array([p.translation for p in traj]),
        np.array([p.quaternion() for p in traj]),
    )
    t_first, t_last = int(track.times_ns[0]), int(track.times_ns[-1])
    usable = [(t, p) for t, p in sweeps if t_first <= t <= t_last]
    sensor_to_ego = av2_dual_vlp32c().extrinsic()
    info = SceneInfo(
        name=log_dir.name,
        origin=world.gt.origin,
        location=files.city,
        extra={"source": "argoverse2", "log_id": log_dir.name},
    )
    sweep_times = {t for t, _ in usable}
    with SceneLogWriter(out_path, info=info, sensor_to_ego=sensor_to_ego) as w:
        w.write_gt_map(world.gt, timestamp_ns=t_first)
        done = 0
        for kind, t, item in _merged(track, usable, sweep_times):
            if kind == "pose":
                w.write_pose(item)
            else:
                pts = _to_sensor(read_av2_sweep(item), sensor_to_ego)
                w.write_sweep(track.at(t), LidarSweep(t, pts, frame_id=w.sensor_frame))
                done += 1
                if progress is not None:
                    progress(done, len(usable))
    return ImportSummary(
        path=Path(out_path),
        sweeps=len(usable),
        poses=len(track),
        gt_elements=len(world.gt),
        skipped_sweeps=len(sweeps) - len(usable),
    )


def _merged(
    track: PoseTrack, sweeps: list[tuple[int, Path]], sweep_times: set[int]
) -> Iterator[tuple[str, int, object]]:
    """Poses (except those at a sweep time: write_sweep writes that one) and sweeps, by time."""
    items: list[tuple[int, int, str, object]] = []
    for i in range(len(track)):
        t = int(track.times_ns[i])
        if t not in sweep_times:
            items.append((t, 0, "pose", i))
    for t, p in sweeps:
        items.append((t, 1, "sweep", p))
    items.sort(key=lambda x: (x[0], x[1]))
    for t, _, kind, item in items:
        yield (kind, t, track.pose(item) if kind == "pose" else item)  # type: ignore[arg-type]
