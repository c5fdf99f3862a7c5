"""What a client is told (issue 40 item 9): no server paths in jobs or versions, pydantic's
problems without its documentation links, the log's own origin in the 202, plain messages,
415 for a content type the route does not take."""

from __future__ import annotations

import json
import sys

fx = sys.modules["autolabel_service_fixtures"]


def _no_server_paths(service, text: str) -> None:  # type: ignore[no-untyped-def]
    data_dir = str(service.settings.data_dir.resolve())
    assert data_dir not in text and str(service.settings.data_dir) not in text, text
    assert "/uploads/" not in text and "/artifacts/" not in text, text


def test_job_error_and_version_summary_name_no_server_path(service) -> None:  # type: ignore[no-untyped-def]
    failed = service.submit(service.scene("nogt", with_gt=False)).json()
    job = service.wait_job(failed["job"]["id"])
    assert job["status"] == "failed" and "ground-truth" in job["error"], job
    _no_server_paths(service, job["error"])
    assert f"{failed['scene']['sha256']}.mcap" in job["error"]  # which file, by its public name
    # the row keeps the full message for the operator
    (stored,) = service.sql("SELECT error FROM jobs WHERE id = %s", job["id"])[0]
    assert str(service.settings.upload_dir.resolve()) in stored
    for listing in (
        service.client.get("/jobs").text,
        service.client.get(f"/jobs/{job['id']}").text,
    ):
        _no_server_paths(service, listing)

    ok = service.submit(service.scene("paths")).json()
    assert service.wait_job(ok["job"]["id"])["status"] == "succeeded"
    versions = service.client.get(f"/scenes/{ok['scene']['id']}/versions").json()["versions"]
    assert versions and versions[0]["summary"]["log"] == f"{ok['scene']['sha256']}.mcap"
    _no_server_paths(service, json.dumps(versions))


def test_bad_origin_message_has_no_pydantic_links(service) -> None:  # type: ignore[no-untyped-def]
    log = service.scene("origin")
    for origin in (
        {"lat_deg": 123, "lon_deg": 0},
        {"lon_deg": 0},
        {"lat_deg": "north", "lon_deg": 0},
    ):
        r = service.submit(log, origin=json.dumps(origin))
        message = r.json()["message"]
        assert r.status_code == 422 and "origin." in message, message
        assert "http" not in message and "pydantic" not in message and "\n" not in message, message
    r = service.submit(log, origin="{not json")
    assert r.status_code == 422 and "origin must be JSON" in r.json()["message"]
    r = service.client.post(
        "/scenes",
        json={"uri": "/x.mcap", "origin": {"lat_deg": 91, "lon_deg": 0}},
        headers=fx.SUBMIT,
    )
    assert (
        r.status_code == 422
        and "origin.lat_deg" in r.json()["message"]
        and "http" not in r.json()["message"]
    )


def test_submit_answer_shows_the_logs_own_origin(service) -> None:  # type: ignore[no-untyped-def]
    body = service.submit(service.scene("own-origin")).json()
    scene = body["scene"]
    assert scene["origin_source"] == "log", scene
    assert (
        scene["origin"]["lat_deg"] == fx.ORIGIN.lat_deg
        and scene["origin"]["lon_deg"] == fx.ORIGIN.lon_deg
    )
    override = service.submit(
        service.scene("override"), origin=json.dumps({"lat_deg": 10.0, "lon_deg": 20.0})
    ).json()
    assert (
        override["scene"]["origin_source"] == "request"
        and override["scene"]["origin"]["lat_deg"] == 10.0
    )
    for b in (body, override):
        service.wait_job(b["job"]["id"])


def test_no_version_message_reads_plainly(service) -> None:  # type: ignore[no-untyped-def]
    scene_id = service.submit(service.scene("noversion", with_gt=False)).json()["scene"]["id"]
    r = service.client.get(f"/scenes/{scene_id}/map")
    assert (
        r.status_code == 404 and r.json()["message"] == f"scene {scene_id} has no label version yet"
    )


def test_unsupported_content_type_is_415(service) -> None:  # type: ignore[no-untyped-def]
    before = service.sql("SELECT count(*) FROM scenes")
    for ctype in ("text/plain", "application/xml", "image/png"):
        r = service.client.post(
            "/scenes", content=b"hello", headers={**fx.SUBMIT, "content-type": ctype}
        )
        assert r.status_code == 415 and r.json()["code"] == "unsupported_media_type", r.text
        assert ctype in r.json()["message"] and "multipart/form-data" in r.json()["message"]
    r = service.client.post("/scenes", headers=fx.SUBMIT)  # no body, no content type
    assert r.status_code == 415, r.text
    assert service.sql("SELECT count(*) FROM scenes") == before


def test_head_options_and_405_agree_with_cors_and_the_routes(service) -> None:  # type: ignore[no-untyped-def]
    body = service.submit(service.scene("methods")).json()
    assert service.wait_job(body["job"]["id"])["status"] == "succeeded"
    url = f"/scenes/{body['scene']['id']}/map.geojson"
    get, head = service.client.get(url), service.client.head(url)
    assert head.status_code == 200 and head.content == b""
    assert head.headers["etag"] == get.headers["etag"] and head.headers["content-length"] == str(
        len(get.content)
    )
    assert service.client.head("/scenes/987654/map.geojson").status_code == 404
    opts = service.client.options("/scenes")
    assert opts.status_code == 204 and opts.headers["allow"] == "GET, HEAD, POST, OPTIONS"
    put = service.client.put("/scenes", headers=fx.SUBMIT)
    assert put.status_code == 405 and put.headers["allow"] == "GET, HEAD, POST, OPTIONS"
    assert (
        service.client.options(f"/jobs/{body['job']['id']}/cancel").headers["allow"]
        == "POST, OPTIONS"
    )
    # a CORS preflight still goes to CORSMiddleware: HEAD granted to a viewer origin
    pre = service.client.options(
        url, headers={"Origin": "https://app.rerun.io", "Access-Control-Request-Method": "HEAD"}
    )
    assert pre.status_code == 200 and "HEAD" in pre.headers["access-control-allow-methods"]


def test_openapi_documents_auth_errors_and_bounds(service) -> None:  # type: ignore[no-untyped-def]
    doc = service.client.get("/openapi.json").json()
    scheme = doc["components"]["securitySchemes"]["bearer"]
    assert scheme["type"] == "http" and scheme["scheme"] == "bearer"
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            names = [p["name"].lower() for p in op.get("parameters", [])]
            assert "authorization" not in names, (method, path)
            if method == "post":
                assert op["security"] == [{"bearer": []}] and {"401", "403"} <= set(
                    op["responses"]
                ), (method, path)
            if "{" in path:
                assert "404" in op["responses"], (method, path)
    submit = doc["paths"]["/scenes"]["post"]
    assert set(submit["requestBody"]["content"]) == {
        "multipart/form-data",
        "application/octet-stream",
        "application/json",
    }
    assert {"409", "413", "415", "422"} <= set(submit["responses"])
    scene_id = doc["paths"]["/scenes/{scene_id}"]["get"]["parameters"][0]["schema"]
    assert scene_id["maximum"] == 2**31 - 1
    r = service.client.get(f"/scenes/{2**31}")
    assert r.status_code == 422 and "scene_id" in r.json()["message"]


def test_filters_and_ids_read_as_the_schema_says(service) -> None:  # type: ignore[no-untyped-def]
    body = service.submit(service.scene("filters")).json()
    assert service.wait_job(body["job"]["id"])["status"] == "succeeded"
    base = f"/scenes/{body['scene']['id']}"
    # an empty value names nothing: 422 naming the parameter, as the schema's patterns say
    for route in ("map", "map.geojson"):
        for query in ("class=", "bbox=", "class=divider,"):
            r = service.client.get(f"{base}/{route}?{query}")
            assert r.status_code == 422 and query.split("=")[0] in r.json()["message"], (
                route,
                query,
                r.text,
            )
    assert service.client.get(f"{base}/map?review_status=").status_code == 422
    flipped = service.client.get(f"{base}/map", params={"bbox": "43,1,41,-1"}).json()
    assert flipped == service.client.get(f"{base}/map", params={"bbox": "41,-1,43,1"}).json()
    # integers are decimal digits: int() would read " 5", "5\f" and "5_0" (found by schemathesis)
    job = body["job"]["id"]
    assert service.client.get(f"/jobs/{job}").status_code == 200
    for bad in (f"{job}%0C", f"%20{job}", f"{job}_0", f"+{job}"):
        r = service.client.get(f"/jobs/{bad}")
        assert r.status_code == 422 and "job_id" in r.json()["message"], (bad, r.text)
    for route in ("map", "map.geojson"):
        assert service.client.get(f"{base}/{route}?version=1%0C").status_code == 422
    assert service.client.get("/jobs?limit=5_0").status_code == 422
