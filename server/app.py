"""The app factory: `create_app(settings, database_url=...)` -> FastAPI. Never imports torch.

The database must already be migrated (the CLI and the test session run `server.db.migrate`).
`app_from_env()` is the factory uvicorn's worker processes import (`serve --api-workers N`).
"""

from __future__ import annotations

import gc
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.staticfiles import StaticFiles

from server import storage
from server.api.routes import (
    elements,
    health,
    jobs,
    models,
    recordings,
    review_complete,
    review_page,
    review_queue,
    scenes,
)
from server.auth import check_token_config
from server.body_limit import JsonBodyLimit
from server.db.engine import build_engine, build_sessionmaker
from server.errors import install_error_handlers
from server.geojson_cache import GeojsonCache
from server.http_methods import HeadAndOptions
from server.map_listener import MapChangeListener
from server.openapi import install_openapi
from server.queue import build_queue
from server.settings import Settings

log = logging.getLogger(__name__)

# How long startup waits for the map change listener before serving without it (hits validated).
LISTEN_WAIT_S = 5.0


def create_app(settings: Settings, *, database_url: str | None = None) -> FastAPI:
    """The REST API on `database_url` (default settings.database_url)."""
    url = database_url or settings.database_url
    if not url:
        raise ValueError("no database: pass database_url or set AUTOLABEL_DATABASE_URL")
    check_token_config(settings.tokens)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # One pooled connection per threadpool thread (anyio's default is 40): overflow
        # connections are closed after use, and a PostgreSQL connection costs a backend fork.
        engine = build_engine(url, pool_size=settings.api_db_pool_size, max_overflow=10)
        queue = build_queue(url, settings=settings, sync=True)
        cache = GeojsonCache(max_entries=256)
        app.state.settings = settings
        app.state.sessions = build_sessionmaker(engine)
        app.state.queue = queue
        app.state.geojson_cache = cache
        settings.upload_dir.mkdir(parents=True, exist_ok=True)
        # an upload cut off by this host's previous API process (killed mid-stream)
        storage.remove_dead_partial_uploads(settings.upload_dir)
        listener = MapChangeListener(url, cache) if settings.geojson_listen else None
        app.state.map_listener = listener
        if listener is not None:
            listener.start()
        if listener is not None and not await listener.wait_listening(LISTEN_WAIT_S):
            log.warning(
                "map change listener not up after %.0f s: cached GeoJSON is validated per request",
                LISTEN_WAIT_S,
            )
        # Everything built so far lives as long as the process: move it out of the collector's
        # generations, so a full collection under load does not walk it. (bench/service.py
        # --geojson-only, 50 concurrent: p99 > 50 ms in 3 of 8 series without, 0 of 6 with;
        # docs/SERVICE.md.)
        gc.collect()
        gc.freeze()
        try:
            with queue.open():
                yield
        finally:
            if listener is not None:
                await listener.stop()
            engine.dispose()

    app = FastAPI(
        title="autolabel",
        summary="Offline HD-map auto-labeling (PolyMap): submit scene logs, review, export GeoJSON",
        version="0.1.0",
        lifespan=lifespan,
    )
    # Starlette: the middleware added last runs first. HeadAndOptions sits inside CORS, so a
    # preflight is answered by CORSMiddleware and never reaches it.
    app.add_middleware(HeadAndOptions)
    # Reads cross-origin (Rerun's web viewer fetches recording.rrd by URL); writes need a token.
    # Only the configured viewer origins (settings.cors_origins), only reads.
    app.add_middleware(
        CORSMiddleware,
        allow_origins=settings.cors_origins,
        allow_methods=["GET", "HEAD"],
        allow_headers=["Range", "Authorization"],
        expose_headers=["Content-Length", "Content-Range", "Accept-Ranges"],
    )
    app.add_middleware(JsonBodyLimit)
    install_error_handlers(app)
    for router in (
        scenes.router,
        recordings.router,
        jobs.router,
        elements.router,
        review_complete.router,
        models.router,
        health.router,
    ):
        app.include_router(router)
    app.include_router(review_queue.router)
    app.include_router(review_page.router)
    # the review page's script and style (server/static; the page is GET /scenes/{id}/review)
    app.mount("/static", StaticFiles(directory=review_page.STATIC_DIR), name="static")
    install_openapi(app, settings)
    return app


def app_from_env() -> FastAPI:
    """The API with `Settings()` from the AUTOLABEL_* environment (AUTOLABEL_DATABASE_URL set):
    what each uvicorn worker process builds under `autolabel serve --api-workers N`."""
    return create_app(Settings())
