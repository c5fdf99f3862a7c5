"""HEAD and OPTIONS as HTTP (RFC 9110) and CORS promise them: HEAD on every GET route answers
the GET's status and headers without a body (CORS grants the viewers GET and HEAD); a plain
OPTIONS (no CORS preflight: CORSMiddleware answers those first) gets 204 with `Allow`; and a 405
lists every method of the path in `Allow`, not only those of the first route on it."""

from __future__ import annotations

from fastapi.routing import iter_route_contexts
from starlette.routing import Match
from starlette.types import ASGIApp, Message, Receive, Scope, Send


def allowed_methods(scope: Scope) -> list[str]:
    """The methods the app answers on the request's path ([] when no route has the path)."""
    methods: set[str] = set()
    for ctx in iter_route_contexts(scope["app"].router.routes):  # included routers flattened
        match, _ = ctx.route.matches(scope)  # FULL: path and method; PARTIAL: the path only
        if match != Match.NONE and ctx.methods:
            methods |= set(ctx.methods)
    if not methods:
        return []
    if "GET" in methods:
        methods.add("HEAD")
    methods.add("OPTIONS")
    order = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS")
    return sorted(methods, key=lambda m: order.index(m) if m in order else len(order))


class HeadAndOptions:
    """ASGI middleware: HEAD runs the route's GET and drops the body; OPTIONS -> 204 + Allow."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        method = scope.get("method") if scope["type"] == "http" else None
        if method == "OPTIONS":
            allow = allowed_methods(scope)
            if allow:
                await send(
                    {
                        "type": "http.response.start",
                        "status": 204,
                        "headers": [(b"allow", ", ".join(allow).encode())],
                    }
                )
                await send({"type": "http.response.body", "body": b""})
                return
        if method == "HEAD" and "GET" in allowed_methods(scope):

            async def without_body(message: Message) -> None:
                if message["type"] == "http.response.body":
                    if message.get("more_body", False):
                        return
                    message = {"type": "http.response.body", "body": b""}
                await send(message)

            await self.app({**scope, "method": "GET"}, receive, without_body)
            return
        await self.app(scope, receive, send)
