"""The OpenAPI document as clients must read it: the bearer token as a security scheme, every
error answer a route gives with its `{"code", "message"}` body, ids bounded to what the database
holds. Routes declare their own domain errors (`errors(404, 409)`); auth answers (401, 403) and
the shape of 422 are filled in here from the route's dependencies and the settings.
"""

from __future__ import annotations

import re
from typing import Annotated, Any

from fastapi import FastAPI, Path, Query
from fastapi.dependencies.models import Dependant
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute, iter_route_contexts
from pydantic import BeforeValidator

from schemas.common import ErrorPublic
from server.settings import Settings

# Row ids and version numbers are PostgreSQL `integer`s (int4): a larger id names no row, and the
# schema says so instead of answering a valid-looking request with 422.
INT4_MAX = 2**31 - 1
_DECIMAL = re.compile(r"-?[0-9]+")


def parse_decimal(text: str) -> int:
    """An integer in a path or query as the schema's `integer`: decimal digits only. pydantic
    (and int()) also take " 5", "5\f", "5_0", which the schema calls strings (schemathesis
    found /jobs/5%0C answered as job 5). ValueError otherwise."""
    if not _DECIMAL.fullmatch(text):
        raise ValueError("must be a decimal integer")
    return int(text)


def _decimal_integer(value: object) -> object:
    return parse_decimal(value) if isinstance(value, str) else value


WireInt = BeforeValidator(_decimal_integer)
RowId = Annotated[int, Path(ge=1, le=INT4_MAX, description="a row id (1 .. 2^31 - 1)"), WireInt]
VERSION_DOC = "version number (default: the latest)"
VersionParam = Annotated[int | None, Query(ge=1, le=INT4_MAX, description=VERSION_DOC), WireInt]

BEARER = "bearer"
ERROR_DESCRIPTIONS = {
    400: "the body is not text (not UTF-8)",
    401: "missing, malformed or unknown bearer token",
    403: "the token lacks the scope this route needs, or a path outside the allowed roots",
    404: "no such row (scene, job, element, version or artifact)",
    409: "conflicts with the current state (an active job)",
    413: "the body is over the size limit",
    415: "unsupported content type",
    422: "a parameter or the body is invalid (the message names it)",
}
_ERROR_REF = {"$ref": "#/components/schemas/ErrorPublic"}


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    """`responses=` entries for the error answers a route gives besides 401/403/422."""
    return {
        code: {
            "description": ERROR_DESCRIPTIONS[code],
            "content": {"application/json": {"schema": _ERROR_REF}},
        }
        for code in codes
    }


def _scope_of(dependant: Dependant) -> str | None:
    """The scope a route's dependencies require (server.deps.scope marks its dependency)."""
    for dep in dependant.dependencies:
        scope = getattr(dep.call, "required_scope", None)
        if scope is not None:
            return str(scope)
        inner = _scope_of(dep)
        if inner is not None:
            return inner
    return None


def install_openapi(app: FastAPI, settings: Settings) -> None:
    """Replace app.openapi with the document described in the module docstring."""

    def build() -> dict[str, Any]:
        if app.openapi_schema is not None:
            return app.openapi_schema
        doc = get_openapi(
            title=app.title, version=app.version, summary=app.summary, routes=app.routes
        )
        components = doc.setdefault("components", {})
        schemas = components.setdefault("schemas", {})
        schemas["ErrorPublic"] = ErrorPublic.model_json_schema()
        for unused in ("HTTPValidationError", "ValidationError"):
            schemas.pop(unused, None)
        components["securitySchemes"] = {
            BEARER: {
                "type": "http",
                "scheme": "bearer",
                "description": "a token of `--token TOKEN=SCOPE` (scopes submit, review, admin); "
                "writes always need one, reads only with AUTOLABEL_READ_REQUIRES_TOKEN",
            }
        }
        for ctx in iter_route_contexts(app.routes):  # included routers flattened
            route = ctx.route
            if not isinstance(route, APIRoute) or not route.include_in_schema:
                continue
            scope = _scope_of(route.dependant)
            # health and the review page (HTML that asks for the token itself) answer without one
            guarded = scope is not None or (
                settings.read_requires_token and not {"health", "page"} & set(route.tags)
            )
            for method in ctx.methods or ():
                op = doc["paths"].get(ctx.path_format, {}).get(method.lower())
                if op is None:
                    continue
                _patch_operation(op, scope=scope, guarded=guarded)
        app.openapi_schema = doc
        return doc

    app.openapi = build  # type: ignore[method-assign]


def _patch_operation(op: dict[str, Any], *, scope: str | None, guarded: bool) -> None:
    responses = op.setdefault("responses", {})
    error = errors(401, 403, 422)
    if "422" in responses:  # FastAPI's HTTPValidationError: ours is ErrorPublic
        responses["422"] = error[422]
    if guarded:
        op["security"] = [{BEARER: []}]
        responses["401"] = error[401]
    if scope is not None and "403" not in responses:
        responses["403"] = {
            **error[403],
            "description": f"the token lacks the '{scope}' scope (admin implies it)",
        }
