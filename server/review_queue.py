"""The review queue: a version's pending elements, riskiest first, each with its reasons.

Risk adds up what makes a label likely wrong:
  * low confidence: 1 - confidence (the calibrated probability that the element is right,
    autolabel/confidence; the raw score where the checkpoint had no calibrator);
  * disagreement across keyframes: the share of the keyframes whose patch the element crosses
    that do NOT hold a per-frame element of its class on it (`keyframe_agreement`), x 0.5;
  * a near-duplicate: another kept element of its class whose line lies within 1.0 m of it on
    average (one of the two is likely a copy), + 0.25;
  * a crossing: it crosses another kept element of its class (dividers and curbs do not cross
    one another; crossings do not overlap), + 0.25.
Kept elements are the version's elements not rejected, with edits' geometry. The weights put
confidence first (a pending element at 0.5 confidence outranks a confident duplicate) and let
each structural flag move an element by a quarter of the confidence scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from autolabel.grid import CLASSES
from server import map_query
from server.db.models import LabelVersion

DUPLICATE_M = 1.0
W_DISAGREE = 0.5
W_DUPLICATE = 0.25
W_CROSSING = 0.25
_SAMPLES = 20


@dataclass(frozen=True)
class QueueItem:
    state: map_query.ElementState
    scene_id: int
    risk: float
    reasons: tuple[str, ...]
    centroid_m: tuple[float, float]


def _line(geometry: dict) -> shapely.Geometry:
    coords = np.asarray(
        geometry["coordinates"][0] if geometry["type"] == "Polygon" else geometry["coordinates"]
    )[:, :2]
    return shapely.LineString(coords)


def _samples(line: shapely.Geometry) -> np.ndarray:
    return shapely.line_interpolate_point(line, np.linspace(0.0, 1.0, _SAMPLES), normalized=True)


def version_queue(session: Session, version: LabelVersion) -> list[QueueItem]:
    """The pending elements of one version with their risk and reasons (unsorted)."""
    states = map_query.element_states(session, version)
    kept = [s for s in states if s.status != "rejected"]
    lines = [_line(s.geometry) for s in kept]
    tree = shapely.STRtree(lines) if lines else None
    out = []
    for i, s in enumerate(kept):
        if s.status != "pending":
            continue
        el = s.element
        conf = float(el.score)
        risk = 1.0 - conf
        reasons = [f"confidence {conf:.2f}"]
        agree = el.attrs.get("keyframe_agreement")
        if agree is not None:
            a = float(agree)
            n = int(el.attrs.get("keyframes_covering", 0))
            risk += W_DISAGREE * (1.0 - a)
            if a < 1.0:
                reasons.append(f"held by {round(a * n)} of the {n} keyframes that see it")
        line = lines[i]
        dup_of, dup_m, cross_of = None, None, None
        assert tree is not None
        pts = _samples(line)
        for j in tree.query(line.buffer(DUPLICATE_M)):
            j = int(j)
            other = kept[j]
            if j == i or other.element.class_id != el.class_id:
                continue
            d = float(np.mean(shapely.distance(pts, lines[j])))
            if d <= DUPLICATE_M and (dup_m is None or d < dup_m):
                dup_of, dup_m = other.element.id, d
            if cross_of is None and (
                shapely.crosses(line, lines[j])
                or (
                    el.class_id == CLASSES.index("ped_crossing")
                    and shapely.intersects(line, lines[j])
                )
            ):
                cross_of = other.element.id
        if dup_of is not None:
            risk += W_DUPLICATE
            reasons.append(f"near-duplicate of element {dup_of} ({dup_m:.1f} m)")
        if cross_of is not None:
            risk += W_CROSSING
            reasons.append(f"crosses element {cross_of}")
        c = line.centroid
        out.append(
            QueueItem(s, el.scene_id, round(risk, 4), tuple(reasons), (float(c.x), float(c.y)))
        )
    return out


def ranked(items: list[QueueItem]) -> list[QueueItem]:
    """Riskiest first; ties by lower confidence, then by element id (a stable order)."""
    return sorted(items, key=lambda q: (-q.risk, q.state.element.score, q.state.element.id))


def latest_versions(session: Session) -> list[LabelVersion]:
    """Every scene's latest label version (the queue across scenes reads these)."""
    last = (
        select(LabelVersion.scene_id, func.max(LabelVersion.number).label("n"))
        .group_by(LabelVersion.scene_id)
        .subquery()
    )
    q = select(LabelVersion).join(
        last, (LabelVersion.scene_id == last.c.scene_id) & (LabelVersion.number == last.c.n)
    )
    return list(session.scalars(q.order_by(LabelVersion.scene_id)))
