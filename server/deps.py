"""FastAPI dependencies: the settings, a DB session, the queue, and the caller's principal."""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Iterator
from typing import Annotated

import procrastinate
from fastapi import Depends, Request
from sqlalchemy.orm import Session, sessionmaker

from server.auth import Principal, authenticate, require_scope
from server.settings import Settings


async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


async def get_sessions(request: Request) -> sessionmaker[Session]:
    return request.app.state.sessions


def get_db(request: Request) -> Iterator[Session]:
    with request.app.state.sessions() as session:
        yield session


async def get_queue(request: Request) -> procrastinate.App:
    return request.app.state.queue


SettingsDep = Annotated[Settings, Depends(get_settings)]
SessionDep = Annotated[Session, Depends(get_db)]
SessionsDep = Annotated[sessionmaker[Session], Depends(get_sessions)]
QueueDep = Annotated[procrastinate.App, Depends(get_queue)]


def scope(name: str) -> Callable[..., Awaitable[Principal]]:
    """A dependency requiring a token with scope `name` (writes always need one).

    Auth dependencies are async: they do no I/O, and sync ones would cost a thread hop each.
    The header is read from the request, not declared as a parameter: OpenAPI documents the
    token as the `bearer` security scheme (server/openapi.py finds `required_scope`).
    """

    async def dep(request: Request, settings: SettingsDep) -> Principal:
        return require_scope(
            authenticate(request.headers.get("authorization"), settings.tokens), name
        )

    dep.required_scope = name  # type: ignore[attr-defined]
    return dep


async def reader(request: Request, settings: SettingsDep) -> Principal | None:
    """Reads are open unless settings.read_requires_token; then any valid token reads."""
    if not settings.read_requires_token:
        return None
    return authenticate(request.headers.get("authorization"), settings.tokens)


SubmitterDep = Annotated[Principal, Depends(scope("submit"))]
ReviewerDep = Annotated[Principal, Depends(scope("review"))]
AdminDep = Annotated[Principal, Depends(scope("admin"))]
ReaderDep = Annotated[Principal | None, Depends(reader)]
