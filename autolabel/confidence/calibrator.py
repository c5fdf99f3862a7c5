"""The confidence calibrator: features -> P(right), per level (per-frame / fused) and class.

Each (level, class) model is a logistic regression on standardised features (numpy, L2,
Newton steps) followed by an isotonic map of its output (pool adjacent violators), the
isotonic map fitted on leave-one-drive-out outputs so that it corrects what the regression
gets wrong on a drive it has not seen. The auto-accept threshold of a class is the lowest
confidence, at least the precision target itself, above which the leave-one-drive-out
confidences of the calibration drives are right at the target (`threshold_for`); the curve it
is read from is stored, so a deployment may set another target without a refit.

Saved as JSON beside the checkpoint (`<checkpoint stem>.calibrator.json`) with the model
version it was fitted for; `load_calibrator` refuses one fitted for another model. Each
(level, class) model names the features it reads (format 2), and reads them by name from the
rows features.py computes (FRAME_FEATURES / FUSED_FEATURES), so a file stays readable while
the feature list grows; a format-1 file (one feature list per level, every model weighing all
of it) is read as such a model; a file naming a feature this version does not compute is
refused.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from autolabel.confidence.features import FRAME_FEATURES, FUSED_FEATURES
from autolabel.grid import CLASSES

LEVELS = ("frame", "fused")
FORMAT = "autolabel-calibrator/2"
# format 1: the features of a level listed once ("features": {level: [...]}), every class
# model weighing all of them (zeros where its subset left one out)
FORMAT_1 = "autolabel-calibrator/1"
# the feature columns of the rows each level's calibrator reads (features.py)
COLUMNS: dict[str, tuple[str, ...]] = {"frame": FRAME_FEATURES, "fused": FUSED_FEATURES}
# The L2 penalty of the regression (per sample): small, only to keep separable data finite.
L2 = 1e-2
# A threshold must leave at least this many calibration elements above it: a precision read
# off fewer is noise (one wrong element in ten is 90 %).
MIN_ACCEPTED = 20


@dataclass(frozen=True)
class ClassModel:
    """One (level, class) calibrator: logistic regression on the features it names, then an
    isotonic map."""

    features: tuple[str, ...]  # [F] the columns it reads (names of features.py)
    mean: np.ndarray  # [F] feature standardisation
    std: np.ndarray  # [F]
    weights: np.ndarray  # [F]
    bias: float
    iso_x: np.ndarray  # [B] increasing regression outputs
    iso_y: np.ndarray  # [B] non-decreasing probabilities
    # (confidence, precision of the elements at or above it, how many) on the calibration
    # drives' leave-one-drive-out confidences, by increasing confidence
    curve: np.ndarray  # [T, 3]

    def regress(self, x: np.ndarray) -> np.ndarray:
        z = ((x - self.mean) / self.std) @ self.weights + self.bias
        return 1.0 / (1.0 + np.exp(-np.clip(z, -30, 30)))

    def predict(self, x: np.ndarray) -> np.ndarray:
        """float [N, F] (its features' columns) -> P(right) [N]."""
        x = np.asarray(x, np.float64)
        x = x.reshape(len(x) if x.ndim == 2 else -1, len(self.mean))  # [N, 0]: the base rate
        if not len(x):
            return np.zeros(0)
        return np.clip(np.interp(self.regress(x), self.iso_x, self.iso_y), 0.0, 1.0)

    def predict_rows(self, rows: np.ndarray, columns: Sequence[str]) -> np.ndarray:
        """Rows [N, len(columns)] whose columns are named `columns` -> P(right) [N]."""
        idx = [list(columns).index(f) for f in self.features]
        return self.predict(np.asarray(rows, np.float64).reshape(-1, len(columns))[:, idx])

    def threshold_for(self, precision: float) -> float | None:
        return threshold_from_curve(self.curve, precision)

    def to_json(self) -> dict[str, Any]:
        return {
            "features": list(self.features),
            "mean": self.mean.tolist(),
            "std": self.std.tolist(),
            "weights": self.weights.tolist(),
            "bias": self.bias,
            "iso_x": self.iso_x.tolist(),
            "iso_y": self.iso_y.tolist(),
            "curve": np.round(self.curve, 6).tolist(),
        }

    @staticmethod
    def from_json(obj: Mapping[str, Any], features: Sequence[str] | None = None) -> ClassModel:
        """`features`: the level's list of a format-1 file (its models name none)."""
        arr = {
            k: np.asarray(obj[k], np.float64) for k in ("mean", "std", "weights", "iso_x", "iso_y")
        }
        names = tuple(obj["features"] if features is None else features)
        if not all(len(arr[k]) == len(names) for k in ("mean", "std", "weights")):
            raise ValueError(f"{len(arr['weights'])} weights for {len(names)} features")
        return ClassModel(
            features=tuple(str(n) for n in names),
            bias=float(obj["bias"]),
            curve=np.asarray(obj["curve"], np.float64).reshape(-1, 3),
            **arr,
        )


@dataclass(frozen=True)
class Calibrator:
    model_version: str
    models: dict[str, dict[str, ClassModel | None]]  # level -> class name -> model (None: no data)
    fitted_on: tuple[str, ...] = ()
    notes: dict[str, Any] = field(default_factory=dict)

    def predict(self, level: str, class_id: int, x: np.ndarray) -> np.ndarray | None:
        """P(right) of elements of one class from their rows x [N, len(COLUMNS[level])] (what
        features.py computes), or None when the class had no calibration data."""
        m = self.models[level].get(CLASSES[class_id])
        return None if m is None else m.predict_rows(x, COLUMNS[level])

    def thresholds(self, level: str, precision: float) -> dict[str, float | None]:
        """Per class, the lowest confidence auto-accepted at `precision` (None: none is)."""
        return {
            name: (m.threshold_for(precision) if m is not None else None)
            for name, m in self.models[level].items()
        }

    def save(self, path: Path) -> None:
        obj = {
            "format": FORMAT,
            "model_version": self.model_version,
            "fitted_on": list(self.fitted_on),
            "notes": self.notes,
            "models": {
                level: {c: (m.to_json() if m is not None else None) for c, m in by.items()}
                for level, by in self.models.items()
            },
        }
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text(json.dumps(obj, separators=(",", ":")))
        tmp.replace(path)


def calibrator_path(checkpoint: Path) -> Path:
    """Where a checkpoint's calibrator lives: beside it, `<stem>.calibrator.json`."""
    return checkpoint.with_name(f"{checkpoint.stem}.calibrator.json")


def load_calibrator(path: Path, *, model_version: str | None = None) -> Calibrator:
    """Read a calibrator; ValueError when it is malformed or was fitted for another model."""
    try:
        obj = json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(obj, dict) or obj.get("format") not in (FORMAT, FORMAT_1):
        raise ValueError(
            f"{path}: not a calibrator file (format {FORMAT!r} or {FORMAT_1!r} expected, "
            f"got {obj.get('format') if isinstance(obj, dict) else type(obj).__name__!r})"
        )
    if model_version is not None and obj["model_version"] != model_version:
        raise ValueError(
            f"{path} was fitted for model {obj['model_version']}, not {model_version}: refit it "
            "with `autolabel calibrate` (or remove it to label with the raw scores)"
        )
    models: dict[str, dict[str, ClassModel | None]] = {}
    for level in LEVELS:
        models[level] = {}
        try:
            listed = obj["features"][level] if obj["format"] == FORMAT_1 else None
            for c, m in obj["models"][level].items():
                models[level][c] = ClassModel.from_json(m, listed) if m is not None else None
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: malformed calibrator at {level} ({exc!r})") from None
        for c, m in models[level].items():
            unknown = [f for f in (m.features if m is not None else ()) if f not in COLUMNS[level]]
            if unknown:
                raise ValueError(
                    f"{path}: the {level} {c} model reads features this version does not "
                    f"compute ({', '.join(unknown)}): refit it with `autolabel calibrate`"
                )
    return Calibrator(
        model_version=str(obj["model_version"]),
        models=models,
        fitted_on=tuple(obj.get("fitted_on", ())),
        notes=dict(obj.get("notes", {})),
    )


# ----------------------------------------------------------------------------- fitting


def fit_logistic(
    x: np.ndarray, y: np.ndarray, *, l2: float = L2, iters: int = 50
) -> tuple[np.ndarray, float]:
    """Weights and bias of an L2-penalised logistic regression (Newton's method) on x [N, F]
    (standardised), y [N] in {0, 1}; the bias is not penalised."""
    n, f = x.shape
    xb = np.column_stack([x, np.ones(n)])
    w = np.zeros(f + 1)
    pen = np.full(f + 1, l2 * n)
    pen[-1] = 0.0

    def loss(v: np.ndarray) -> float:
        z = xb @ v
        return float(np.sum(np.logaddexp(0.0, z) - y * z) + 0.5 * np.sum(pen * v * v))

    current = loss(w)
    for _ in range(iters):
        p = 1.0 / (1.0 + np.exp(-np.clip(xb @ w, -30, 30)))
        grad = xb.T @ (p - y) + pen * w
        hess = (xb * (p * (1 - p))[:, None]).T @ xb + np.diag(pen) + 1e-9 * np.eye(f + 1)
        step = np.linalg.solve(hess, grad)
        # damped Newton: halve the step until the penalised loss does not grow
        for _ in range(30):
            trial = loss(w - step)
            if trial <= current + 1e-12:
                break
            step = step / 2
        w = w - step
        done = current - trial < 1e-10 * max(1.0, abs(current))
        current = trial
        if done or np.abs(step).max() < 1e-8:
            break
    return w[:-1], float(w[-1])


def fit_isotonic(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Non-decreasing fit of y on x (pool adjacent violators): (block x-means, block y-means),
    to be read with np.interp."""
    order = np.argsort(x, kind="stable")
    xs, ys = np.asarray(x, np.float64)[order], np.asarray(y, np.float64)[order]
    sums, counts, xsum = [], [], []
    for xv, yv in zip(xs, ys, strict=True):
        sums.append(yv)
        counts.append(1.0)
        xsum.append(xv)
        while len(sums) > 1 and sums[-2] / counts[-2] >= sums[-1] / counts[-1]:
            s, c, xx = sums.pop(), counts.pop(), xsum.pop()
            sums[-1] += s
            counts[-1] += c
            xsum[-1] += xx
    bx = np.array(xsum) / np.array(counts)
    by = np.array(sums) / np.array(counts)
    return bx, by


def precision_curve(conf: np.ndarray, right: np.ndarray) -> np.ndarray:
    """[T, 3]: each distinct confidence (rounded to 1e-4), the precision of the elements at or
    above it and their number, by increasing confidence."""
    c = np.round(np.asarray(conf, np.float64), 4)
    r = np.asarray(right, bool)
    order = np.argsort(-c, kind="stable")
    c, r = c[order], r[order]
    cum_right, cum_n = np.cumsum(r), np.arange(1, len(r) + 1)
    last = np.flatnonzero(np.r_[c[1:] != c[:-1], True])  # last index of each distinct value
    out = np.column_stack([c[last], cum_right[last] / cum_n[last], cum_n[last]])
    return out[::-1]


def threshold_from_curve(
    curve: np.ndarray, precision: float, *, min_accepted: int = MIN_ACCEPTED
) -> float | None:
    """The lowest confidence t >= `precision` such that the elements at or above t are right
    at >= `precision` and number at least `min_accepted`; None when no confidence qualifies.

    t >= `precision` (each accepted element's own confidence reaches the target) keeps the
    precision when an unseen drive holds more low-confidence elements than the calibration
    drives: 98 % of the calibration drives' curbs are right, so their precision stays >= 98 %
    down to a confidence of 0.04, and on the AV2 drives (59 % of the curbs right) a cut there
    was 91 % precise (docs/CONFIDENCE.md)."""
    if not 0 < precision <= 1:
        raise ValueError(f"precision target must be in (0, 1], got {precision}")
    ok = (
        (curve[:, 2] >= min_accepted)
        & (curve[:, 0] >= precision)
        & (curve[:, 1] >= precision - 1e-12)
    )
    return float(curve[ok, 0].min()) if ok.any() else None


def fit_class_model(
    x: np.ndarray, y: np.ndarray, groups: np.ndarray, features: Sequence[str] | None = None
) -> tuple[ClassModel, np.ndarray]:
    """A (level, class) model on features x [N, F] (named `features`, default f0, f1, ...),
    labels y [N] and each row's drive `groups` [N]. Returns the model and the
    leave-one-drive-out confidences [N] (each row's from a regression and isotonic map fitted
    without its drive)."""
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    mean, std = x.mean(axis=0), x.std(axis=0)
    std = np.where(std > 1e-9, std, 1.0)
    z = (x - mean) / std

    def regress(train: np.ndarray, rows: np.ndarray) -> np.ndarray:
        w, b = fit_logistic(z[train], y[train])
        return 1.0 / (1.0 + np.exp(-np.clip(z[rows] @ w + b, -30, 30)))

    drives = np.unique(groups)
    oof = np.empty(len(y))
    if len(drives) >= 2:
        for g in drives:
            hold = groups == g
            oof[hold] = regress(~hold, hold)
    else:
        oof[:] = regress(np.ones(len(y), bool), np.ones(len(y), bool))
    iso_x, iso_y = fit_isotonic(oof, y)
    # leave-one-drive-out confidences: the held-out drive's regression output through an
    # isotonic map fitted on the other drives' outputs
    conf = np.empty(len(y))
    for g in drives:
        hold = groups == g
        if len(drives) >= 2:
            bx, by = fit_isotonic(oof[~hold], y[~hold])
        else:
            bx, by = iso_x, iso_y
        conf[hold] = np.interp(oof[hold], bx, by)
    w, b = fit_logistic(z, y)
    names = tuple(features) if features is not None else tuple(f"f{k}" for k in range(x.shape[1]))
    if len(names) != x.shape[1]:
        raise ValueError(f"{len(names)} feature names for {x.shape[1]} columns")
    model = ClassModel(names, mean, std, w, b, iso_x, iso_y, precision_curve(conf, y > 0.5))
    return model, conf


# ----------------------------------------------------------------------------- measures


def expected_calibration_error(conf: np.ndarray, right: np.ndarray, *, bins: int = 10) -> float:
    """ECE over `bins` equal-width confidence bins: sum over bins of |accuracy - mean
    confidence| weighted by the bin's share of the elements."""
    conf = np.asarray(conf, np.float64)
    right = np.asarray(right, np.float64)
    if not len(conf):
        return float("nan")
    b = np.minimum((conf * bins).astype(int), bins - 1)
    ece = 0.0
    for k in range(bins):
        m = b == k
        if m.any():
            ece += m.mean() * abs(right[m].mean() - conf[m].mean())
    return float(ece)


def auroc(score: np.ndarray, right: np.ndarray) -> float:
    """Area under the ROC curve (the chance a right element outscores a wrong one; ties
    count half); nan without both kinds."""
    score = np.asarray(score, np.float64)
    right = np.asarray(right, bool)
    n_pos, n_neg = int(right.sum()), int((~right).sum())
    if not n_pos or not n_neg:
        return float("nan")
    order = np.argsort(score, kind="stable")
    ranks = np.empty(len(score))
    s = score[order]
    # average ranks of ties
    i = 0
    while i < len(s):
        j = i
        while j + 1 < len(s) and s[j + 1] == s[i]:
            j += 1
        ranks[order[i : j + 1]] = (i + j) / 2 + 1
        i = j + 1
    return float((ranks[right].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def reliability(
    conf: np.ndarray, right: np.ndarray, *, bins: int = 10
) -> list[tuple[float, float, int]]:
    """Per non-empty bin: (mean confidence, accuracy, count)."""
    conf = np.asarray(conf, np.float64)
    right = np.asarray(right, np.float64)
    b = np.minimum((conf * bins).astype(int), bins - 1)
    return [
        (float(conf[b == k].mean()), float(right[b == k].mean()), int((b == k).sum()))
        for k in range(bins)
        if (b == k).any()
    ]


def log_loss(conf: np.ndarray, right: np.ndarray) -> float:
    p = np.clip(np.asarray(conf, np.float64), 1e-4, 1 - 1e-4)
    r = np.asarray(right, bool)
    return float(-np.mean(np.where(r, np.log(p), np.log(1 - p))))


def drive_losses(conf: np.ndarray, right: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """The log loss of each drive's rows [number of drives], in drive order."""
    return np.array([log_loss(conf[groups == g], right[groups == g]) for g in np.unique(groups)])


def fit_calibrator(
    model_version: str,
    features: Mapping[str, Sequence[str]],
    data: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
    *,
    subsets: Mapping[str, Mapping[str, Sequence[str]]] | None = None,
    excluded: Mapping[str, Sequence[str]] | None = None,
    fitted_on: Sequence[str] = (),
    notes: Mapping[str, Any] | None = None,
) -> tuple[Calibrator, dict[str, dict[str, np.ndarray]]]:
    """`data[level]` = (x [N, F], class_ids [N], right [N], drive index [N]) -> the calibrator
    and, per level and class, the leave-one-drive-out confidences of the rows of that class.
    `subsets[level]` (name -> feature names): each class's model uses the one whose
    leave-one-drive-out log loss, averaged over the drives (each drive weighs the same), is
    lowest (default: all features). `excluded[class name]`: features left out of every set of
    that class (a set that is then another's twin is dropped)."""
    models: dict[str, dict[str, ClassModel | None]] = {}
    oof: dict[str, dict[str, np.ndarray]] = {}
    chosen: dict[str, dict[str, Any]] = {}
    for level in LEVELS:
        x, cls, right, groups = data[level]
        names = list(features[level])
        options = (subsets or {}).get(level) or {"all": names}
        models[level], oof[level], chosen[level] = {}, {}, {}
        for c, name in enumerate(CLASSES):
            m = cls == c
            if m.sum() < 2 or len(np.unique(right[m])) < 2:
                models[level][name] = None
                continue
            drop = set((excluded or {}).get(name, ()))
            sets: dict[tuple[str, ...], str] = {}
            for sname, cols in options.items():
                sets.setdefault(tuple(f for f in cols if f not in drop), sname)
            fits = []
            for cols, sname in sets.items():
                idx = [names.index(f) for f in cols]
                model, conf = fit_class_model(x[m][:, idx], right[m], groups[m], cols)
                fits.append((sname, model, conf, drive_losses(conf, right[m], groups[m])))
            sname, model, conf, losses = min(fits, key=lambda f: float(f[3].mean()))
            models[level][name], oof[level][name] = model, conf
            chosen[level][name] = {
                "features": sname,
                "log_loss": round(log_loss(conf, right[m]), 4),
                "drive_log_loss": round(float(losses.mean()), 4),
            }
    cal = Calibrator(
        model_version=model_version,
        models=models,
        fitted_on=tuple(fitted_on),
        notes={**dict(notes or {}), "chosen": chosen},
    )
    return cal, oof
