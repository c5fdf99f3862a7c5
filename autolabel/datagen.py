"""Training data: simulated drives through map sources -> (BEV input, GT instance masks) shards.

Inputs go through the same path as labeling (`stream_keyframe_features` on sweeps in base_link
with their ego poses), so a model sees at training time exactly what it will see on a log. GT
masks are Algorithm 1 on the World's vector map clipped to each keyframe's patch.

With `cameras`, each scene is simulated into a scene log with the 6-camera rig
(`write_simulated_log(cameras=True)`, the camera's own random stream [seed, 0xCA]), read back
with SceneLogReader and turned into fused input (8 LiDAR + 5 camera channels) by
`model_input.stream_keyframe_inputs`, the function `autolabel label` calls on a log: same
keyframes (`keyframe_times`), same JPEG decoding, same camera BEV, same window. Without
cameras the drive is streamed straight into `stream_keyframe_features` (scene_samples).

A cache directory records the channel names of its samples and how their LiDAR input was
built (the window, whether moving objects were dropped) in `channels.json` (`cache_channels`,
`cache_bev_config` read it), so a 13-channel cache cannot pass for an 8-channel one, nor a
+-1 s cache be resumed at +-2 s.

With a WindowRange (`--window-range MIN MAX`) each keyframe of a LiDAR cache gets its own
window, drawn from a stream seeded by (drive seed, world, keyframe), so sparse inputs down to one
sweep are in the training data; the manifest records the range (`cache_window_range`) and every
sample the number of sweeps its input accumulated (TrainSample.num_sweeps, recorded on the LiDAR
path whatever the window).
"""

from __future__ import annotations

import json
import math
import tempfile
import zlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from autolabel.bev import (
    ROAD_SURFACE,
    BevConfig,
    in_window,
    points_xyzi,
    stream_keyframe_features,
)
from autolabel.dataset import TrainSample, save_shard
from autolabel.elements import Pose, clip_to_patch
from autolabel.grid import BevGrid
from autolabel.model_input import INPUT_CHANNELS, input_kind_of_channels
from autolabel.world import World

if TYPE_CHECKING:
    from autolabel.sim.scene_sim import SimConfig

CHANNELS_FILE = "channels.json"
# the LiDAR input of caches whose manifest does not name it: +-1 s, moving objects kept
LEGACY_BEV = BevConfig(window_s=1.0, drop_moving=False)
T = TypeVar("T")
MAX_WINDOW_S = 30.0  # the widest LiDAR window a command takes (commands/bev_input.py too)
# WindowRange.draw: this share of keyframes gets a sparse window, uniform in [min, SPARSE_WINDOW_S)
# (1 to 5 sweeps at 10 Hz: v31, trained at +-2 s only, keeps 0.247 of its 0.499 on one simulated
# sweep, docs/experiments/2026-12-24-where-the-limit-is.md section 4), this share the widest
# window of the range (the one labeling then uses: +-6 s scored best there, "Part 2"), and the
# rest a window log-uniform in [SPARSE_WINDOW_S, max]
SPARSE_SHARE = 0.25
SPARSE_WINDOW_S = 0.25
WIDEST_SHARE = 0.25
WINDOW_STREAM = 0x57  # the windows' random stream, apart from the drive's and the cameras'


@dataclass(frozen=True)
class WindowRange:
    """A LiDAR window drawn per keyframe from [min_s, max_s] seconds (0: the keyframe's own sweep
    alone), SPARSE_SHARE of keyframes sparse, WIDEST_SHARE at max_s, the rest log-uniform
    between (`draw`); a range inside [0, SPARSE_WINDOW_S) or above it is drawn from uniformly
    or log-uniformly as a whole."""

    min_s: float
    max_s: float

    def __post_init__(self) -> None:
        lo, hi = self.min_s, self.max_s
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi <= MAX_WINDOW_S):
            raise ValueError(
                f"a window range must be 0 <= MIN <= MAX <= {MAX_WINDOW_S:g} seconds, "
                f"got MIN {lo} MAX {hi}"
            )

    def draw(self, rng: np.random.Generator) -> float:
        """One keyframe's window in seconds."""
        lo, hi = self.min_s, self.max_s
        u = rng.random()
        if lo == hi or (hi > SPARSE_WINDOW_S and u < WIDEST_SHARE):
            return hi
        sparse_hi = min(hi, SPARSE_WINDOW_S)
        if lo < sparse_hi and (hi <= SPARSE_WINDOW_S or u < WIDEST_SHARE + SPARSE_SHARE):
            return float(rng.uniform(lo, sparse_hi))
        a = max(lo, SPARSE_WINDOW_S)
        return float(math.exp(rng.uniform(math.log(a), math.log(hi))))

    def window_of(self, *, seed: int, world_name: str) -> Callable[[int], float]:
        """Keyframe index -> its window, for the drive `seed` through the world so named: the
        same on every run, different per drive, world and keyframe."""
        key = zlib.crc32(world_name.encode())
        return lambda i: self.draw(np.random.default_rng([WINDOW_STREAM, seed, key, i]))

    def describe(self) -> str:
        return f"{self.min_s:g}-{self.max_s:g} s"


@dataclass(frozen=True)
class DatagenConfig:
    grid: BevGrid = field(default_factory=BevGrid)
    bev: BevConfig = field(default_factory=BevConfig)
    seconds: float = 20.0
    lidar: str = "vlp32"
    keyframe_every: int = 5  # 10 Hz sweeps -> 2 Hz keyframes
    boundary_mode: str = "polygon"  # Algorithm 1, or "polyline" for the paper's ablation
    cameras: bool = False  # also the 6-camera rig: fused input, 13 channels
    camera_hz: float = 2.0  # a divisor of the 10 Hz sweep rate
    camera_size_px: tuple[int, int] = (480, 270)  # (width, height)
    terrain: bool = False  # off-road terrain per scene on maps without a recorded ground
    speed_mps: tuple[float, float] = (5.0, 15.0)  # ego target speed (maps without a trajectory)
    stop_prob: float = 0.0  # chance that a drive comes to rest once (autolabel.sim.drive)
    # with terrain: relief under the road too, amplitude drawn per scene in [0.3, 1] x this (m)
    road_relief_m: float = 0.0
    # a LiDAR window drawn per keyframe (None: bev.window_s for all); bev.window_s must be its
    # max_s, the sweeps buffered
    window_range: WindowRange | None = None

    def __post_init__(self) -> None:
        if self.road_relief_m < 0 or (self.road_relief_m > 0 and not self.terrain):
            raise ValueError(
                f"road_relief_m must be >= 0 and needs terrain, got {self.road_relief_m} "
                f"with terrain={self.terrain}"
            )
        if self.window_range is not None:
            if self.cameras:
                raise ValueError("a window drawn per keyframe is for LiDAR caches, not --cameras")
            if self.bev.window_s != self.window_range.max_s:
                raise ValueError(
                    f"bev.window_s {self.bev.window_s} must be the window range's max "
                    f"{self.window_range.max_s} (the sweeps buffered)"
                )

    def sim_config(self) -> SimConfig:
        """The simulated scenes' SimConfig."""
        from autolabel.sim.scene_sim import SimConfig

        return SimConfig(speed_mps=self.speed_mps, stop_prob=self.stop_prob)

    @property
    def channels(self) -> tuple[str, ...]:
        """The channel names of the samples this config makes."""
        return INPUT_CHANNELS["fused" if self.cameras else "lidar"]


def scene_terrain(world: World, *, seed: int, road_relief_m: float) -> World:
    """`world` with the terrain datagen gives scene `seed`: off-road terrain, and road relief
    of an amplitude drawn per scene from 0.3-1 x `road_relief_m` (0: none)."""
    from autolabel.sim.terrain import TerrainConfig, with_terrain

    r = road_relief_m
    return with_terrain(world, seed=seed, cfg=TerrainConfig(road_relief_m=(0.3 * r, r)))


def scene_samples(world: World, *, seed: int, cfg: DatagenConfig) -> Iterator[TrainSample]:
    """Simulate one drive through `world` and yield a TrainSample per keyframe. With
    `cfg.terrain` a world without a recorded trajectory and ground (procedural, Lanelet2) gets
    off-road terrain drawn from the scene's seed (autolabel/sim/terrain.py)."""
    if cfg.terrain:
        world = scene_terrain(world, seed=seed, road_relief_m=cfg.road_relief_m)
    if cfg.cameras:
        yield from _fused_scene_samples(world, seed=seed, cfg=cfg)
        return
    from autolabel.sim.lidar import build_lidar
    from autolabel.sim.scene_sim import simulate_scene

    lidar = build_lidar(cfg.lidar)
    ext = lidar.extrinsic()
    times: list[int] = []  # of the sweeps so far: a keyframe is emitted after its window's

    def sweeps() -> Iterator[tuple[int, Pose, np.ndarray]]:
        for pose, sweep in simulate_scene(
            world, seconds=cfg.seconds, lidar=lidar, seed=seed, config=cfg.sim_config()
        ):
            pts = points_xyzi(sweep.points)
            pts[:, :3] = ext.apply(pts[:, :3].astype(np.float64)).astype(np.float32)
            times.append(sweep.timestamp_ns)
            yield sweep.timestamp_ns, pose, pts

    window_of = None
    if cfg.window_range is not None:
        window_of = cfg.window_range.window_of(seed=seed, world_name=world.name)

    def num_sweeps(i: int, t_ns: int) -> int:
        w = cfg.bev.window_s if window_of is None else window_of(i)
        return sum(in_window(t, t_ns, int(w * 1e9)) for t in times)

    stream = stream_keyframe_features(
        sweeps(), None, cfg.grid, cfg.bev, keyframe_every=cfg.keyframe_every, window_of=window_of
    )
    yield from _samples(world, seed, stream, cfg, num_sweeps)


def _samples(
    world: World,
    seed: int,
    stream: Iterator[tuple[int, int, Pose, np.ndarray]],
    cfg: DatagenConfig,
    num_sweeps: Callable[[int, int], int] | None = None,
) -> Iterator[TrainSample]:
    """Keyframe inputs -> TrainSamples with their GT, keyframes whose patch leaves the map
    dropped. `num_sweeps(keyframe index, time)`: how many sweeps its input holds."""
    from autolabel.raster import BoundaryMode, rasterize_instances

    bounds = world.bounds_m()
    for i, t_ns, pose, bev in stream:
        if not _patch_inside(pose, cfg.grid, bounds):
            continue  # the map ends inside this patch: its GT would show curbs ending mid-road
        gt = clip_to_patch(world.gt, pose, cfg.grid)
        inst = rasterize_instances(gt, cfg.grid, boundary_mode=BoundaryMode(cfg.boundary_mode))
        yield TrainSample(
            token=f"{world.name}/{seed}/{t_ns}",
            bev=bev,
            masks=inst.masks,
            class_ids=inst.class_ids,
            elements=tuple(gt),
            num_sweeps=None if num_sweeps is None else num_sweeps(i, t_ns),
        )


def _fused_scene_samples(world: World, *, seed: int, cfg: DatagenConfig) -> Iterator[TrainSample]:
    """The drive simulated into a temporary scene log with cameras, read back as labeling reads
    a log: fused input per keyframe."""
    from autolabel.io.mcap_reader import SceneLogReader
    from autolabel.logs.simulated import write_simulated_log
    from autolabel.model_input import build_projector, log_sweeps, stream_keyframe_inputs

    sim = cfg.sim_config()
    keyframe_hz = sim.sweep_hz / cfg.keyframe_every
    with tempfile.TemporaryDirectory(prefix="autolabel-datagen-") as tmp:
        path = Path(tmp) / "scene.mcap"
        write_simulated_log(
            world,
            path,
            lidar_name=cfg.lidar,
            seconds=cfg.seconds,
            seed=seed,
            cameras=True,
            camera_hz=cfg.camera_hz,
            camera_size_px=cfg.camera_size_px,
            sim=sim,
        )
        with SceneLogReader(path) as reader:
            keyframes = [(t, reader.pose_at(t)) for t in reader.keyframe_times(hz=keyframe_hz)]
            stream = stream_keyframe_inputs(
                "fused",
                keyframes,
                grid=cfg.grid,
                sweeps=log_sweeps(reader),
                images=reader.iter_images(),
                pose_at=reader.pose_at,
                bev_cfg=cfg.bev,
                projector=build_projector("fused", cfg.grid, reader.cameras),
            )
            yield from _samples(world, seed, stream, cfg)


def _patch_inside(pose: Pose, grid: BevGrid, bounds: tuple[float, float, float, float]) -> bool:
    """True when the keyframe's whole patch lies within the map's extent.

    Map sources end somewhere (a generated layout at its frame, a Lanelet2 file at its edge):
    there, roads stop and curbs end in open space, which real scene logs never show.
    """
    x0, y0, x1, y1 = grid.bounds_m
    corners = pose.apply(np.array([[x0, y0], [x0, y1], [x1, y0], [x1, y1]]))
    bx0, by0, bx1, by1 = bounds
    return bool(
        (corners[:, 0] >= bx0).all()
        and (corners[:, 0] <= bx1).all()
        and (corners[:, 1] >= by0).all()
        and (corners[:, 1] <= by1).all()
    )


def build_cache(
    worlds: Sequence[tuple[str, World]],
    out_dir: Path,
    *,
    scenes_per_world: int,
    cfg: DatagenConfig,
    base_seed: int = 0,
    progress: bool = True,
    jobs: int = 1,
) -> list[Path]:
    """Write one shard per simulated scene under `out_dir`; existing shards are kept (resume).
    The cache's channel names and LiDAR input settings go to `out_dir/channels.json`;
    ValueError when the directory already holds samples of other channels or other settings. `jobs` > 1
    simulates that many scenes at once in forked processes; every scene is seeded on its own,
    so the shards are the same either way. Returns the shard paths in (world, scene) order."""
    from tqdm import tqdm

    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    out_dir.mkdir(parents=True, exist_ok=True)
    claim_channels(out_dir, cfg.channels, cfg.bev, cfg.window_range)
    scenes = [
        _Scene(world, base_seed + k, out_dir / f"{_safe(name)}-{base_seed + k:05d}.npz", cfg)
        for name, world in worlds
        for k in range(scenes_per_world)
    ]
    todo = [i for i, sc in enumerate(scenes) if not sc.done()]
    bar = tqdm(
        total=len(scenes), initial=len(scenes) - len(todo), desc="scenes", disable=not progress
    )
    if jobs == 1 or len(todo) <= 1:
        for i in todo:
            scenes[i].run()
            bar.update()
    else:
        import multiprocessing

        global _FORKED_SCENES
        _FORKED_SCENES = scenes  # inherited by the forked workers, never pickled
        try:
            ctx = multiprocessing.get_context("fork")
            with ctx.Pool(min(jobs, len(todo))) as pool:
                for _ in pool.imap_unordered(_run_forked_scene, todo):
                    bar.update()
        finally:
            _FORKED_SCENES = []
    bar.close()
    return [sc.path for sc in scenes if sc.path.exists()]


def _safe(name: str) -> str:
    return name.replace(":", "_").replace("/", "_")


@dataclass(frozen=True)
class _Scene:
    """One drive of a cache: its shard, or `.empty` when it has no usable keyframe."""

    world: World
    seed: int
    path: Path
    cfg: DatagenConfig

    def done(self) -> bool:
        return self.path.exists() or self.path.with_suffix(".empty").exists()

    def run(self) -> None:
        samples = list(scene_samples(self.world, seed=self.seed, cfg=self.cfg))
        if samples:
            save_shard(self.path, samples)
        else:
            self.path.with_suffix(".empty").touch()


_FORKED_SCENES: list[_Scene] = []


def _run_forked_scene(i: int) -> int:
    _FORKED_SCENES[i].run()
    return i


def claim_channels(
    out_dir: Path,
    channels: tuple[str, ...],
    bev: BevConfig,
    window_range: WindowRange | None = None,
) -> None:
    """Record the cache's channels and LiDAR input settings, or check them against the
    recorded ones."""
    path = out_dir / CHANNELS_FILE
    have_shards = any(out_dir.glob("*.npz"))
    if path.exists() or have_shards:
        recorded = cache_channels(out_dir)
        if recorded != channels:
            raise ValueError(
                f"{out_dir} holds samples of {len(recorded)} channels "
                f"({input_kind_of_channels(recorded)}), this run makes {len(channels)} "
                f"({input_kind_of_channels(channels)}): use another directory"
            )
        recorded_bev = cache_bev_config(out_dir)
        recorded_range = cache_window_range(out_dir)
        if _bev_record(recorded_bev, recorded_range) != _bev_record(bev, window_range):
            raise ValueError(
                f"{out_dir} holds samples of {describe_bev(recorded_bev, recorded_range)}, "
                f"this run makes {describe_bev(bev, window_range)}: use another directory"
            )
        surface = cache_road_surface(out_dir)
        if surface != ROAD_SURFACE:
            raise ValueError(
                f"{out_dir} holds samples whose heights are above the {surface!r} road surface, "
                f"this code measures them above the {ROAD_SURFACE!r} one (autolabel/bev.py): "
                "use another directory"
            )
        if path.exists():
            return
    manifest = {
        "channels": list(channels),
        **_bev_record(bev, window_range),
        "road_surface": ROAD_SURFACE,
    }
    path.write_text(json.dumps(manifest, indent=2) + "\n")


def _bev_record(bev: BevConfig, window_range: WindowRange | None) -> dict[str, Any]:
    """The LiDAR input settings a cache records in its manifest (cache_bev_config and
    cache_window_range read them); a window range only where there is one."""
    record: dict[str, Any] = {"window_s": bev.window_s, "drop_moving": bev.drop_moving}
    if window_range is not None:
        record["window_range_s"] = [window_range.min_s, window_range.max_s]
    return record


def _read_manifest(cache: Path) -> tuple[Path, dict[str, Any] | None]:
    """The channels.json of a cache directory (or of a shard file's directory) and what it
    holds, None where there is none; ValueError naming it where it is not a JSON object."""
    path = (cache if cache.is_dir() else cache.parent) / CHANNELS_FILE
    if not path.exists():
        return path, None
    try:
        manifest = json.loads(path.read_text())
    except ValueError as exc:
        raise ValueError(f"{path} is not a channel manifest: {exc}") from None
    if not isinstance(manifest, dict):
        raise ValueError(f"{path} is not a channel manifest: it holds a {type(manifest).__name__}")
    return path, manifest


def cache_road_surface(cache: str | Path) -> str:
    """Which road surface (`bev.ROAD_SURFACE`) a cache directory's height channels are
    measured from (or a shard file's, from its directory), from its channels.json: a cache
    that records none is over "quadratic", the surface before the spline."""
    path, manifest = _read_manifest(Path(cache))
    surface = "quadratic" if manifest is None else manifest.get("road_surface", "quadratic")
    if not isinstance(surface, str):
        raise ValueError(f"{path} is not a channel manifest: road_surface is {surface!r}")
    return surface


def describe_bev(bev: BevConfig, window_range: WindowRange | None = None) -> str:
    """'a +-2 s LiDAR window' (or 'a LiDAR window drawn per keyframe from 0-6 s') and whether
    moving objects were dropped, for messages."""
    moving = "moving objects dropped" if bev.drop_moving else "moving objects kept"
    if window_range is not None:
        return f"a LiDAR window drawn per keyframe from {window_range.describe()}, {moving}"
    return f"a +-{bev.window_s:g} s LiDAR window, {moving}"


def cache_window_range(cache: str | Path) -> WindowRange | None:
    """The range a cache directory's (or shard file's) LiDAR windows were drawn from per
    keyframe, from its channels.json; None for a cache of one fixed window. A mix file: its
    caches', which must agree (ValueError otherwise)."""
    from autolabel.dataset import MIX_SUFFIX

    cache = Path(cache)
    if cache.suffix == MIX_SUFFIX:
        return _agreed_by_mix(
            cache,
            cache_window_range,
            "LiDAR window ranges",
            lambda r: "a fixed window" if r is None else r.describe(),
        )
    path, manifest = _read_manifest(cache)
    if manifest is None or manifest.get("window_range_s") is None:
        return None
    value = manifest["window_range_s"]
    try:
        lo, hi = (float(v) for v in value)
        return WindowRange(lo, hi)
    except (ValueError, TypeError) as exc:
        raise ValueError(
            f"{path} is not a channel manifest: window_range_s {value!r}: {exc}"
        ) from None


def _agreed_by_mix(mix: Path, read: Callable[[Path], T], what: str, show: Callable[[T], str]) -> T:
    """What `read` says of every cache of a mix file, which must be the same for all of them
    (ValueError listing each cache's otherwise)."""
    from autolabel.dataset import mix_parts

    found = {part: read(part) for part, _ in mix_parts(mix)}
    if len(set(found.values())) > 1:
        listed = "; ".join(f"{p}: {show(v)}" for p, v in found.items())
        raise ValueError(f"the caches of mix {mix} hold different {what}: {listed}")
    return next(iter(found.values()))


def cache_bev_config(cache: str | Path) -> BevConfig:
    """How the LiDAR input of a cache directory's samples (or a shard file's, from its
    directory) was built: the window (+-s around each keyframe) and whether moving objects
    were dropped, from its channels.json; what a manifest does not name is LEGACY_BEV's
    (caches from before it was recorded). A mix file: its caches' settings, which must agree
    (ValueError otherwise)."""
    from autolabel.dataset import MIX_SUFFIX

    cache = Path(cache)
    if cache.suffix == MIX_SUFFIX:
        return _agreed_by_mix(cache, cache_bev_config, "LiDAR inputs", describe_bev)
    path, manifest = _read_manifest(cache)
    if manifest is None:
        return LEGACY_BEV
    try:
        window = float(manifest.get("window_s", LEGACY_BEV.window_s))
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{path} is not a channel manifest: {exc}") from None
    drop = manifest.get("drop_moving", LEGACY_BEV.drop_moving)
    if not isinstance(drop, bool):
        raise ValueError(f"{path} is not a channel manifest: drop_moving is {drop!r}")
    return BevConfig(window_s=window, drop_moving=drop)


def cache_channels(cache: str | Path) -> tuple[str, ...]:
    """The input channel names of a sample cache directory (or of a shard file, from its
    directory): its channels.json; a cache written before channels.json (LiDAR-only) holds
    the 8 LiDAR channels. A mix file (`dataset.mix_parts`): its caches' channels, which must
    agree. ValueError for a manifest that is not one, a cache without a manifest whose
    samples are not 8-channel, or a mix of caches with different channels."""
    from autolabel.dataset import MIX_SUFFIX, load_shard, shard_paths

    cache = Path(cache)
    if cache.suffix == MIX_SUFFIX:
        return _agreed_by_mix(
            cache, cache_channels, "input channels", lambda c: f"{len(c)} channels {list(c)}"
        )
    path, manifest = _read_manifest(cache)
    if manifest is not None:
        try:
            channels = tuple(manifest["channels"])
        except (KeyError, TypeError) as exc:
            raise ValueError(f"{path} is not a channel manifest: {exc}") from None
        input_kind_of_channels(channels)  # names a known setting, else ValueError
        return channels
    first = shard_paths(cache)[0]
    c = load_shard(first)[0].bev.shape[0]
    lidar = INPUT_CHANNELS["lidar"]
    if c != len(lidar):
        raise ValueError(f"{first} has {c}-channel samples and {path.parent} no {CHANNELS_FILE}")
    return lidar
