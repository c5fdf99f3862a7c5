"""Access (issue 9 item 4): every write route of the route table refuses without a token (401)
and with a token lacking its scope (403); tokens are compared with hmac.compare_digest and never
logged; no API path reads or writes outside the data dir and the allowed roots; CORS is GET-only."""

from __future__ import annotations

import hashlib
import hmac
import logging
import re
import sys

import pytest
from fastapi.routing import APIRoute, iter_route_contexts

fx = sys.modules["autolabel_service_fixtures"]
WRITE_METHODS = {"POST", "PUT", "PATCH", "DELETE"}
# The scope each write route needs; a new write route must be added here (and so be reviewed).
SCOPE_OF = {
    ("POST", "/scenes"): "submit",
    ("POST", "/scenes/{scene_id}/relabel"): "submit",
    ("POST", "/jobs/{job_id}/cancel"): "submit",
    ("POST", "/elements/{element_id}/review"): "review",
    ("POST", "/scenes/{scene_id}/elements"): "review",
    ("POST", "/scenes/{scene_id}/review-complete"): "review",
    ("POST", "/models"): "admin",
    ("POST", "/models/{model_id}/promote"): "admin",
}
TOKEN_WITH = {"submit": "sub-token", "review": "rev-token", "admin": "adm-token"}
# GETs open under read_requires_token: probes, and the review page, which holds no data (a
# navigation cannot send a token; its data calls are the guarded reads: test_review_page.py).
OPEN_READS = ("/healthz", "/metrics", "/scenes/{scene_id}/review")
TOKEN_WITHOUT = {"submit": "rev-token", "review": "sub-token", "admin": "rev-token"}


def _routes(app):  # type: ignore[no-untyped-def]
    """(method set, path, is an APIRoute) of every route, included routers flattened."""
    for ctx in iter_route_contexts(app.routes):
        yield set(ctx.methods or ()), ctx.path, isinstance(ctx.original_route, APIRoute)


def _write_routes(app) -> list[tuple[str, str]]:  # type: ignore[no-untyped-def]
    out = []
    for methods, path, is_api in _routes(app):
        # a mount or a plain Starlette route would bypass the dependency-based auth
        assert is_api or not methods & WRITE_METHODS, f"non-API write route {path}"
        out += [(m, path) for m in sorted(methods & WRITE_METHODS)]
    return out


def _call(service, method: str, path: str, token: str | None):  # type: ignore[no-untyped-def]
    url = re.sub(r"\{[^}]+\}", "1", path)
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    # a body that would pass validation, so only auth can refuse it
    return service.client.request(method, url, json={"decision": "accept"}, headers=headers)


def test_route_table_walk_every_write_route_needs_its_scope(service) -> None:  # type: ignore[no-untyped-def]
    routes = _write_routes(service.client.app)
    assert set(routes) == set(SCOPE_OF), (
        f"write routes changed: {sorted(set(routes) ^ set(SCOPE_OF))}"
    )
    before = service.sql(
        "SELECT (SELECT count(*) FROM scenes), (SELECT count(*) FROM jobs), (SELECT count(*) FROM reviews)"
    )
    for method, path in routes:
        need = SCOPE_OF[(method, path)]
        for token in (None, "not-a-token", "sub-token-but-longer", "sub-toke"):
            r = _call(service, method, path, token)
            assert r.status_code == 401, (method, path, token, r.status_code, r.text)
            assert r.json()["code"] == "unauthorized" and r.headers["www-authenticate"] == "Bearer"
        for header in ("Basic c3ViLXRva2Vu", "Bearer", "Bearer ", "sub-token"):
            r = service.client.request(
                method, re.sub(r"\{[^}]+\}", "1", path), headers={"Authorization": header}
            )
            assert r.status_code == 401, (method, path, header, r.text)
        for token in (TOKEN_WITHOUT[need], "read-token"):
            r = _call(service, method, path, token)
            assert r.status_code == 403, (method, path, token, r.status_code, r.text)
            assert need in r.json()["message"]
        for token in (TOKEN_WITH[need], "adm-token"):  # past auth: any answer but 401/403
            assert _call(service, method, path, token).status_code not in (401, 403), (method, path)
    after = service.sql(
        "SELECT (SELECT count(*) FROM scenes), (SELECT count(*) FROM jobs), (SELECT count(*) FROM reviews)"
    )
    assert after == before


def test_route_walk_catches_an_unprotected_route(service) -> None:  # type: ignore[no-untyped-def]
    """The walk must be able to fail: an app with one extra, unguarded write route."""
    from fastapi import FastAPI

    app = FastAPI()
    app.router.routes.extend(service.client.app.routes)

    @app.delete("/scenes/{scene_id}")
    def drop(scene_id: int) -> dict:
        return {}

    with pytest.raises(AssertionError, match="write routes changed"):
        routes = _write_routes(app)
        assert set(routes) == set(SCOPE_OF), (
            f"write routes changed: {sorted(set(routes) ^ set(SCOPE_OF))}"
        )


def test_reads_need_a_token_when_configured(db_url, tmp_path) -> None:  # type: ignore[no-untyped-def]
    svc = fx.make_service(db_url, tmp_path, read_requires_token=True)
    try:
        reads = [
            path
            for methods, path, is_api in _routes(svc.client.app)
            if is_api and "GET" in methods and path not in OPEN_READS
        ]
        assert len(reads) >= 10
        for path in reads:
            url = re.sub(r"\{[^}]+\}", "1", path)
            assert svc.client.get(url).status_code == 401, path
            assert (
                svc.client.get(url, headers={"Authorization": "Bearer read-token"}).status_code
                != 401
            ), path
    finally:
        svc.close()


def test_tokens_compared_in_constant_time(service, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    calls: list[tuple[bytes, bytes]] = []
    real = hmac.compare_digest

    def spy(a, b):  # type: ignore[no-untyped-def]
        calls.append((a, b))
        return real(a, b)

    monkeypatch.setattr(hmac, "compare_digest", spy)
    assert (
        service.client.post("/jobs/1/cancel", headers={"Authorization": "Bearer wrong"}).status_code
        == 401
    )
    # every configured token was compared by compare_digest (no early `==` on a prefix or length)
    assert {a for a, _ in calls} == {t.encode() for t in fx.TOKENS}
    assert all(b == b"wrong" for _, b in calls)


def test_tokens_never_logged(service, caplog) -> None:  # type: ignore[no-untyped-def]
    secret = "adm-token"
    caplog.set_level(logging.DEBUG)
    log = service.scene("logged")
    with caplog.at_level(logging.DEBUG):
        r = service.submit(log, headers={"Authorization": f"Bearer {secret}"})
        assert r.status_code == 202
        job = service.wait_job(r.json()["job"]["id"])
        service.client.post(
            f"/jobs/{job['id']}/cancel", headers={"Authorization": f"Bearer {secret}"}
        )
        service.client.post("/jobs/1/cancel", headers={"Authorization": "Bearer guess-me-token"})
        service.client.get("/scenes/2147483648", headers={"Authorization": f"Bearer {secret}"})
    text = "\n".join(
        f"{rec.getMessage()} {rec.args!r} {rec.exc_text or ''}" for rec in caplog.records
    )
    assert caplog.records, "nothing was logged: the check would be vacuous"
    assert secret not in text and "guess-me-token" not in text
    # and responses never echo a token either
    bad = service.client.post("/jobs/1/cancel", headers={"Authorization": "Bearer guess-me-token"})
    assert "guess-me-token" not in bad.text


def _state(service) -> tuple:  # type: ignore[no-untyped-def]
    return service.sql("SELECT count(*) FROM scenes")[0], sorted(
        str(p.relative_to(service.data_dir))
        for p in service.data_dir.rglob("*")
        if "pg" not in p.parts
    )


def test_uri_paths_stay_under_the_allowed_roots(service, tmp_path) -> None:  # type: ignore[no-untyped-def]
    root = service.settings.allowed_roots[0]
    outside = fx.write_scene(tmp_path / "secret.mcap")
    twin = root.parent / f"{root.name}-evil"  # shares the root's name as a string prefix
    twin.mkdir(exist_ok=True)
    fx.write_scene(twin / "x.mcap")
    (root / "linkdir").symlink_to(tmp_path, target_is_directory=True)
    before = _state(service)
    for uri in (
        "/etc/passwd",
        str(outside),
        f"file://{outside}",
        str(twin / "x.mcap"),
        f"{root}/../{root.name}-evil/x.mcap",
        f"{root}/linkdir/secret.mcap",  # a symlinked directory inside the root
        f"{root}/./linkdir/../linkdir/secret.mcap",
        "file:///proc/self/environ",
    ):
        r = service.client.post("/scenes", json={"uri": uri}, headers=fx.SUBMIT)
        assert r.status_code == 403, (uri, r.status_code, r.text)
        assert "outside the allowed roots" in r.json()["message"]
    for uri in ("\x00/etc/passwd", "//etc/passwd/../..", "~/x.mcap", "file:relative.mcap"):
        r = service.client.post("/scenes", json={"uri": uri}, headers=fx.SUBMIT)
        assert r.status_code in (403, 422), (uri, r.status_code, r.text)
    assert _state(service) == before


def test_upload_names_cannot_place_files(service, tmp_path) -> None:  # type: ignore[no-untyped-def]
    log = service.scene("named")
    escape = service.data_dir.parent / "escaped.mcap"
    for name in ("../../escaped.mcap", str(escape), "/etc/cron.d/x"):
        with open(log, "rb") as f:
            r = service.client.post(
                "/scenes",
                files={"file": (name, f, "application/octet-stream")},
                data={"name": name},
                headers=fx.SUBMIT,
            )
        assert r.status_code in (202, 409), r.text
        raw = service.client.post(
            "/scenes",
            content=log.read_bytes(),
            params={"name": name},
            headers={**fx.SUBMIT, "content-type": "application/octet-stream"},
        )
        assert raw.status_code in (202, 409), raw.text
    assert not escape.exists()
    # the upload lives only at its content address, whatever the client called it
    files = [p.name for p in service.settings.upload_dir.iterdir()]
    assert f"{hashlib.sha256(log.read_bytes()).hexdigest()}.mcap" in files
    assert all(re.fullmatch(r"[0-9a-f]{64}\.mcap", n) for n in files), files


def test_cors_is_reads_only_for_the_viewer(service) -> None:  # type: ignore[no-untyped-def]
    evil = {"Origin": "https://evil.example"}
    viewer = {"Origin": "https://app.rerun.io"}  # Rerun's hosted web viewer
    for origin in (evil, viewer):
        for path in ("/scenes", "/elements/1/review", "/jobs/1/cancel", "/scenes/1/relabel"):
            for method in ("POST", "PUT", "DELETE", "PATCH"):
                pre = service.client.options(
                    path, headers={**origin, "Access-Control-Request-Method": method}
                )
                assert pre.status_code == 400, (origin, path, method, pre.headers)
                assert method not in pre.headers.get("access-control-allow-methods", "")
    ok = service.client.options(
        "/scenes/1/recording.rrd",
        headers={
            **viewer,
            "Access-Control-Request-Method": "GET",
            "Access-Control-Request-Headers": "range",
        },
    )
    assert ok.status_code == 200, ok.headers
    assert set(ok.headers["access-control-allow-methods"].replace(" ", "").split(",")) <= {
        "GET",
        "HEAD",
    }
    simple = service.client.get("/healthz", headers=viewer)
    assert simple.headers["access-control-allow-origin"] in ("*", viewer["Origin"])
    assert "access-control-allow-credentials" not in simple.headers  # no cookies cross-origin
    allowed = getattr(service.settings, "cors_origins", ["*"])
    if "*" not in allowed:  # a configured origin list: any other origin gets no CORS grant
        other = service.client.get("/healthz", headers=evil)
        assert "access-control-allow-origin" not in other.headers


def test_demo_token_starting_with_a_dash_reaches_serve() -> None:
    """The demo's random url-safe token starts with "-" one time in 64. Passed as a separate
    argument, argparse took it for an option and the demo's service exited with code 2."""
    import argparse

    from autolabel.commands.demo import demo_serve_args
    from autolabel.commands.serve import _parse_tokens, add_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    for token in ("-Xy_9", "--ab", "plain"):
        args = parser.parse_args(demo_serve_args(token, None))
        assert _parse_tokens(args.token) == {token: ["submit", "review", "admin"]}
