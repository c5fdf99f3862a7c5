"""map.geojson served from the per-process cache without a query, kept current by LISTEN/NOTIFY
across API instances on one database; the validated fallback; ETag / If-None-Match -> 304."""

from __future__ import annotations

import asyncio
import sys
import time
from collections.abc import Iterator
from typing import Any

import psycopg
import pytest
from sqlalchemy import event

from server.geojson_cache import CachedMap, GeojsonCache
from server.map_listener import APPLICATION_NAME, MapChangeListener
from server.map_query import VersionKey
from server.settings import Settings

fx = sys.modules["autolabel_service_fixtures"]
VK = VersionKey(1, 1, (None, None, None), 0)


# -- the cache alone -----------------------------------------------------------------------


def test_put_after_an_overlapping_invalidation_is_dropped() -> None:
    cache = GeojsonCache(max_entries=4)
    token = cache.token(7)
    cache.invalidate_scene(7)  # a change committed while the body was being built
    assert not cache.put(7, "p", CachedMap.build(b"old", VK), token=token)
    assert cache.get(7, "p") is None
    # another scene's change does not spoil this scene's put
    token = cache.token(7)
    cache.invalidate_scene(8)
    assert cache.put(7, "p", CachedMap.build(b"new", VK), token=token)
    assert cache.get(7, "p").body == b"new"  # type: ignore[union-attr]
    # going live or not live drops everything and spoils every token read before
    token = cache.token(7)
    cache.set_live(True)
    assert cache.get(7, "p") is None and len(cache) == 0
    assert not cache.put(7, "p", CachedMap.build(b"x", VK), token=token)


def test_invalidate_scene_drops_only_that_scene_and_lru_is_bounded() -> None:
    cache = GeojsonCache(max_entries=3)
    for scene, params in [(1, "a"), (1, "b"), (2, "a")]:
        cache.put(
            scene,
            params,
            CachedMap.build(f"{scene}{params}".encode(), VK),
            token=cache.token(scene),
        )
    cache.invalidate_scene(1)
    assert cache.get(1, "a") is None and cache.get(1, "b") is None
    assert cache.get(2, "a") is not None
    for i in range(5):
        cache.put(3, i, CachedMap.build(b"x", VK), token=cache.token(3))
    assert len(cache) == 3
    with pytest.raises(ValueError, match="max_entries must be >= 1, got 0"):
        GeojsonCache(max_entries=0)


def test_etag_is_a_quoted_hash_of_the_body() -> None:
    a, b = CachedMap.build(b"{}", VK), CachedMap.build(b"{ }", VK)
    assert a.etag.startswith('"') and a.etag.endswith('"') and a.etag != b.etag
    assert CachedMap.build(b"{}", VK).etag == a.etag


# -- two API instances on one database -----------------------------------------------------


@pytest.fixture(scope="module")
def other(db_url: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """A second API instance (its own cache and listener) on the service's database."""
    svc = fx.make_service(db_url, tmp_path_factory.mktemp("other"))
    yield svc
    svc.close()


@pytest.fixture(scope="module")
def scene_id(service: Any) -> int:
    body = service.submit(service.scene("cache")).json()
    assert service.wait_job(body["job"]["id"])["status"] == "succeeded"
    return int(body["scene"]["id"])


def _geojson(svc: Any, scene_id: int, **params: Any) -> dict[str, Any]:
    resp = svc.client.get(f"/scenes/{scene_id}/map.geojson", params=params)
    assert resp.status_code == 200, resp.text
    return resp.json()


def _status_of(fc: dict[str, Any], element_id: int) -> str | None:
    for f in fc["features"]:
        if f["properties"]["db_id"] == element_id:
            return str(f["properties"]["review_status"])
    return None  # not exported: rejected


def _element_ids(svc: Any, scene_id: int) -> list[int]:
    return [e["id"] for e in svc.client.get(f"/scenes/{scene_id}/map").json()["elements"]]


def _insert_review(url: str, element_id: int, decision: str) -> None:
    """A review written by another client, straight into the database."""
    with psycopg.connect(url) as conn:
        conn.execute(
            "INSERT INTO reviews (element_id, decision, reviewer) VALUES (%s, %s, 'psql')",
            (element_id, decision),
        )


def _statements(svc: Any) -> list[str]:
    """Every SQL statement the instance's engine sends from now on."""
    engine = svc.client.app.state.sessions.kw["bind"]
    seen: list[str] = []
    event.listen(engine, "before_cursor_execute", lambda *a: seen.append(a[2]))
    return seen


def test_a_cache_hit_sends_no_query(service: Any, other: Any, scene_id: int) -> None:
    for svc in (service, other):
        assert svc.client.app.state.geojson_cache.live
        first = _geojson(svc, scene_id)
        seen = _statements(svc)
        hits = svc.client.app.state.geojson_cache.hits
        assert _geojson(svc, scene_id) == first
        assert svc.client.app.state.geojson_cache.hits == hits + 1
        assert seen == []


def _wait(pred: Any, what: str, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.005)


def _heard(svcs: tuple[Any, ...], change: Any) -> None:
    """Run `change` (a write by another client) and wait until every instance's listener has
    applied a notification since: a write by another process is seen once it is announced."""
    listeners = [svc.client.app.state.map_listener for svc in svcs]
    before = [li.notifications for li in listeners]
    change()
    for li, n in zip(listeners, before, strict=True):
        _wait(lambda li=li, n=n: li.notifications > n, "the change notification")


def test_a_review_through_the_api_shows_on_the_next_get_of_the_instance_that_wrote_it(
    service: Any, scene_id: int
) -> None:
    ids = _element_ids(service, scene_id)
    for i, decision in enumerate(["accept", "reject"] * 3):
        el = ids[i % len(ids)]
        _geojson(service, scene_id)  # cached
        r = service.client.post(
            f"/elements/{el}/review", json={"decision": decision}, headers=fx.REVIEW
        )
        assert r.status_code == 201, r.text
        # no waiting: the route dropped this process's entries before answering
        want = "accepted" if decision == "accept" else None
        assert _status_of(_geojson(service, scene_id), el) == want, (i, decision)


def test_reviews_through_the_api_and_in_the_db_show_on_both_instances_once_announced(
    service: Any, other: Any, scene_id: int
) -> None:
    ids = _element_ids(service, scene_id)
    decisions = ["reject", "accept", "reject", "accept"]
    for i, decision in enumerate(decisions * 2):
        for svc in (service, other):  # both caches hold the current body
            _geojson(svc, scene_id)
        el = ids[i % len(ids)]
        if i < len(decisions):

            def change(el: int = el, decision: str = decision) -> None:
                r = service.client.post(
                    f"/elements/{el}/review", json={"decision": decision}, headers=fx.REVIEW
                )
                assert r.status_code == 201, r.text
        else:

            def change(el: int = el, decision: str = decision) -> None:
                _insert_review(service.url, el, decision)

        _heard((service, other), change)
        want = "accepted" if decision == "accept" else None
        for svc in (service, other):
            assert _status_of(_geojson(svc, scene_id), el) == want, (i, decision)


def test_a_new_version_shows_on_the_next_get_of_the_other_instance(
    service: Any, other: Any, scene_id: int
) -> None:
    before = _geojson(other, scene_id, crs="local")
    _geojson(other, scene_id, crs="local", version=before["autolabel"]["version"])

    def relabel() -> None:
        r = service.client.post(f"/scenes/{scene_id}/relabel", headers=fx.SUBMIT)
        assert r.status_code == 202, r.text
        assert service.wait_job(r.json()["job"]["id"])["status"] == "succeeded"

    _heard((other,), relabel)
    after = _geojson(other, scene_id, crs="local")
    assert after["autolabel"]["version"] == before["autolabel"]["version"] + 1
    # the earlier version is still served, with its reviews
    again = _geojson(other, scene_id, crs="local", version=before["autolabel"]["version"])
    assert again == before


def test_an_origin_changed_in_the_db_shows_in_wgs84(
    service: Any, other: Any, scene_id: int
) -> None:
    lon0 = _geojson(other, scene_id)["autolabel"]["origin"]

    def move() -> None:
        with psycopg.connect(service.url) as conn:
            conn.execute(
                "UPDATE scenes SET origin_lon_deg = origin_lon_deg + 0.01 WHERE id = %s",
                (scene_id,),
            )

    _heard((other,), move)
    assert _geojson(other, scene_id)["autolabel"]["origin"] != lon0


def test_a_dropped_listener_reconnects_and_nothing_stale_is_served(
    service: Any, other: Any, scene_id: int
) -> None:
    listener = other.client.app.state.map_listener
    cache = other.client.app.state.geojson_cache
    connects = listener.connects
    ids = _element_ids(service, scene_id)
    _geojson(other, scene_id)
    with psycopg.connect(service.url, autocommit=True) as conn:
        killed = conn.execute(
            "SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
            "WHERE application_name = %s AND datname = current_database()",
            (APPLICATION_NAME,),
        ).fetchall()
    assert len(killed) == 2  # one per instance
    _insert_review(service.url, ids[0], "reject")  # possibly while nobody listens
    _wait(lambda: listener.connects > connects, "the listener to reconnect")
    assert cache.live
    assert _status_of(_geojson(other, scene_id), ids[0]) is None
    _heard((other,), lambda: _insert_review(service.url, ids[0], "accept"))  # on the new connection
    assert _status_of(_geojson(other, scene_id), ids[0]) == "accepted"


def test_the_listener_stops_even_when_a_cancellation_is_lost(db_url: str) -> None:
    """On Python 3.11 asyncio.wait_for can swallow a cancellation (the awaited call finishing
    at the same moment): an API process then hung at shutdown awaiting its listener. stop()
    flags the stop as well as cancelling, and the flag alone ends the loop."""

    async def main() -> tuple[bool, bool, bool]:
        flagged = MapChangeListener(db_url, GeojsonCache(max_entries=4), ping_s=0.2)
        task = flagged.start()
        assert await flagged.wait_listening(10.0)
        flagged._stopping = True  # the flag without a cancel: as if the cancel was lost
        await asyncio.wait({task}, timeout=5.0)
        ended_by_flag = task.done() and not task.cancelled()
        listener = MapChangeListener(db_url, GeojsonCache(max_entries=4))
        task = listener.start()
        with pytest.raises(RuntimeError, match="already started"):
            listener.start()
        assert await listener.wait_listening(10.0)
        stopped = await listener.stop(timeout_s=5.0)
        never_started = await MapChangeListener(db_url, GeojsonCache(max_entries=4)).stop()
        return ended_by_flag, stopped and task.done() and never_started, listener.cache.live

    ended_by_flag, stopped, live = asyncio.run(main())
    assert ended_by_flag and stopped and not live


def test_without_the_listener_every_hit_is_validated(
    db_url: str, service: Any, scene_id: int, tmp_path_factory: pytest.TempPathFactory
) -> None:
    svc = fx.make_service(db_url, tmp_path_factory.mktemp("nolisten"), geojson_listen=False)
    try:
        cache = svc.client.app.state.geojson_cache
        assert svc.client.app.state.map_listener is None and not cache.live
        assert svc.client.get("/healthz").json()["map_cache"] == "validated"
        el = _element_ids(svc, scene_id)[1]
        _geojson(svc, scene_id)
        seen = _statements(svc)
        hits = cache.hits
        _geojson(svc, scene_id)
        assert cache.hits == hits + 1 and len(seen) == 1  # the one validating query
        _insert_review(svc.url, el, "reject")
        assert _status_of(_geojson(svc, scene_id), el) is None
        _insert_review(svc.url, el, "accept")
        assert _status_of(_geojson(svc, scene_id), el) == "accepted"
    finally:
        svc.close()


# -- ETag / If-None-Match --------------------------------------------------------------------


def test_if_none_match_gets_304_until_the_map_changes(
    service: Any, other: Any, scene_id: int
) -> None:
    path = f"/scenes/{scene_id}/map.geojson"
    first = other.client.get(path)
    etag = first.headers["etag"]
    assert first.headers["cache-control"] == "no-cache"
    for header in (etag, f"W/{etag}", f'"nope", {etag}', "*"):
        r = other.client.get(path, headers={"If-None-Match": header})
        assert r.status_code == 304 and r.content == b"" and r.headers["etag"] == etag, header
    assert other.client.get(path, headers={"If-None-Match": '"nope"'}).status_code == 200
    # another crs is another body with its own tag
    local = other.client.get(path, params={"crs": "local"}, headers={"If-None-Match": etag})
    assert local.status_code == 200 and local.headers["etag"] != etag
    el = _element_ids(service, scene_id)[2]
    _heard((other,), lambda: _insert_review(service.url, el, "reject"))
    changed = other.client.get(path, headers={"If-None-Match": etag})
    assert changed.status_code == 200 and changed.headers["etag"] != etag
    assert _status_of(changed.json(), el) is None


def test_not_found_is_not_cached(service: Any) -> None:
    r = service.client.get("/scenes/999999/map.geojson")
    assert r.status_code == 404 and "scene 999999 not found" in r.json()["message"]


# -- settings -------------------------------------------------------------------------------


def test_an_empty_checkpoint_variable_means_unset(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("AUTOLABEL_CHECKPOINT", "")
    monkeypatch.setenv("AUTOLABEL_RERUN_GRPC_URL", " ")
    settings = Settings()
    assert settings.checkpoint is None and settings.rerun_grpc_url is None
    monkeypatch.setenv("AUTOLABEL_CHECKPOINT", "ckpt/model.pt")
    assert str(Settings().checkpoint) == "ckpt/model.pt"


def test_settings_round_trip_through_the_environment(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Any
) -> None:
    s = Settings(
        data_dir=tmp_path,
        tokens={"t": ["submit"]},
        allowed_roots=[tmp_path / "a"],
        cors_origins=["http://x:1"],
        api_db_pool_size=7,
        geojson_listen=False,
    )
    for name in list(Settings.model_fields):
        monkeypatch.delenv(f"AUTOLABEL_{name.upper()}", raising=False)
    for k, v in s.to_env().items():
        monkeypatch.setenv(k, v)
    assert Settings() == s


@pytest.mark.parametrize(
    ("query", "message"),
    [
        ({"crs": "utm"}, "crs must be 'wgs84' or 'local', got 'utm'"),
        ({"version": "two"}, "version must be an integer, got 'two'"),
        ({"min_score": "1.5"}, "min_score must be a number in [0, 1], got '1.5'"),
        ({"min_score": "nan"}, "min_score must be a number in [0, 1], got 'nan'"),
        ({"class": "tree"}, "unknown class 'tree'"),
        ({"bbox": "1,2,3"}, "bbox must be 'min_x,min_y,max_x,max_y'"),
    ],
)
def test_bad_query_parameters_are_422_naming_them(
    service: Any, scene_id: int, query: dict[str, str], message: str
) -> None:
    for _ in range(2):  # the second time too: nothing invalid was cached
        r = service.client.get(f"/scenes/{scene_id}/map.geojson", params=query)
        assert r.status_code == 422 and message in r.json()["message"], r.text


def test_the_query_parameters_are_documented(service: Any) -> None:
    op = service.client.get("/openapi.json").json()["paths"]["/scenes/{scene_id}/map.geojson"][
        "get"
    ]
    names = [p["name"] for p in op["parameters"]]
    assert names == ["scene_id", "version", "crs", "class", "min_score", "bbox"]
