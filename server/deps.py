"""FastAPI dependencies: the settings, a DB session, the queue, and the caller's principal."""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Iterator
from typing import Annotated

import procrastinate
from fastapi import Depends, Header, Request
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
    """

    async def dep(settings: SettingsDep, authorization: Annotated[str | None, Header()] = None) -> Principal:
        return require_scope(authenticate(authorization, settings.tokens), name)

    return dep


async def reader(
    settings: SettingsDep, authorization: Annotated[str | None, Header()] = None
) -> Principal | None:
    """Reads are open unless settings.read_requires_token; then any valid token reads."""
    if not settings.read_requires_token:
        return None
    return authenticate(authorization, settings.tokens)


SubmitterDep = Annotated[Principal, Depends(scope("submit"))]
ReviewerDep = Annotated[Principal, Depends(scope("review"))]
AdminDep = Annotated[Principal, Depends(scope("admin"))]
ReaderDep = Annotated[Principal | None, Depends(reader)]
