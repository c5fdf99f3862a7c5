"""Shared REST shapes: the error body and the geodetic origin."""

from __future__ import annotations

import re
from typing import Any

from pydantic import BaseModel, Field

# An absolute POSIX path's directories (not a URL's: no ':' or '/' right before it).
_DIRECTORIES = re.compile(r"(?<![\w:/.~-])/(?:[^\s/'\"()\[\]{},:;]+/)+")


def without_directories(value: Any) -> Any:
    """`value` with every absolute path in its strings cut to the file name, recursively through
    dicts and lists: what a client is shown of a server-side message or record (where the
    service keeps its uploads and artifacts is the operator's business, not the client's)."""
    if isinstance(value, str):
        return _DIRECTORIES.sub("", value)
    if isinstance(value, dict):
        return {k: without_directories(v) for k, v in value.items()}
    if isinstance(value, list):
        return [without_directories(v) for v in value]
    return value


class ErrorPublic(BaseModel):
    """Every error response: a machine-readable code and a message naming the problem."""

    code: str
    message: str


class Origin(BaseModel):
    """A scene's geodetic origin (WGS84 degrees, metres)."""

    lat_deg: float = Field(ge=-90, le=90)
    lon_deg: float = Field(ge=-180, le=180)
    alt_m: float = 0.0
