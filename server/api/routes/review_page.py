"""GET /scenes/{id}/review: the review page (server/static/review.html, docs/REVIEW.md).

A plain HTML page with its script and style beside it (server/static, served under /static):
the Rerun web viewer (settings.rerun_viewer_url) in an iframe on the scene's recording, the
review queue, and accept / reject / next on buttons and keys. Every datum the page shows comes
from the REST API with the reviewer's token, so the page itself holds nothing to protect: with
open reads an unknown scene is a 404, and with `read_requires_token` (a navigation cannot send
a bearer token) the same page is served for any id without a lookup, and its data calls answer
401 until the reviewer gives a token.
"""

from __future__ import annotations

from pathlib import Path
from urllib.parse import urlsplit

from fastapi import APIRouter
from fastapi.responses import FileResponse

from server.deps import SessionDep, SettingsDep
from server.openapi import RowId, errors
from server.views import scene_or_404

STATIC_DIR = Path(__file__).resolve().parents[2] / "static"
PAGE = STATIC_DIR / "review.html"

router = APIRouter(tags=["review", "page"])


def _origin(url: str) -> str:
    parts = urlsplit(url)
    return f"{parts.scheme}://{parts.netloc}"


def content_security_policy(viewer_url: str) -> str:
    """Only this API's script, style and data; frames only from the web viewer's origin."""
    return "; ".join(
        (
            "default-src 'none'",
            "script-src 'self'",
            "style-src 'self'",
            "connect-src 'self'",
            "img-src 'self' data:",
            f"frame-src {_origin(viewer_url)}",
            "base-uri 'none'",
            "form-action 'none'",
            "frame-ancestors 'none'",
        )
    )


@router.get(
    "/scenes/{scene_id}/review",
    response_class=FileResponse,
    responses={200: {"content": {"text/html": {}}}, **errors(404)},
)
def review_page(scene_id: RowId, session: SessionDep, settings: SettingsDep) -> FileResponse:
    """The review page of a scene's latest version (`?version=N` pins one): the recording in
    the web viewer beside the review queue; keys a (accept), r (reject), n (next)."""
    if not settings.read_requires_token:
        scene_or_404(session, scene_id)
    return FileResponse(
        PAGE,
        media_type="text/html; charset=utf-8",
        headers={
            "Content-Security-Policy": content_security_policy(settings.rerun_viewer_url),
            "Cache-Control": "no-cache",
            "Referrer-Policy": "no-referrer",
            "X-Content-Type-Options": "nosniff",
        },
    )
