"""The service's database roles (issue 40 item 6), on the real embedded PostgreSQL: the app role
the service connects as can add review history but not TRUNCATE, UPDATE or DELETE it, nor
change the schema; the owner role migrates; TRUNCATE is refused to the owner too."""

from __future__ import annotations

import sys
import uuid
from pathlib import Path

import psycopg
import pytest

from server.db.embedded import database_url, ensure_database
from server.db.migrate import upgrade
from server.db.roles import APP_ROLE, OWNER_ROLE, prepare_database
from server.db.urls import with_database

fx = sys.modules["autolabel_service_fixtures"]
HISTORY = ("reviews", "elements", "label_versions")


@pytest.fixture(scope="module")
def element_id(service) -> int:  # type: ignore[no-untyped-def]
    body = service.submit(service.scene("roles")).json()
    assert service.wait_job(body["job"]["id"])["status"] == "succeeded"
    return int(service.client.get(f"/scenes/{body['scene']['id']}/map").json()["elements"][0]["id"])


def _fails(url: str, statement: str) -> str:
    with psycopg.connect(url) as conn, pytest.raises(psycopg.Error) as err:
        conn.execute(statement)
    return str(err.value)


def _owner_url(app_url: str) -> str:
    info = psycopg.conninfo.conninfo_to_dict(app_url)
    info["user"] = OWNER_ROLE
    return psycopg.conninfo.make_conninfo(**{k: str(v) for k, v in info.items() if v is not None})


def test_the_service_connects_as_the_app_role_which_owns_nothing(service) -> None:  # type: ignore[no-untyped-def]
    ((user, superuser, createrole),) = service.sql(
        "SELECT current_user, rolsuper, rolcreaterole FROM pg_roles WHERE rolname = current_user"
    )
    assert (user, superuser, createrole) == (APP_ROLE, False, False)
    owned = service.sql(
        "SELECT c.relname FROM pg_class c JOIN pg_namespace n ON n.oid = c.relnamespace "
        "WHERE n.nspname = 'public' AND pg_get_userbyid(c.relowner) <> %s",
        OWNER_ROLE,
    )
    assert owned == []  # every table, index and sequence is the owner's


def test_app_role_adds_history_but_cannot_truncate_update_or_delete_it(service, element_id) -> None:  # type: ignore[no-untyped-def]
    before = {t: service.sql(f"SELECT count(*) FROM {t}")[0][0] for t in HISTORY}
    for table in HISTORY:
        # no privilege at all (the owner's triggers refuse them too: the next test)
        assert "permission denied" in _fails(service.url, f"TRUNCATE {table} CASCADE")
        assert "permission denied" in _fails(service.url, f"DELETE FROM {table}")
        assert "permission denied" in _fails(service.url, f"UPDATE {table} SET id = id")
        # nor take the guards away: the triggers belong to the owner's tables
        assert "must be owner" in _fails(service.url, f"ALTER TABLE {table} DISABLE TRIGGER ALL")
        assert "must be owner" in _fails(service.url, f"DROP TABLE {table} CASCADE")
    assert "permission denied" in _fails(service.url, "CREATE TABLE scratch (x int)")
    assert "permission denied" in _fails(service.url, "TRUNCATE scenes CASCADE")
    assert {t: service.sql(f"SELECT count(*) FROM {t}")[0][0] for t in HISTORY} == before
    with psycopg.connect(service.url) as conn:  # what a review does
        conn.execute(
            "INSERT INTO reviews (element_id, decision, reviewer) VALUES (%s, 'accept', 'psql')",
            (element_id,),
        )
    assert service.sql("SELECT count(*) FROM reviews")[0][0] == before["reviews"] + 1


def test_owner_migrates_and_the_history_refuses_it_too(service) -> None:  # type: ignore[no-untyped-def]
    owner = _owner_url(service.url)
    upgrade(owner)  # at head: nothing to do, but as the owner it may
    upgrade(service.url)  # what `serve` runs after the owner migrated: a read of alembic_version
    assert service.sql("SELECT version_num FROM alembic_version") == [("0006",)]
    for table in HISTORY:
        assert "append-only: TRUNCATE refused" in _fails(owner, f"TRUNCATE {table} CASCADE")
        assert "append-only: DELETE refused" in _fails(owner, f"DELETE FROM {table}")
        assert "append-only: UPDATE refused" in _fails(owner, f"UPDATE {table} SET id = id")


def test_a_database_made_before_the_roles_is_handed_to_the_owner(pg_url) -> None:  # type: ignore[no-untyped-def]
    """An older data dir: tables made and migrated by the superuser, up to 0003."""
    pg = fx._PG.get("server")
    if pg is None:
        pytest.skip("needs the embedded server's superuser (AUTOLABEL_TEST_DATABASE_URL is set)")
    name = f"t_{uuid.uuid4().hex[:12]}"
    upgrade(ensure_database(pg_url, name), "0003")
    urls = prepare_database(pg.url, name)
    upgrade(urls.owner)
    with psycopg.connect(with_database(pg.url, name)) as conn:
        owners = conn.execute(
            "SELECT DISTINCT pg_get_userbyid(c.relowner) FROM pg_class c JOIN pg_namespace n "
            "ON n.oid = c.relnamespace WHERE n.nspname = 'public'"
        ).fetchall()
        functions = conn.execute(
            "SELECT DISTINCT pg_get_userbyid(p.proowner), p.proname FROM pg_proc p JOIN pg_namespace n "
            "ON n.oid = p.pronamespace WHERE n.nspname = 'public'"
        ).fetchall()
    assert owners == [(OWNER_ROLE,)]
    assert {owner for owner, _ in functions} == {OWNER_ROLE}, functions
    with psycopg.connect(urls.app) as conn:
        conn.execute("SELECT count(*) FROM reviews")
    assert "permission denied" in _fails(urls.app, "TRUNCATE reviews")


@pytest.mark.slow
def test_embedded_database_url_gives_the_app_role_after_migrating_as_owner(tmp_path: Path) -> None:
    """What `autolabel serve` uses: a fresh embedded server with both roles."""
    tmp_path.chmod(0o755)  # the server runs as its own system user when we are root
    with database_url(external_url=None, data_dir=tmp_path) as url:
        assert psycopg.conninfo.conninfo_to_dict(url)["user"] == APP_ROLE
        with psycopg.connect(url) as conn:
            assert conn.execute("SELECT version_num FROM alembic_version").fetchall() == [("0006",)]
            assert conn.execute(
                "SELECT rolsuper FROM pg_roles WHERE rolname = current_user"
            ).fetchone() == (False,)
        assert "permission denied" in _fails(url, "TRUNCATE reviews")
