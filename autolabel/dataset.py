"""The training-sample cache: BEV inputs and GT instance masks of keyframes, in npz shards.

Rasterizing GT and accumulating LiDAR is far slower than a training step, so both are computed
once per keyframe (by the cache builder) and epochs read the shards. A shard is one compressed
npz holding N samples of equal (C, H, W):
  format      int, SHARD_FORMAT
  tokens      str [N]
  bev         float32 [N, C, H, W]
  mask_counts int64 [N]             instances per sample (K_i)
  class_ids   int64 [sum K]
  masks       uint8, np.packbits of bool [sum K, H, W]
  el_counts, el_class_ids, el_scores, el_num_points, el_points   optional GT vectors
              (ego frame, metres) for Chamfer AP in validation.
  ignore      uint8, np.packbits of bool [N, H, W]   optional: cells the losses leave out
              (reviewed scenes: what no keyframe of the drive observed, autolabel/review_samples.py)
  num_sweeps  int64 [N]             optional: the LiDAR sweeps each input accumulated (-1: not
              recorded), written by datagen (a window drawn per keyframe makes them differ)
A cache directory may hold `scenes.json` (SCENES_FILE): the reviewed scene versions its samples
come from, which a training run records (`cache_scene_versions`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from autolabel.elements import MapElement
from autolabel.grid import CLASSES, NUM_CLASSES, BevGrid

SHARD_FORMAT = 1
SHARD_SUFFIX = ".npz"
MIX_SUFFIX = ".json"  # a training mix: a list of caches (mix_parts)
SCENES_FILE = "scenes.json"  # the reviewed scene versions of a cache (cache_scene_versions)


@dataclass(frozen=True, eq=False)
class TrainSample:
    """One keyframe: model input and GT instances (Algorithm 1 masks), same (H, W)."""

    token: str
    bev: np.ndarray  # float32 [C, H, W]
    masks: np.ndarray  # bool [K, H, W]
    class_ids: np.ndarray  # int64 [K]
    elements: tuple[MapElement, ...] = field(default=())  # GT vectors, ego frame (optional)
    # bool [H, W]: cells whose GT is unknown, left out of the losses (None: none)
    ignore: np.ndarray | None = None
    num_sweeps: int | None = None  # the LiDAR sweeps its input accumulated (None: not recorded)

    def __post_init__(self) -> None:
        bev = np.asarray(self.bev, dtype=np.float32)
        masks = np.asarray(self.masks, dtype=bool)
        class_ids = np.asarray(self.class_ids, dtype=np.int64).reshape(-1)
        if bev.ndim != 3:
            raise ValueError(f"bev must be [C, H, W], got shape {bev.shape}")
        if masks.ndim != 3 or masks.shape[1:] != bev.shape[1:]:
            raise ValueError(
                f"masks must be [K, {bev.shape[1]}, {bev.shape[2]}], got {masks.shape}"
            )
        if len(class_ids) != len(masks):
            raise ValueError(f"{len(class_ids)} class_ids for {len(masks)} masks")
        if len(class_ids) and (class_ids.min() < 0 or class_ids.max() >= NUM_CLASSES):
            raise ValueError(f"class_ids must be in 0..{NUM_CLASSES - 1}, got {class_ids.tolist()}")
        object.__setattr__(self, "bev", bev)
        object.__setattr__(self, "masks", masks)
        object.__setattr__(self, "class_ids", class_ids)
        object.__setattr__(self, "elements", tuple(self.elements))
        if self.ignore is not None:
            ignore = np.asarray(self.ignore, dtype=bool)
            if ignore.shape != bev.shape[1:]:
                raise ValueError(f"ignore must be {bev.shape[1:]}, got {ignore.shape}")
            object.__setattr__(self, "ignore", ignore)
        if self.num_sweeps is not None:
            if int(self.num_sweeps) < 0:
                raise ValueError(f"num_sweeps must be >= 0, got {self.num_sweeps}")
            object.__setattr__(self, "num_sweeps", int(self.num_sweeps))


# ----------------------------------------------------------------------------- shards


def save_shard(path: str | Path, samples: Sequence[TrainSample]) -> Path:
    """Write samples to one compressed shard (atomically: temp file + rename). Returns the path
    (SHARD_SUFFIX appended when missing)."""
    path = Path(path)
    if path.suffix != SHARD_SUFFIX:
        path = path.with_name(path.name + SHARD_SUFFIX)
    if not samples:
        raise ValueError(f"no samples to write to {path}")
    shapes = {s.bev.shape for s in samples}
    if len(shapes) != 1:
        raise ValueError(f"samples in one shard must share a [C, H, W] shape, got {sorted(shapes)}")
    _, h, w = shapes.pop()
    masks = np.concatenate([s.masks for s in samples]) if samples else np.zeros((0, h, w), bool)
    els = [e for s in samples for e in s.elements]
    arrays = {
        "format": np.array(SHARD_FORMAT),
        "tokens": np.array([s.token for s in samples], dtype=str),
        "bev": np.stack([s.bev for s in samples]),
        "mask_counts": np.array([len(s.masks) for s in samples], dtype=np.int64),
        "class_ids": np.concatenate([s.class_ids for s in samples]).astype(np.int64),
        "masks": np.packbits(masks.reshape(-1)),
        "mask_hw": np.array([h, w], dtype=np.int64),
        "el_counts": np.array([len(s.elements) for s in samples], dtype=np.int64),
        "el_class_ids": np.array([e.class_id for e in els], dtype=np.int64),
        "el_scores": np.array([e.score for e in els], dtype=np.float64),
        "el_num_points": np.array([len(e.points) for e in els], dtype=np.int64),
        "el_points": (
            np.concatenate([e.points for e in els]) if els else np.zeros((0, 2), np.float64)
        ),
    }
    if any(s.ignore is not None for s in samples):
        ignore = np.stack(
            [np.zeros((h, w), bool) if s.ignore is None else s.ignore for s in samples]
        )
        arrays["ignore"] = np.packbits(ignore.reshape(-1))
    if any(s.num_sweeps is not None for s in samples):
        arrays["num_sweeps"] = np.array(
            [-1 if s.num_sweeps is None else s.num_sweeps for s in samples], dtype=np.int64
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:  # a file object: np.savez would append another .npz
        np.savez_compressed(f, **arrays)
    os.replace(tmp, path)
    return path


def load_shard(path: str | Path) -> list[TrainSample]:
    """Read one shard written by save_shard; ValueError names a file that is not one."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError) as exc:
        raise ValueError(f"{path} is not a readable sample shard: {exc}") from exc
    if int(data.get("format", -1)) != SHARD_FORMAT:
        raise ValueError(f"{path} is not a sample shard of format {SHARD_FORMAT}")
    h, w = (int(v) for v in data["mask_hw"])
    counts = data["mask_counts"]
    total = int(counts.sum())
    masks = np.unpackbits(data["masks"], count=total * h * w).astype(bool).reshape(total, h, w)
    mask_starts = np.concatenate([[0], np.cumsum(counts)])
    ignore = None
    if "ignore" in data:
        n = len(data["tokens"])
        ignore = np.unpackbits(data["ignore"], count=n * h * w).astype(bool).reshape(n, h, w)
    el_starts = np.concatenate([[0], np.cumsum(data["el_counts"])])
    pt_starts = np.concatenate([[0], np.cumsum(data["el_num_points"])])
    sweeps = data.get("num_sweeps")
    samples = []
    for i, token in enumerate(data["tokens"]):
        a, b = mask_starts[i], mask_starts[i + 1]
        elements = tuple(
            MapElement(
                class_id=int(data["el_class_ids"][e]),
                points=data["el_points"][pt_starts[e] : pt_starts[e + 1]],
                score=float(data["el_scores"][e]),
            )
            for e in range(el_starts[i], el_starts[i + 1])
        )
        samples.append(
            TrainSample(
                token=str(token),
                bev=data["bev"][i],
                masks=masks[a:b],
                class_ids=data["class_ids"][a:b],
                elements=elements,
                ignore=None if ignore is None or not ignore[i].any() else ignore[i],
                num_sweeps=None if sweeps is None or sweeps[i] < 0 else int(sweeps[i]),
            )
        )
    return samples


def shard_paths(path: str | Path) -> list[Path]:
    """A shard file, or the shards directly inside a cache directory, in sorted order."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise FileNotFoundError(f"no sample cache at {path}")
    paths = sorted(p for p in path.iterdir() if p.suffix == SHARD_SUFFIX and p.is_file())
    if not paths:
        raise ValueError(f"no {SHARD_SUFFIX} shards in {path}")
    return paths


def mix_parts(path: str | Path) -> list[tuple[Path, int]]:
    """The caches that training data names, each with how many times an epoch holds it.

    A cache directory or a shard file is one part, once. A mix file (`*.json`, MIX_SUFFIX)
    writes a training mix down once, instead of as a directory of links to shards:

        {"caches": [{"path": "urban_a"}, {"path": "skewed_a", "repeat": 3}]}

    Relative paths are resolved against the mix file's directory (and normalised: a mix in
    recipes/mixes/ naming ../../data/cache/urban_a gives data/cache/urban_a). ValueError naming the file
    and the entry for a malformed mix (not JSON, unknown keys, repeat not an integer >= 1, a
    mix inside a mix); FileNotFoundError for a cache that is not there."""
    path = Path(path)
    if path.suffix != MIX_SUFFIX:
        return [(path, 1)]
    if not path.is_file():
        raise FileNotFoundError(f"no mix file at {path}")
    try:
        spec = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"mix {path} is not readable JSON: {exc}") from None
    if not isinstance(spec, dict) or set(spec) != {"caches"}:
        raise ValueError(f'mix {path} must be an object with one key, "caches"')
    entries = spec["caches"]
    if not isinstance(entries, list) or not entries:
        raise ValueError(f'mix {path}: "caches" must be a non-empty list')
    parts = []
    for i, entry in enumerate(entries):
        where = f"mix {path}, caches[{i}]"
        if not isinstance(entry, dict) or "path" not in entry or set(entry) - {"path", "repeat"}:
            raise ValueError(f'{where}: expected {{"path": str, "repeat": int}}, got {entry!r}')
        if not isinstance(entry["path"], str) or not entry["path"]:
            raise ValueError(f"{where}: path must be a non-empty string, got {entry['path']!r}")
        repeat = entry.get("repeat", 1)
        if not isinstance(repeat, int) or isinstance(repeat, bool) or repeat < 1:
            raise ValueError(f"{where}: repeat must be an integer >= 1, got {repeat!r}")
        part = Path(os.path.normpath(path.parent / entry["path"]))
        if part.suffix == MIX_SUFFIX:
            raise ValueError(f"{where}: {part} is a mix; a mix lists caches, not mixes")
        if not part.exists():
            raise FileNotFoundError(f"{where}: no sample cache at {part}")
        parts.append((part, repeat))
    return parts


def cache_scene_versions(path: str | Path) -> list[dict[str, Any]]:
    """The reviewed scene versions the samples of a cache, shard or mix come from (each cache's
    SCENES_FILE, in mix order; [] for simulated caches). ValueError names a malformed file."""
    out: list[dict[str, Any]] = []
    for part, _ in mix_parts(path):
        f = (part if part.is_dir() else part.parent) / SCENES_FILE
        if not f.is_file():
            continue
        try:
            spec = json.loads(f.read_text())
            scenes = spec["scenes"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{f} is not a scene list: {exc}") from None
        if not isinstance(scenes, list) or not all(isinstance(e, dict) for e in scenes):
            raise ValueError(f'{f} is not a scene list: "scenes" must be a list of objects')
        out += scenes
    return out


def iter_samples(path: str | Path) -> Iterator[TrainSample]:
    """Every sample of a shard file, a cache directory or a mix (each part as many times as
    the mix repeats it), shard by shard."""
    for part, repeat in mix_parts(path):
        for _ in range(repeat):
            for p in shard_paths(part):
                yield from load_shard(p)


def load_samples(path: str | Path) -> list[TrainSample]:
    """iter_samples as a list, each shard read once: a part a mix repeats is the same
    TrainSample objects again, not another copy in memory."""
    out: list[TrainSample] = []
    for part, repeat in mix_parts(path):
        samples = [s for p in shard_paths(part) for s in load_shard(p)]
        out += samples * repeat
    return out


def select_channels(samples: Sequence[TrainSample], channels: Sequence[int]) -> list[TrainSample]:
    """The samples with only these input channels, in this order (e.g. the LiDAR or the
    camera part of a fused cache: `model_input.channel_indices`). A sample that appears
    more than once (a part a mix repeats) gives one selected sample, repeated."""
    idx = list(channels)
    out = []
    done: dict[int, TrainSample] = {}
    for s in samples:
        if id(s) not in done:
            if idx and not (min(idx) >= 0 and max(idx) < s.bev.shape[0]):
                raise ValueError(f"sample {s.token} has {s.bev.shape[0]} channels, asked for {idx}")
            done[id(s)] = TrainSample(
                token=s.token,
                bev=np.ascontiguousarray(s.bev[idx]),
                masks=s.masks,
                class_ids=s.class_ids,
                elements=s.elements,
                ignore=s.ignore,
                num_sweeps=s.num_sweeps,
            )
        out.append(done[id(s)])
    return out


# ----------------------------------------------------------------------------- augmentation


@dataclass(frozen=True)
class Augmentation:
    """Training-time augmentation. Every transform maps each class to itself: dividers stay
    thin lines, crossings filled polygons, boundaries the off-road regions (Algorithm 1)."""

    flip_y_prob: float = 0.5
    max_rotation_deg: float = 5.0
    intensity_scale: tuple[float, float] = (0.8, 1.25)
    # Channel indices; the defaults are autolabel.bev.BEV_CHANNELS' intensity_mean,
    # intensity_max and observed. `for_channels` derives them for any input setting.
    intensity_channels: tuple[int, ...] = (0, 1)
    brightness_channels: tuple[int, ...] = ()  # camera luminance: its own gain draw
    observed_channels: tuple[int, ...] = (7,)  # never dropped alone
    channel_dropout_prob: float = 0.1
    cell_dropout_prob: float = 0.2
    max_cell_dropout: float = 0.3

    def __post_init__(self) -> None:
        for name in (
            "flip_y_prob",
            "channel_dropout_prob",
            "cell_dropout_prob",
            "max_cell_dropout",
        ):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"Augmentation.{name} must be in [0, 1], got {v}")
        lo, hi = self.intensity_scale
        if not 0 < lo <= hi:
            raise ValueError(f"intensity_scale must be 0 < lo <= hi, got {self.intensity_scale}")

    @classmethod
    def for_channels(cls, channels: Sequence[str], **overrides: Any) -> Augmentation:
        """The augmentation for samples with these channel names (LiDAR, camera or fused
        input): LiDAR intensity and camera luminance each get their own gain, observed
        flags are never dropped on their own."""
        names = list(channels)

        def where(*wanted: str) -> tuple[int, ...]:
            return tuple(i for i, n in enumerate(names) if n in wanted)

        fields = {
            "intensity_channels": where("intensity_mean", "intensity_max"),
            "brightness_channels": where("cam_grey_mean", "cam_grey_max"),
            "observed_channels": where("observed", "cam_observed"),
        }
        return cls(**(fields | overrides))


def augment_sample(
    sample: TrainSample, aug: Augmentation, grid: BevGrid, rng: np.random.Generator
) -> TrainSample:
    """One random augmentation of `sample` (whose raster is on `grid`). Elements are dropped:
    they are for validation, which is never augmented."""
    bev, masks, class_ids = sample.bev.copy(), sample.masks, sample.class_ids
    if bev.shape[1:] != grid.shape:
        raise ValueError(f"sample {sample.token} is {bev.shape[1:]}, grid is {grid.shape}")
    # Mirroring y -> -y keeps the ego at the patch centre only on a y-symmetric patch; the
    # boundary GT (the ego's road domain is dropped) depends on the ego cell staying on-road.
    # The mirrored world drives on the other side of the road, a real domain (UK, Japan).
    ignore = sample.ignore
    if abs(grid.y_min_m + grid.y_max_m) < 1e-9 and rng.random() < aug.flip_y_prob:
        bev, masks = bev[:, :, ::-1].copy(), masks[:, :, ::-1].copy()
        ignore = None if ignore is None else ignore[:, ::-1].copy()
    if aug.max_rotation_deg > 0:
        angle = float(rng.uniform(-aug.max_rotation_deg, aug.max_rotation_deg))
        bev, masks = _rotate_about_ego(bev, masks, grid, angle)
        if ignore is not None:
            ignore = _rotate_ignore(ignore, grid, angle)
        keep = masks.any(axis=(1, 2))
        masks, class_ids = masks[keep], class_ids[keep]
    if aug.intensity_channels:
        # The gain of LiDAR intensity differs between sensors and with paint wear
        # (shared/data/README.md): scale the intensity channels only, not heights.
        scale = float(np.exp(rng.uniform(*np.log(aug.intensity_scale))))
        bev[list(aug.intensity_channels)] *= scale
    if aug.brightness_channels:
        # Camera luminance: exposure is normalised per image (camera_bev), the contrast of
        # paint against asphalt is not (wear, sun, camera response).
        scale = float(np.exp(rng.uniform(*np.log(aug.intensity_scale))))
        bev[list(aug.brightness_channels)] = np.minimum(
            bev[list(aug.brightness_channels)] * scale, 1.0
        )
    if rng.random() < aug.channel_dropout_prob:
        choices = [c for c in range(len(bev)) if c not in aug.observed_channels]
        bev[int(rng.choice(choices))] = 0.0
    if rng.random() < aug.cell_dropout_prob:
        # Stands in for dropping sweeps: cells lose all their points, observed flag included.
        dropped = rng.random(bev.shape[1:]) < rng.uniform(0.0, aug.max_cell_dropout)
        bev[:, dropped] = 0.0
    return TrainSample(
        token=sample.token,
        bev=bev,
        masks=masks,
        class_ids=class_ids,
        ignore=ignore,
        num_sweeps=sample.num_sweeps,
    )


def _rotation_px(grid: BevGrid, angle_deg: float) -> np.ndarray:
    u, v = grid.to_px(np.zeros((1, 2)))[0] - 0.5  # cv2 puts pixel centres on integers
    return cv2.getRotationMatrix2D((float(u), float(v)), angle_deg, 1.0)


def _rotate_ignore(ignore: np.ndarray, grid: BevGrid, angle_deg: float) -> np.ndarray:
    """An ignore mask [H, W] rotated as `_rotate_about_ego` rotates masks (nearest); what
    rotates in from outside the patch is unknown, so ignored."""
    h, w = ignore.shape
    out = cv2.warpAffine(
        ignore.astype(np.uint8),
        _rotation_px(grid, angle_deg),
        (w, h),
        flags=cv2.INTER_NEAREST,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=1,
    )
    return out.astype(bool)


def _rotate_about_ego(
    bev: np.ndarray, masks: np.ndarray, grid: BevGrid, angle_deg: float
) -> tuple[np.ndarray, np.ndarray]:
    """Rotate bev [C, H, W] (bilinear, unobserved = 0 outside) and masks [K, H, W] (nearest)
    about the ego origin. Pixels are square, so a pixel rotation is a metric one."""
    m = _rotation_px(grid, angle_deg)
    h, w = bev.shape[1:]
    out_bev = (
        cv2.warpAffine(
            np.ascontiguousarray(bev.transpose(1, 2, 0)),
            m,
            (w, h),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        .reshape(h, w, -1)
        .transpose(2, 0, 1)
    )
    if len(masks) == 0:
        return np.ascontiguousarray(out_bev), masks
    # Masks replicate at the border: an off-road region or a line that reaches the edge keeps
    # reaching it after the rotation, instead of leaving a wedge of unlabeled corner.
    out_masks = (
        cv2.warpAffine(
            np.ascontiguousarray(masks.transpose(1, 2, 0)).astype(np.uint8),
            m,
            (w, h),
            flags=cv2.INTER_NEAREST,
            borderMode=cv2.BORDER_REPLICATE,
        )
        .reshape(h, w, -1)
        .transpose(2, 0, 1)
    )
    return np.ascontiguousarray(out_bev), np.ascontiguousarray(out_masks.astype(bool))


def rasterize_boundaries_as(
    samples: Sequence[TrainSample], boundary_mode: str, grid: BevGrid
) -> list[TrainSample]:
    """Samples with their GT masks drawn again from their GT vectors (Algorithm 1, as datagen
    draws them) with `boundary_mode` "polygon" or "polyline" (the paper's ablation: boundaries
    as thin lines). One cache serves both arms of the ablation without simulating it twice."""
    from autolabel.elements import VectorMap
    from autolabel.raster import BoundaryMode, rasterize_instances

    mode = BoundaryMode(boundary_mode)
    out = []
    for s in samples:
        have = {e.class_id for e in s.elements}
        lack = sorted({CLASSES[int(c)] for c in s.class_ids if int(c) not in have})
        if lack:
            raise ValueError(
                f"sample {s.token} has {', '.join(lack)} masks but no GT vectors of that class "
                "to draw them from"
            )
        inst = rasterize_instances(VectorMap(s.elements, frame="ego"), grid, boundary_mode=mode)
        out.append(
            TrainSample(
                s.token, s.bev, inst.masks, inst.class_ids, s.elements, s.ignore, s.num_sweeps
            )
        )
    return out


def widen_dividers(masks: np.ndarray, class_ids: np.ndarray, width_px: int) -> np.ndarray:
    """Divider masks dilated to `width_px` (odd) pixels across; other classes unchanged.

    Algorithm 1 draws a divider 1 px wide, a few dozen positive pixels in a 20,000-pixel tile;
    a 3-px training target gives the mask losses three times the signal, and the vectorizer's
    centerline rule returns the same line from either width.
    """
    if width_px < 1 or width_px % 2 == 0:
        raise ValueError(f"divider width must be an odd number of pixels >= 1, got {width_px}")
    sel = np.flatnonzero(class_ids == CLASSES.index("divider"))
    if width_px == 1 or len(sel) == 0:
        return masks
    out = masks.copy()
    kernel = np.ones((width_px, width_px), np.uint8)
    for k in sel:
        out[k] = cv2.dilate(masks[k].astype(np.uint8), kernel).astype(bool)
    return out


# ----------------------------------------------------------------------------- torch dataset


class SampleDataset(Dataset):
    """A cache directory, shard or mix (`mix_parts`) as a torch Dataset, all samples held in
    memory (a part that a mix repeats, once).

    Item i -> {"token": str, "bev": float32 [C, H, W], "labels": int64 [K], "masks": bool
    [K, H, W]}, and "ignore" bool [H, W] for a sample with an ignore mask. With an Augmentation, item i of epoch e is augmented with a generator seeded by
    (seed, e, i): the same on every run and in every worker, whatever the load order.
    Divider masks are widened to `divider_width_px` after augmentation (`widen_dividers`).
    `boundary_mode` ("polygon" | "polyline"): draw the GT masks again from the GT vectors in
    that mode (`rasterize_boundaries_as`); None keeps the cache's masks.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        grid: BevGrid | None = None,
        augmentation: Augmentation | None = None,
        seed: int = 0,
        divider_width_px: int = 1,
        channels: Sequence[int] | None = None,
        boundary_mode: str | None = None,
    ) -> None:
        if divider_width_px < 1 or divider_width_px % 2 == 0:
            raise ValueError(f"divider_width_px must be odd and >= 1, got {divider_width_px}")
        self.divider_width_px = divider_width_px
        self.samples = load_samples(path)
        if channels is not None:
            self.samples = select_channels(self.samples, channels)
        self.grid = grid or BevGrid()
        if boundary_mode is not None:
            self.samples = rasterize_boundaries_as(self.samples, boundary_mode, self.grid)
        self.augmentation = augmentation
        self.seed = seed
        self.epoch = 0
        shapes = {s.bev.shape for s in self.samples}
        if len(shapes) != 1:
            raise ValueError(f"samples in {path} have several [C, H, W] shapes: {sorted(shapes)}")
        if augmentation is not None and self.samples[0].bev.shape[1:] != self.grid.shape:
            raise ValueError(
                f"samples are {self.samples[0].bev.shape[1:]}, grid is {self.grid.shape}"
            )

    @property
    def in_channels(self) -> int:
        return self.samples[0].bev.shape[0]

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> dict:
        sample = self.samples[index]
        if self.augmentation is not None:
            rng = np.random.default_rng([self.seed, self.epoch, index])
            sample = augment_sample(sample, self.augmentation, self.grid, rng)
        masks = widen_dividers(sample.masks, sample.class_ids, self.divider_width_px)
        item = {
            "token": sample.token,
            "bev": torch.from_numpy(sample.bev),
            "labels": torch.from_numpy(sample.class_ids),
            "masks": torch.from_numpy(masks),
        }
        if sample.ignore is not None:
            item["ignore"] = torch.from_numpy(sample.ignore)
        return item


def collate(items: list[dict]) -> tuple[torch.Tensor, list[dict[str, torch.Tensor]], list[str]]:
    """Items -> (bev [B, C, H, W], targets as the criterion takes them, tokens). A target
    holds "ignore" (bool [H, W]) when its item does."""
    bev = torch.stack([it["bev"] for it in items])
    targets = []
    for it in items:
        t = {"labels": it["labels"], "masks": it["masks"]}
        if "ignore" in it:
            t["ignore"] = it["ignore"]
        targets.append(t)
    return bev, targets, [it["token"] for it in items]
