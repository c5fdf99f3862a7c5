"""Scenes: submit (upload or URI), list, get, relabel, map, GeoJSON, frames, versions, recording."""

from __future__ import annotations

import json
from collections.abc import AsyncGenerator, AsyncIterator
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, Response
from pydantic import ValidationError
from sqlalchemy import func, select
from starlette.datastructures import UploadFile
from starlette.formparsers import MultiPartException, MultiPartParser

from schemas.common import Origin
from schemas.elements import MapPublic
from schemas.jobs import JobPublic
from schemas.scenes import (
    SceneFromUriCreate,
    ScenePublic,
    ScenesPublic,
    SceneSubmitted,
    VersionPublic,
    VersionsPublic,
)
from server import map_query, scenes_service, storage
from server.api.routes.recordings import recording_url, viewer_link
from server.auth import authenticate
from server.db.models import LabelVersion, Scene
from server.deps import QueueDep, ReaderDep, SessionDep, SessionsDep, SettingsDep, SubmitterDep
from server.errors import InvalidInput, NotFound, TooLarge, UnsupportedMediaType, describe_errors
from server.geojson_cache import CachedMap, GeojsonCache
from server.mcap_check import check_mcap
from server.openapi import (
    INT4_MAX,
    VERSION_DOC,
    RowId,
    VersionParam,
    WireInt,
    errors,
    parse_decimal,
)
from server.settings import Settings
from server.views import scene_or_404, scene_public

router = APIRouter(prefix="/scenes", tags=["scenes"])

MULTIPART_OVERHEAD = 64 * 1024

SUBMIT_DOC = """Submit a scene log for labeling; returns 202 with the scene and its job.

* `multipart/form-data`: field `file` (the MCAP), optional `name`, optional `origin` (JSON
  `{"lat_deg", "lon_deg", "alt_m"}`). Streamed to disk, size-limited, checked as MCAP.
* `application/octet-stream`: the MCAP as the body, `?name=` and `?origin=` (JSON) in the query.
* `application/json`: `{"uri": "/abs/path.mcap", "name"?, "origin"?}` under an allowed root.
"""


async def _limited(stream: AsyncIterator[bytes], max_bytes: int) -> AsyncGenerator[bytes, None]:
    seen = 0
    async for chunk in stream:
        seen += len(chunk)
        if seen > max_bytes:
            raise TooLarge(f"upload exceeds the limit of {max_bytes - MULTIPART_OVERHEAD} bytes")
        yield chunk


async def _upload_chunks(upload: UploadFile) -> AsyncIterator[bytes]:
    while chunk := await upload.read(storage.CHUNK):
        yield chunk


def _origin_field(raw: Any) -> Origin | None:
    if raw is None or raw == "":
        return None
    try:
        return Origin.model_validate(json.loads(raw) if isinstance(raw, str) else raw)
    except ValidationError as exc:
        raise InvalidInput(
            f"origin must be JSON {{lat_deg, lon_deg, alt_m}}: {describe_errors(exc.errors(), prefix='origin')}"
        ) from None
    except ValueError as exc:  # not JSON at all
        raise InvalidInput(f"origin must be JSON {{lat_deg, lon_deg, alt_m}}: {exc}") from None


async def _receive_upload(
    request: Request, settings: Settings
) -> tuple[Path, int, str, str, Origin | None]:
    limit = settings.max_upload_bytes
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit + MULTIPART_OVERHEAD:
        raise TooLarge(f"upload of {declared} bytes exceeds the limit of {limit} bytes")
    parser = MultiPartParser(
        request.headers,
        _limited(request.stream(), limit + MULTIPART_OVERHEAD),
        max_files=1,
        max_fields=8,
    )
    try:
        form = await parser.parse()
    except MultiPartException as exc:
        raise InvalidInput(f"malformed multipart body: {exc.message}") from None
    try:
        upload = form.get("file")
        if not isinstance(upload, UploadFile):
            raise InvalidInput("multipart body needs a 'file' field with the MCAP")
        origin = _origin_field(form.get("origin"))  # before anything is written
        name = str(form.get("name") or upload.filename or "scene")
        tmp, size, sha = await storage.save_upload(
            _upload_chunks(upload), upload_dir=settings.upload_dir, max_bytes=limit
        )
        return tmp, size, sha, name, origin
    finally:
        await form.close()


def _uri_body_schema() -> dict[str, Any]:
    """SceneFromUriCreate as an OpenAPI schema (Origin is a component already: ScenePublic's)."""
    schema = SceneFromUriCreate.model_json_schema(ref_template="#/components/schemas/{model}")
    schema.pop("$defs", None)
    return schema


ORIGIN_JSON = 'JSON `{"lat_deg", "lon_deg", "alt_m"?}`: overrides the log\'s own origin'
SUBMIT_BODY: dict[str, Any] = {
    "required": True,
    "content": {
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "required": ["file"],
                "properties": {
                    "file": {
                        "type": "string",
                        "format": "binary",
                        "description": "the MCAP scene log",
                    },
                    "name": {"type": "string", "description": "default: the file name"},
                    "origin": {"type": "string", "description": ORIGIN_JSON},
                },
            }
        },
        "application/octet-stream": {
            "schema": {"type": "string", "format": "binary", "description": "the MCAP scene log"}
        },
        "application/json": {"schema": _uri_body_schema()},
    },
}
SUBMIT_QUERY: list[dict[str, Any]] = [
    {
        "name": "name",
        "in": "query",
        "schema": {"type": "string"},
        "description": "application/octet-stream only",
    },
    {
        "name": "origin",
        "in": "query",
        "schema": {"type": "string"},
        "description": f"application/octet-stream only; {ORIGIN_JSON}",
    },
]


@router.post(
    "",
    status_code=202,
    response_model=SceneSubmitted,
    description=SUBMIT_DOC,
    responses=errors(403, 409, 413, 415, 422),
    openapi_extra={"requestBody": SUBMIT_BODY, "parameters": SUBMIT_QUERY},
)
async def submit_scene(
    request: Request, settings: SettingsDep, sessions: SessionsDep, queue: QueueDep, _: SubmitterDep
) -> SceneSubmitted:
    ctype = request.headers.get("content-type", "")
    tmp: Path | None = None
    if ctype.startswith("multipart/form-data"):
        tmp, size, sha, name, origin = await _receive_upload(request, settings)
        source = "upload"
        path = tmp
    elif ctype.startswith("application/octet-stream"):
        # The raw log as the body (query: name, origin): one streamed write, no multipart parse.
        origin = _origin_field(request.query_params.get("origin"))
        name = request.query_params.get("name") or "scene"
        limit = settings.max_upload_bytes
        declared = request.headers.get("content-length")
        if declared is not None and declared.isdigit() and int(declared) > limit:
            raise TooLarge(f"upload of {declared} bytes exceeds the limit of {limit} bytes")
        tmp, size, sha = await storage.save_upload(
            request.stream(), upload_dir=settings.upload_dir, max_bytes=limit
        )
        source = "upload"
        path = tmp
    elif ctype.startswith("application/json"):
        try:
            body = SceneFromUriCreate.model_validate_json(await request.body())
        except ValidationError as exc:
            raise InvalidInput(f"invalid JSON body: {describe_errors(exc.errors())}") from None
        path = storage.resolve_under_roots(body.uri, settings.allowed_roots)
        size = path.stat().st_size
        sha = await run_in_threadpool(storage.sha256_of, path)
        name, origin, source = body.name or path.stem, body.origin, "uri"
    else:
        raise UnsupportedMediaType(
            f"unsupported content type {ctype!r}: send multipart/form-data, application/octet-stream or application/json"
        )
    try:
        checked = await run_in_threadpool(check_mcap, path, name=name)
        if tmp is not None:
            path = storage.commit_upload(tmp, upload_dir=settings.upload_dir, sha256=sha)
            tmp = None
    finally:
        if tmp is not None:
            tmp.unlink(missing_ok=True)

    def create() -> SceneSubmitted:
        with sessions.begin() as s:
            scene = scenes_service.create_scene(
                s,
                name=name,
                source=source,
                log_path=path,
                size_bytes=size,
                sha256=sha,
                origin=origin,
                log_origin=checked.origin,
                topics=checked.topics,
            )
            scene_id = scene.id
        job = scenes_service.enqueue_label_job(sessions, queue, scene_id=scene_id)
        with sessions() as s:
            return SceneSubmitted(
                scene=scene_public(s, scene_or_404(s, scene_id)), job=JobPublic.model_validate(job)
            )

    return await run_in_threadpool(create)


@router.get("", response_model=ScenesPublic)
def list_scenes(
    session: SessionDep,
    _: ReaderDep,
    limit: Annotated[int, Query(ge=1, le=1000), WireInt] = 100,
    offset: Annotated[int, Query(ge=0, le=INT4_MAX), WireInt] = 0,
) -> ScenesPublic:
    count = session.scalar(select(func.count()).select_from(Scene)) or 0
    scenes = session.scalars(select(Scene).order_by(Scene.id.desc()).limit(limit).offset(offset))
    return ScenesPublic(scenes=[scene_public(session, s) for s in scenes], count=count)


@router.get("/{scene_id}", response_model=ScenePublic, responses=errors(404))
def get_scene(scene_id: RowId, session: SessionDep, _: ReaderDep) -> ScenePublic:
    return scene_public(session, scene_or_404(session, scene_id))


@router.post(
    "/{scene_id}/relabel",
    status_code=202,
    response_model=SceneSubmitted,
    responses=errors(404, 409),
)
def relabel(
    scene_id: RowId, sessions: SessionsDep, queue: QueueDep, _: SubmitterDep
) -> SceneSubmitted:
    job = scenes_service.enqueue_label_job(sessions, queue, scene_id=scene_id)
    with sessions() as s:
        return SceneSubmitted(
            scene=scene_public(s, scene_or_404(s, scene_id)), job=JobPublic.model_validate(job)
        )


@router.get("/{scene_id}/versions", response_model=VersionsPublic, responses=errors(404))
def versions(
    scene_id: RowId, request: Request, session: SessionDep, settings: SettingsDep, _: ReaderDep
) -> VersionsPublic:
    scene_or_404(session, scene_id)
    rows = session.scalars(
        select(LabelVersion).where(LabelVersion.scene_id == scene_id).order_by(LabelVersion.number)
    )
    out = []
    for v in rows:
        extra: dict[str, object] = {"files": sorted(v.artifacts)}
        if "recording.rrd" in v.artifacts:
            rrd = recording_url(request, scene_id, v.number)
            extra["recording_url"] = rrd
            extra["viewer_url"] = viewer_link(settings.rerun_viewer_url, rrd)
        out.append(VersionPublic.model_validate(v).model_copy(update=extra))
    return VersionsPublic(versions=out, count=len(out))


def _states(
    session: SessionDep,
    scene_id: int,
    version: int | None,
    classes: list[str] | None,
    min_score: float | None,
    bbox: str | None,
    review_status: list[str] | None,
) -> tuple[Scene, LabelVersion, list[map_query.ElementState]]:
    scene = scene_or_404(session, scene_id)
    ver = map_query.version_or_404(session, scene_id, version)
    statuses = {p for s in review_status or () for p in s.split(",")} or None
    if statuses:
        bad = statuses - set(map_query.REVIEW_STATUSES)
        if bad:
            raise InvalidInput(
                f"unknown review_status {sorted(bad)}; use {', '.join(map_query.REVIEW_STATUSES)}"
            )
    states = map_query.element_states(
        session,
        ver,
        class_ids=map_query.parse_classes(classes),
        min_score=min_score,
        bbox_m=map_query.parse_bbox(bbox),
        statuses=statuses,
    )
    return scene, ver, states


def _names_pattern(names: tuple[str, ...]) -> str:
    """One name or a comma list of them. Not empty: a `class=` names no class (422), and a
    schema that allowed it would let a malformed value read as a valid one on the wire."""
    one = "(" + "|".join(names) + ")"
    return f"^{one}(,{one})*$"


_NUMBER = r"[-+]?(\d+(\.\d*)?|\.\d+)([eE][-+]?\d{1,2})?"
CLASS_PATTERN = _names_pattern(map_query.CLASS_NAMES)
STATUS_PATTERN = _names_pattern(map_query.REVIEW_STATUSES)
BBOX_PATTERN = f"^{_NUMBER},{_NUMBER},{_NUMBER},{_NUMBER}$"
CLASS_DOC = "class name(s), repeated or comma-separated: divider, ped_crossing, boundary"
BBOX_DOC = "x0,y0,x1,y1: two opposite corners in map-frame metres (any order)"
# The patterns are documented, and checked by map_query's parsers (their messages name the bad
# value; pydantic's would quote the regular expression).
FilterClass = Query(
    default=None,
    alias="class",
    description=CLASS_DOC,
    json_schema_extra={"items": {"type": "string", "pattern": CLASS_PATTERN}},
)
FilterScore = Query(default=None, ge=0.0, le=1.0)
FilterBbox = Query(default=None, description=BBOX_DOC, json_schema_extra={"pattern": BBOX_PATTERN})
FilterStatus = Query(
    default=None,
    description="pending, accepted, rejected, edited, added (repeated or comma-separated)",
    json_schema_extra={"items": {"type": "string", "pattern": STATUS_PATTERN}},
)


@router.get("/{scene_id}/map", response_model=MapPublic, responses=errors(404))
def scene_map(
    scene_id: RowId,
    session: SessionDep,
    _: ReaderDep,
    version: VersionParam = None,
    classes: list[str] | None = FilterClass,
    min_score: float | None = FilterScore,
    bbox: str | None = FilterBbox,
    review_status: list[str] | None = FilterStatus,
) -> MapPublic:
    _scene, ver, states = _states(
        session, scene_id, version, classes, min_score, bbox, review_status
    )
    return MapPublic(
        scene_id=scene_id,
        version=ver.number,
        count=len(states),
        elements=[s.public() for s in states],
    )


def _etag_matches(if_none_match: str | None, etag: str) -> bool:
    """RFC 9110 If-None-Match: weak comparison against a list of entity tags, or '*'."""
    if not if_none_match:
        return False
    tags = [t.strip().removeprefix("W/") for t in if_none_match.split(",")]
    return "*" in tags or etag in tags


# map.geojson parses its query itself: FastAPI's per-parameter solving was most of a cache
# hit's CPU (cProfile of in-process hits). The parameters are documented here instead.
GEOJSON_QUERY: list[dict[str, Any]] = [
    {
        "name": "version",
        "in": "query",
        "schema": {"type": "integer", "minimum": 1, "maximum": INT4_MAX},
        "description": VERSION_DOC,
    },
    {
        "name": "crs",
        "in": "query",
        "schema": {"enum": ["wgs84", "local"], "default": "wgs84"},
        "description": "wgs84: RFC 7946 [lon, lat]; local: map-frame metres, with a `crs` member "
        "naming the scene's local projection (GDAL reads it), served as application/json",
    },
    {
        "name": "class",
        "in": "query",
        "schema": {"type": "array", "items": {"type": "string", "pattern": CLASS_PATTERN}},
        "description": CLASS_DOC,
    },
    {"name": "min_score", "in": "query", "schema": {"type": "number", "minimum": 0, "maximum": 1}},
    {
        "name": "bbox",
        "in": "query",
        "schema": {"type": "string", "pattern": BBOX_PATTERN},
        "description": BBOX_DOC,
    },
]


def _geojson_params(request: Request) -> tuple[Any, ...]:
    """(version, crs, classes, min_score, bbox) from the query; InvalidInput names a bad one.
    Classes and bbox are checked when a body is built (an invalid one is never cached)."""
    q = request.query_params
    raw_version, version = q.get("version"), None
    if raw_version is not None:
        try:
            version = parse_decimal(raw_version)
        except ValueError:
            raise InvalidInput(f"version must be an integer, got {raw_version!r}") from None
        if not 1 <= version <= INT4_MAX:
            raise InvalidInput(f"version must be in 1..{INT4_MAX}, got {version}")
    crs = q.get("crs", "wgs84")
    if crs not in ("wgs84", "local"):
        raise InvalidInput(f"crs must be 'wgs84' or 'local', got {crs!r}")
    raw_score, min_score = q.get("min_score"), None
    if raw_score is not None:
        try:
            min_score = float(raw_score)
        except ValueError:
            min_score = -1.0
        if not 0.0 <= min_score <= 1.0:  # NaN fails too
            raise InvalidInput(f"min_score must be a number in [0, 1], got {raw_score!r}")
    return version, crs, tuple(q.getlist("class")), min_score, q.get("bbox")


@router.get(
    "/{scene_id}/map.geojson",
    response_class=Response,
    responses={
        200: {
            "description": "the map: application/geo+json (crs=wgs84) or application/json (crs=local)",
            "content": {
                "application/geo+json": {"schema": {"type": "object"}},
                "application/json": {"schema": {"type": "object"}},
            },
            "headers": {"ETag": {"schema": {"type": "string"}}},
        },
        304: {"description": "Not modified: the If-None-Match ETag is still current"},
        **errors(404, 422),
    },
    openapi_extra={"parameters": GEOJSON_QUERY},
)
async def scene_geojson(scene_id: RowId, request: Request) -> Response:
    """The reviewed map as RFC 7946 GeoJSON (WGS84), or map-frame metres with ?crs=local (a
    GeoJSON with a `crs` member naming the scene's local CRS, as application/json).

    Carries an ETag; a request with a current `If-None-Match` gets 304 with no body."""
    # The hot path. A cache hit while the change listener is up costs no query and no thread
    # hop (server/geojson_cache.py says why that stays current).
    settings: Settings = request.app.state.settings
    if settings.read_requires_token:  # deps.reader, inline (a dependency costs a solve)
        authenticate(request.headers.get("authorization"), settings.tokens)
    params = _geojson_params(request)
    cache: GeojsonCache = request.app.state.geojson_cache
    entry = cache.get(scene_id, params) if cache.live else None
    if entry is None:
        entry = await run_in_threadpool(_build_geojson, request, scene_id, params)
    headers = {"ETag": entry.etag, "Cache-Control": "no-cache"}
    if _etag_matches(request.headers.get("if-none-match"), entry.etag):
        return Response(status_code=304, headers=headers)
    # RFC 7946's media type only for RFC 7946 (WGS84) bodies; local metres are plain JSON
    media = "application/geo+json" if params[1] == "wgs84" else "application/json"
    return Response(entry.body, media_type=media, headers=headers)


def _build_geojson(request: Request, scene_id: int, params: tuple[Any, ...]) -> CachedMap:
    version, crs, classes, min_score, bbox = params
    cache: GeojsonCache = request.app.state.geojson_cache
    token = cache.token(scene_id)  # before the first query (see GeojsonCache)
    with request.app.state.sessions() as session:
        vk = map_query.version_key(session, scene_id, version)
        if not cache.live:
            cached = cache.get(scene_id, params)
            if cached is not None and cached.version_key == vk:
                return cached
        scene, ver, states = _states(
            session, scene_id, vk.number, list(classes), min_score, bbox, None
        )
        completion = map_query.latest_completion(session, ver)
        body = json.dumps(
            map_query.reviewed_geojson(scene, ver, states, crs=crs, completion=completion)
        ).encode()
    entry = CachedMap.build(body, vk)
    cache.put(scene_id, params, entry, token=token)
    return entry


def _artifact(session: SessionDep, scene_id: int, version: int | None, name: str) -> Path:
    scene_or_404(session, scene_id)
    ver = map_query.version_or_404(session, scene_id, version)
    raw = ver.artifacts.get(name)
    if raw is None or not Path(raw).is_file():
        raise NotFound(f"scene {scene_id} version {ver.number} has no {name}")
    return Path(raw)


@router.get(
    "/{scene_id}/frames.json",
    response_class=FileResponse,
    responses={
        200: {"content": {"application/json": {"schema": {"type": "object"}}}},
        **errors(404),
    },
)
def frames(
    scene_id: RowId, session: SessionDep, _: ReaderDep, version: VersionParam = None
) -> FileResponse:
    """Per-keyframe predictions in MapTR's result format (ego frame)."""
    return FileResponse(
        _artifact(session, scene_id, version, "frames.json"), media_type="application/json"
    )


# GET /scenes/{id}/recording.rrd and /viewer live in recordings.py (review in Rerun).
