"""Submit over HTTP -> job done -> map / GeoJSON as expected; versions; frames; metrics."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
import shapely
from shapely.geometry import shape

from autolabel import geodesy

fx = sys.modules["autolabel_service_fixtures"]


@pytest.fixture(scope="module")
def labeled(service):  # type: ignore[no-untyped-def]
    resp = service.submit(service.scene("flow"))
    assert resp.status_code == 202, resp.text
    body = resp.json()
    job = service.wait_job(body["job"]["id"])
    assert job["status"] == "succeeded", job
    return body["scene"]["id"], job


def test_submit_returns_scene_and_job(service) -> None:  # type: ignore[no-untyped-def]
    resp = service.submit(service.scene("shape"))
    assert resp.status_code == 202
    body = resp.json()
    assert body["job"]["status"] in ("queued", "running", "succeeded")
    assert body["scene"]["source"] == "upload"
    assert len(body["scene"]["sha256"]) == 64
    service.wait_job(body["job"]["id"])


def test_job_succeeds_with_one_version(service, labeled) -> None:  # type: ignore[no-untyped-def]
    scene_id, job = labeled
    assert job["progress"] == 1.0 and job["attempts"] == 1 and job["error"] is None
    versions = service.client.get(f"/scenes/{scene_id}/versions").json()
    assert versions["count"] == 1 and versions["versions"][0]["number"] == 1
    v = versions["versions"][0]
    assert v["summary"]["counts"] == {"divider": 2, "ped_crossing": 1, "boundary": 2}
    assert v["model_version"] == "oracle" and v["config"]["oracle"] is True
    assert "scene" in v["metrics"] and v["timings"]
    assert {"map.geojson", "frames.json", "recording.rrd"} <= set(v["files"])
    assert v["recording_url"].endswith(f"/scenes/{scene_id}/recording.rrd?version=1")
    assert v["viewer_url"].startswith("https://app.rerun.io/version/0.41.0/?url=http")


def test_map_elements_and_filters(service, labeled) -> None:  # type: ignore[no-untyped-def]
    scene_id, _ = labeled
    m = service.client.get(f"/scenes/{scene_id}/map").json()
    assert m["count"] == 5 and m["version"] == 1
    assert {e["review_status"] for e in m["elements"]} == {"pending"}
    divs = service.client.get(f"/scenes/{scene_id}/map", params={"class": "divider"}).json()
    assert [e["class_name"] for e in divs["elements"]] == ["divider", "divider"]
    # bbox around the crossing only (x 40..44) picks the crossing and the lines crossing it.
    box = service.client.get(f"/scenes/{scene_id}/map", params={"bbox": "41,-1,43,1"}).json()
    assert {e["class_name"] for e in box["elements"]} == {"ped_crossing"}
    far = service.client.get(f"/scenes/{scene_id}/map", params={"bbox": "500,500,600,600"}).json()
    assert far["count"] == 0
    bad = service.client.get(f"/scenes/{scene_id}/map", params={"class": "tree"})
    assert bad.status_code == 422 and "tree" in bad.json()["message"]


def test_geojson_is_rfc7946_wgs84(service, labeled, tmp_path) -> None:  # type: ignore[no-untyped-def]
    import geojson

    scene_id, _ = labeled
    resp = service.client.get(f"/scenes/{scene_id}/map.geojson")
    assert resp.status_code == 200 and resp.headers["content-type"].startswith(
        "application/geo+json"
    )
    fc = resp.json()
    assert geojson.loads(resp.text).is_valid
    assert "crs" not in fc and fc["autolabel"]["origin"]["lat_deg"] == fx.ORIGIN.lat_deg
    assert len(fc["features"]) == 5
    for feat in fc["features"]:
        geom = shape(feat["geometry"])
        assert shapely.is_valid(geom)
        coords = np.asarray(
            feat["geometry"]["coordinates"][0]
            if feat["geometry"]["type"] == "Polygon"
            else feat["geometry"]["coordinates"]
        )
        back = geodesy.to_local(coords[:, 0], coords[:, 1], origin=fx.ORIGIN)
        # oracle labels (GT rasterized at 0.3 m/px, traced, fused) lie on the GT
        assert fx.distance_to_gt_m(feat["properties"]["class_id"], back) < 0.6
        if feat["geometry"]["type"] == "Polygon":
            assert geom.exterior.is_ccw
        assert feat["properties"]["review_status"] == "pending"
        assert feat["properties"]["frames_seen"] >= 1
    # An independent reader (GDAL) agrees on the feature count.
    if shutil.which("ogrinfo") is None:
        pytest.skip("GDAL's ogrinfo is not installed (.ci/run installs gdal-bin)")
    path = tmp_path / "map.geojson"
    path.write_text(resp.text)
    out = subprocess.run(
        ["ogrinfo", "-ro", "-al", "-so", str(path)], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert "Feature Count: 5" in out.stdout


def test_geojson_local_crs(service, labeled) -> None:  # type: ignore[no-untyped-def]
    scene_id, _ = labeled
    fc = service.client.get(f"/scenes/{scene_id}/map.geojson", params={"crs": "local"}).json()
    assert fc["autolabel"]["crs"] == "local"
    for f in fc["features"]:
        g = f["geometry"]
        pts = np.asarray(g["coordinates"][0] if g["type"] == "Polygon" else g["coordinates"])
        assert fx.distance_to_gt_m(f["properties"]["class_id"], pts) < 0.6
        # the drive (x 0..19 m) with its 60 m patch sees x in [-30, 49]
        assert pts[:, 0].min() >= -30.5 and pts[:, 0].max() <= 49.5


def test_geojson_local_reads_in_gdal_as_the_local_metric_crs(service, labeled, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """?crs=local is not RFC 7946: it names its CRS (a `crs` member GDAL honours) and is not
    served as application/geo+json. GDAL reads the layer in the scene's transverse Mercator
    (not EPSG:4326 with 'degrees' up to the drive's length in metres), and reprojected to
    WGS84 it lands on the RFC 7946 export."""
    scene_id, _ = labeled
    local = service.client.get(f"/scenes/{scene_id}/map.geojson", params={"crs": "local"})
    assert local.headers["content-type"].startswith("application/json")
    assert (
        "crs" in local.json() and "Transverse Mercator" in local.json()["crs"]["properties"]["name"]
    )
    wgs = service.client.get(f"/scenes/{scene_id}/map.geojson").json()
    if shutil.which("ogrinfo") is None or shutil.which("ogr2ogr") is None:
        pytest.skip("GDAL's ogrinfo is not installed (.ci/run installs gdal-bin)")
    src = tmp_path / "local.geojson"
    src.write_text(local.text)
    info = subprocess.run(
        ["ogrinfo", "-ro", "-al", "-so", str(src)], capture_output=True, text=True
    )
    assert info.returncode == 0, info.stderr
    srs = info.stdout.split("Layer SRS WKT:", 1)[1]
    assert srs.lstrip().startswith("PROJCRS[") and "Transverse Mercator" in srs, srs[:400]
    for name, value in (("Latitude", fx.ORIGIN.lat_deg), ("Longitude", fx.ORIGIN.lon_deg)):
        assert re.search(rf'"{name} of natural origin",{value:g}\b', srs), srs[:600]
    out = tmp_path / "wgs84.geojson"
    conv = subprocess.run(
        [
            "ogr2ogr",
            "-f",
            "GeoJSON",
            "-t_srs",
            "EPSG:4326",
            "-lco",
            "COORDINATE_PRECISION=10",
            str(out),
            str(src),
        ],
        capture_output=True,
        text=True,
    )
    assert conv.returncode == 0, conv.stderr
    by_gdal = {
        f["properties"]["db_id"]: f["geometry"] for f in json.loads(out.read_text())["features"]
    }
    assert len(by_gdal) == len(wgs["features"]) == 5
    for f in wgs["features"]:
        ours, theirs = f["geometry"], by_gdal[f["properties"]["db_id"]]
        a = np.asarray(ours["coordinates"][0] if ours["type"] == "Polygon" else ours["coordinates"])
        b = np.asarray(
            theirs["coordinates"][0] if theirs["type"] == "Polygon" else theirs["coordinates"]
        )
        assert a.shape == b.shape and np.abs(a - b).max() < 1e-7, (a, b)  # ~1 cm


def test_frames_json_maptr_format(service, labeled) -> None:  # type: ignore[no-untyped-def]
    scene_id, _ = labeled
    resp = service.client.get(f"/scenes/{scene_id}/frames.json")
    assert resp.status_code == 200
    frames = resp.json()
    assert frames["results"], "no keyframes"
    first = next(iter(frames["results"].values()))
    assert {"pts", "pts_num", "type"} <= set(first[0])
    assert {v["type"] for v in first} >= {0, 2}
    # The crossing (map x 40..44) enters the 60 m patch once the ego passes x = 10.
    assert {v["type"] for vs in frames["results"].values() for v in vs} == {0, 1, 2}


def test_scene_listing_and_404(service, labeled) -> None:  # type: ignore[no-untyped-def]
    scene_id, _ = labeled
    scenes = service.client.get("/scenes").json()
    assert scene_id in [s["id"] for s in scenes["scenes"]]
    one = service.client.get(f"/scenes/{scene_id}").json()
    assert one["latest_version"] == 1 and one["origin_source"] == "log"
    missing = service.client.get("/scenes/999999")
    assert missing.status_code == 404 and "999999" in missing.json()["message"]
    assert service.client.get("/jobs/999999").status_code == 404


def test_health_and_metrics(service, labeled) -> None:  # type: ignore[no-untyped-def]
    assert service.client.get("/healthz").json()["status"] == "ok"
    text = service.client.get("/metrics").text
    succeeded = service.sql("SELECT count(*) FROM jobs WHERE status = 'succeeded'")[0][0]
    assert f'autolabel_jobs{{status="succeeded"}} {succeeded}' in text
    assert 'autolabel_job_duration_seconds_count{status="succeeded"}' in text


def test_openapi_lists_routes(service) -> None:  # type: ignore[no-untyped-def]
    paths = service.client.get("/openapi.json").json()["paths"]
    for p in (
        "/scenes",
        "/scenes/{scene_id}/map.geojson",
        "/elements/{element_id}/review",
        "/jobs/{job_id}/cancel",
    ):
        assert p in paths
    json.dumps(paths)


def test_recording_served_with_cors(service, labeled) -> None:  # type: ignore[no-untyped-def]
    scene_id, _ = labeled
    resp = service.client.get(
        f"/scenes/{scene_id}/recording.rrd", headers={"Origin": "https://app.rerun.io"}
    )
    assert (
        resp.status_code == 200
        and resp.headers["access-control-allow-origin"] == "https://app.rerun.io"
    )
    assert resp.content[:4] == b"RRF2"  # Rerun's file magic
    assert (
        service.client.get(f"/scenes/{scene_id}/recording.rrd", params={"version": 7}).status_code
        == 404
    )
