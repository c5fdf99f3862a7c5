"""Review in Rerun: GET /scenes/{id}/recording.rrd and GET /scenes/{id}/viewer (docs/REVIEW.md).

A version's recording is written once by its worker. Reviews come later, so the served file is
the written one while the version has no review, and otherwise a copy with the scene map
re-logged in the current review states (`autolabel.rerun_log.relog_review`), cached on disk by
the version's review watermark (the latest review id, as map.geojson's cache is keyed): a new
review makes a new file, nothing is invalidated, and a viewer reloading the URL sees it.
"""

from __future__ import annotations

import time
from pathlib import Path
from urllib.parse import quote

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, RedirectResponse

from server import map_query
from server.db.models import LabelVersion
from server.deps import ReaderDep, SessionDep, SettingsDep
from server.errors import NotFound
from server.openapi import RowId, VersionParam, errors
from server.settings import Settings
from server.views import scene_or_404

router = APIRouter(prefix="/scenes", tags=["review"])

RECORDING = "recording.rrd"
# A superseded re-logged file is kept this long, so a download that just opened it finishes.
STALE_AFTER_S = 300.0


def viewer_link(viewer_url: str, recording_url: str) -> str:
    """The web viewer opening `recording_url` (Rerun's web viewer reads `?url=`)."""
    sep = "&" if "?" in viewer_url else "?"
    return f"{viewer_url}{sep}url={quote(recording_url, safe='')}"


def recording_url(request: Request, scene_id: int, number: int) -> str:
    return f"{str(request.base_url).rstrip('/')}/scenes/{scene_id}/recording.rrd?version={number}"


def _written(ver: LabelVersion, scene_id: int) -> Path:
    raw = ver.artifacts.get(RECORDING)
    if raw is None or not Path(raw).is_file():
        raise NotFound(f"scene {scene_id} version {ver.number} has no {RECORDING}")
    return Path(raw)


def _reviewed_copy(
    session: SessionDep, settings: Settings, ver: LabelVersion, src: Path, watermark: int
) -> Path:
    """The recording re-logged with the review states at `watermark` (built once per watermark)."""
    cache = settings.artifact_dir / "review-recordings"
    dst = cache / f"version-{ver.id}-review-{watermark}.rrd"
    if dst.is_file():
        return dst
    from autolabel.elements import VectorMap
    from autolabel.rerun_log import relog_review  # rerun, not torch: the API stays light

    states = map_query.element_states(session, ver)
    relog_review(
        src,
        dst,
        VectorMap(tuple(s.map_element() for s in states), frame="map"),  # edits' geometry
        {str(s.element.element_key): s.display_state for s in states},
    )
    now = time.time()
    for old in cache.glob(f"version-{ver.id}-review-*.rrd"):
        if old != dst and now - old.stat().st_mtime > STALE_AFTER_S:
            old.unlink(missing_ok=True)
    return dst


@router.get(
    "/{scene_id}/recording.rrd",
    response_class=FileResponse,
    responses={200: {"content": {"application/octet-stream": {}}}, **errors(404)},
)
def recording(
    scene_id: RowId,
    session: SessionDep,
    settings: SettingsDep,
    _: ReaderDep,
    version: VersionParam = None,
) -> FileResponse:
    """The Rerun recording of a version (latest by default), with the current review states in
    its scene map. CORS allows the configured viewer origins (settings.cors_origins)."""
    vk = map_query.version_key(session, scene_id, version)
    ver = map_query.version_or_404(session, scene_id, vk.number)
    path = _written(ver, scene_id)
    if vk.review_watermark:
        path = _reviewed_copy(session, settings, ver, path, vk.review_watermark)
    return FileResponse(
        path,
        media_type="application/octet-stream",
        filename=f"scene-{scene_id}-v{vk.number}.rrd",
        content_disposition_type="inline",
    )


@router.get(
    "/{scene_id}/viewer",
    status_code=307,
    response_class=RedirectResponse,
    responses={
        307: {
            "description": "to the Rerun web viewer",
            "headers": {"Location": {"schema": {"type": "string"}}},
        },
        **errors(404),
    },
)
def viewer(
    scene_id: RowId,
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    _: ReaderDep,
    version: VersionParam = None,
) -> RedirectResponse:
    """Redirect (307) to the Rerun web viewer (settings.rerun_viewer_url; `autolabel serve`
    hosts one) opening this scene's recording, pinned to the version number."""
    scene_or_404(session, scene_id)
    ver = map_query.version_or_404(session, scene_id, version)
    _written(ver, scene_id)
    return RedirectResponse(
        viewer_link(settings.rerun_viewer_url, recording_url(request, scene_id, ver.number)),
        status_code=307,
    )
