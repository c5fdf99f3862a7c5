"""Writing a run's result: its label version and all its elements, in ONE transaction."""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely
from sqlalchemy import func, insert, select
from sqlalchemy.orm import Session

from autolabel.elements import MapElement
from autolabel.geojson_export import element_geometry
from server.db.models import AUTO_REVIEWER, Element, Job, JobStatus, LabelVersion, Review, Scene
from workers.labeling import LabelOutcome


def element_row(el: MapElement, *, index: int) -> dict[str, Any]:
    """Portable columns of one map-frame element: GeoJSON (metres), WKB, bbox, score."""
    geom = element_geometry(el.points, class_id=el.class_id, origin=None, crs="local")
    shape = el.geometry()
    min_x, min_y, max_x, max_y = shapely.bounds(shape).tolist()
    return {
        "element_key": el.element_id or f"e{index}",
        "class_id": el.class_id,
        "geometry": geom,
        "wkb": shapely.to_wkb(shape),
        "min_x_m": min_x,
        "min_y_m": min_y,
        "max_x_m": max_x,
        "max_y_m": max_y,
        "score": float(el.score),
        "frames_seen": int(el.attrs.get("frames_seen", 0) or 0),
        "attrs": {k: str(v) for k, v in el.attrs.items()},
    }


def write_version(
    session: Session, *, job_id: int, outcome: LabelOutcome, model_id: int | None = None
) -> LabelVersion:
    """Insert the version and its elements and mark the job succeeded; the caller commits.

    Idempotent per job: a job re-executed after its worker died finds its version (the
    job_id column is unique) and writes nothing, so exactly one version results.
    """
    job = session.get(Job, job_id, with_for_update=True)
    assert job is not None, f"job {job_id} vanished"
    existing = session.scalar(select(LabelVersion).where(LabelVersion.job_id == job_id))
    if existing is not None:
        return existing
    # Numbering per scene under the scene row lock (the queue's per-scene lock makes this
    # uncontended; the lock keeps it correct for any other writer).
    scene = session.get(Scene, job.scene_id, with_for_update=True)
    assert scene is not None
    number = (
        session.scalar(
            select(func.max(LabelVersion.number)).where(LabelVersion.scene_id == scene.id)
        )
        or 0
    ) + 1
    summary = outcome.summary
    rows = [
        {**element_row(el, index=i), "scene_id": scene.id}
        for i, el in enumerate(outcome.vector_map)
    ]
    extent = _extent(outcome.extent_m, rows)
    version = LabelVersion(
        scene_id=scene.id,
        job_id=job_id,
        number=number,
        model_version=outcome.model_version,
        model_id=model_id,
        config=outcome.config,
        timings=dict(summary.get("timings_s", {})),
        metrics={k: summary[k] for k in ("scene", "per_frame") if k in summary},
        summary=summary,
        artifacts={k: str(v) for k, v in outcome.files.items()},
        extent_min_x_m=extent[0] if extent else None,
        extent_min_y_m=extent[1] if extent else None,
        extent_max_x_m=extent[2] if extent else None,
        extent_max_y_m=extent[3] if extent else None,
    )
    session.add(version)
    session.flush()
    for row in rows:
        row["version_id"] = version.id
    if rows:
        session.execute(insert(Element), rows)
        record_auto_accepts(session, version, outcome.summary)
    if outcome.origin is not None and scene.origin_source != "request":
        scene.origin_lat_deg = outcome.origin.lat_deg
        scene.origin_lon_deg = outcome.origin.lon_deg
        scene.origin_alt_m = outcome.origin.alt_m
        scene.origin_source = "log"
    job.status = JobStatus.succeeded
    job.progress = 1.0
    job.stage = f"done: version {number}, {len(rows)} elements"
    job.error = None
    job.error_kind = None
    job.finished_at = func.now()
    return version


def record_auto_accepts(session: Session, version: LabelVersion, summary: dict[str, Any]) -> int:
    """The version's elements the pipeline auto-accepted (attrs review_state) get an `accept`
    review by the actor `auto`, in the same append-only history as a person's (who can reverse
    it with a later decision). Returns how many."""
    policy = summary.get("auto_accept") or {}
    comment = f"auto-accepted: calibrated confidence at or above its class's threshold for precision {policy.get('precision_target')}"
    rows = (
        session.execute(
            select(Element.id).where(
                Element.version_id == version.id,
                Element.attrs["review_state"].astext == "auto_accepted",
            )
        )
        .scalars()
        .all()
    )
    if rows:
        session.execute(
            insert(Review),
            [
                {
                    "element_id": i,
                    "decision": "accept",
                    "reviewer": AUTO_REVIEWER,
                    "comment": comment,
                }
                for i in rows
            ],
        )
    return len(rows)


def _extent(
    observed: tuple[float, float, float, float] | None, rows: list[dict[str, Any]]
) -> tuple[float, float, float, float] | None:
    """Where edits may go: the observed area (trajectory + patch) joined with the labels' bbox."""
    boxes = [observed] if observed is not None else []
    boxes += [(r["min_x_m"], r["min_y_m"], r["max_x_m"], r["max_y_m"]) for r in rows]
    if not boxes:
        return None
    arr = np.asarray(boxes, dtype=np.float64)
    return (
        float(arr[:, 0].min()),
        float(arr[:, 1].min()),
        float(arr[:, 2].max()),
        float(arr[:, 3].max()),
    )
