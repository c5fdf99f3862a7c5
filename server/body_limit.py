"""A byte cap on JSON request bodies, enforced while the body streams in.

Uploads (multipart, octet-stream) have their own streamed limit in the scenes route; every JSON
body (a review edit, a `{"uri"}` submission) is small by nature, so one cap for all of them keeps
a client from making the API parse megabytes (review edits with millions of vertices).
"""

from __future__ import annotations

from starlette.datastructures import Headers
from starlette.exceptions import HTTPException
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

MAX_JSON_BODY_BYTES = 1 << 20


class JsonBodyLimit:
    """ASGI middleware: 413 for a JSON body over `max_bytes` (declared or streamed)."""

    def __init__(self, app: ASGIApp, *, max_bytes: int = MAX_JSON_BODY_BYTES) -> None:
        if max_bytes <= 0:
            raise ValueError(f"max_bytes must be positive, got {max_bytes}")
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        ctype = headers.get("content-type", "")
        if "json" not in ctype.lower():
            await self.app(scope, receive, send)
            return
        message = f"JSON body exceeds the limit of {self.max_bytes} bytes"
        declared = headers.get("content-length", "")
        if declared.isdigit() and int(declared) > self.max_bytes:
            await JSONResponse({"code": "too_large", "message": message}, status_code=413)(
                scope, receive, send
            )
            return
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > self.max_bytes:
                    # An HTTPException passes FastAPI's body parsing unchanged, so the error
                    # handlers in server/errors.py answer it as JSON.
                    raise HTTPException(status_code=413, detail=message)
            return msg

        await self.app(scope, limited, send)
