"""Completing a review and exporting it: elements a reviewer adds, the completion, the export.

An added element is a new row of the version's elements (key `added/<n>`, score 1) whose first
history entry is an `add` review; from then on it is reviewed like any other. A completion is
refused while an element of the version has no decision (no review by a person or by `auto`),
and records the version's latest review id: the export of a completion is the review states up
to it, whatever is reviewed later.
"""

from __future__ import annotations

from collections import Counter

import shapely
from sqlalchemy import func, insert, select, text
from sqlalchemy.orm import Session

from autolabel.grid import CLASSES
from schemas.review_export import (
    CompletionPublic,
    ElementCreate,
    ExportElement,
    ExportLog,
    ReviewExport,
)
from server import map_query
from server.db.models import Element, LabelVersion, Review, ReviewCompletion, Scene
from server.errors import Conflict
from server.views import origin_of

GT_STATUSES = ("accepted", "edited", "added")
# the advisory-lock namespace of a version's adds and completions (the second key: its id)
VERSION_LOCK_NAMESPACE = 0x61646400


def lock_version(session: Session, version_id: int) -> None:
    """Serialise adds and completions of one version until the transaction ends. An advisory
    lock: a row lock (FOR UPDATE) needs UPDATE on label_versions, which the app role lacks
    (append-only, migration 0004)."""
    session.execute(
        text("SELECT pg_advisory_xact_lock(:ns, :version)"),
        {"ns": VERSION_LOCK_NAMESPACE, "version": version_id},
    )


def add_element(
    session: Session,
    scene: Scene,
    version: LabelVersion,
    body: ElementCreate,
    geometry: dict,
    *,
    reviewer: str,
) -> tuple[Element, Review]:
    """Insert the element (map-frame `geometry`, already validated) and its `add` review; the
    caller commits."""
    shape = shapely.geometry.shape(geometry)
    # two reviewers adding at once get distinct keys
    lock_version(session, version.id)
    n_added = session.scalar(
        select(func.count())
        .select_from(Element)
        .where(
            Element.version_id == version.id,
            Element.element_key.like(f"{map_query.ADDED_KEY_PREFIX}%"),
        )
    )
    min_x, min_y, max_x, max_y = shapely.bounds(shape).tolist()
    element_id = session.scalar(
        insert(Element)
        .values(
            version_id=version.id,
            scene_id=scene.id,
            element_key=f"{map_query.ADDED_KEY_PREFIX}{(n_added or 0) + 1:04d}",
            class_id=CLASSES.index(body.class_name),
            geometry=geometry,
            wkb=shapely.to_wkb(shape),
            min_x_m=min_x,
            min_y_m=min_y,
            max_x_m=max_x,
            max_y_m=max_y,
            score=1.0,
            frames_seen=0,
            attrs={"added_by": reviewer},
        )
        .returning(Element.id)
    )
    review = Review(
        element_id=element_id,
        decision="add",
        geometry=geometry,
        reviewer=reviewer,
        comment=body.comment,
    )
    session.add(review)
    session.flush()
    element = session.get(Element, element_id)
    assert element is not None
    return element, review


def complete_review(
    session: Session, scene: Scene, version: LabelVersion, *, reviewer: str, comment: str | None
) -> CompletionPublic:
    """Record the completion of `version`'s review; Conflict while elements are pending.
    The caller commits."""
    # against a concurrent add or completion reading other states
    lock_version(session, version.id)
    states = map_query.element_states(session, version)
    pending = [s for s in states if s.status == "pending"]
    if pending:
        ids = ", ".join(str(s.element.id) for s in pending[:10])
        more = f" and {len(pending) - 10} more" if len(pending) > 10 else ""
        raise Conflict(
            f"scene {scene.id} version {version.number} has {len(pending)} pending element(s) "
            f"without a decision (ids {ids}{more}): accept, reject or edit them first"
        )
    watermark = max((s.review.id for s in states if s.review is not None), default=0)
    row = ReviewCompletion(
        scene_id=scene.id,
        version_id=version.id,
        review_watermark=watermark,
        reviewer=reviewer,
        comment=comment,
    )
    session.add(row)
    session.flush()
    return completion_public(row, version, states)


def completion_public(
    row: ReviewCompletion, version: LabelVersion, states: list[map_query.ElementState]
) -> CompletionPublic:
    return CompletionPublic(
        id=row.id,
        scene_id=row.scene_id,
        version=version.number,
        review_watermark=row.review_watermark,
        reviewer=row.reviewer,
        comment=row.comment,
        created_at=row.created_at,
        counts=dict(Counter(s.status for s in states)),
    )


def review_export(session: Session, scene: Scene, version: LabelVersion) -> ReviewExport:
    """The reviewed map of `version` as of its latest completion; Conflict when it has none."""
    completion = map_query.latest_completion(session, version)
    if completion is None:
        raise Conflict(
            f"scene {scene.id} version {version.number} has no completed review: "
            f"POST /scenes/{scene.id}/review-complete once every element has a decision"
        )
    states = map_query.element_states(session, version, as_of=completion.review_watermark)

    def exported(s: map_query.ElementState) -> ExportElement:
        return ExportElement(
            id=s.element.id,
            element_key=s.element.element_key,
            class_id=s.element.class_id,
            class_name=CLASSES[s.element.class_id],  # type: ignore[arg-type]
            status=s.status,  # type: ignore[arg-type]
            score=s.element.score,
            geometry=s.geometry,
        )

    ext = (
        version.extent_min_x_m,
        version.extent_min_y_m,
        version.extent_max_x_m,
        version.extent_max_y_m,
    )
    return ReviewExport(
        scene_id=scene.id,
        version=version.number,
        model_version=version.model_version,
        log=ExportLog(
            name=scene.name, path=scene.log_path, sha256=scene.sha256, size_bytes=scene.size_bytes
        ),
        origin=origin_of(scene),
        extent_m=None if None in ext else ext,  # type: ignore[arg-type]
        completion=completion_public(completion, version, states),
        elements=[exported(s) for s in states if s.status in GT_STATUSES],
        rejected=[exported(s) for s in states if s.status == "rejected"],
    )
