"""Two database roles: the owner, which owns the schema and runs the migrations, and the app
role, which the API and the workers connect as. The app role owns nothing: migration 0004
grants it what the service does (read and write scenes, jobs and the queue; read and INSERT
label versions, elements and reviews) and nothing else, so neither a bug nor an injected
statement can TRUNCATE, ALTER or DROP the review history, or disable its append-only triggers
(docs/SERVICE.md, "Database roles").

The embedded server is set up here (its superuser creates both roles and the database, owned by
the owner). An external server is set up by its administrator: create `autolabel_app`, give
the migrations the owner's URL (AUTOLABEL_DATABASE_OWNER_URL) and the service the app role's.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import psycopg
from psycopg import sql

from server.db.urls import with_database

OWNER_ROLE = "autolabel_owner"
# The role migration 0004 grants to; a deployment's login role is it or a member of it.
APP_ROLE = "autolabel_app"


@dataclass(frozen=True)
class DatabaseUrls:
    """libpq URLs of one database: `owner` for migrations, `app` for the API and workers."""

    owner: str
    app: str


def as_role(url: str, role: str) -> str:
    """`url` logging in as `role` (the embedded server's unix socket trusts local roles)."""
    info = psycopg.conninfo.conninfo_to_dict(url)
    info["user"] = role
    info.pop("password", None)
    return psycopg.conninfo.make_conninfo(**{k: str(v) for k, v in info.items() if v is not None})


def ensure_roles(admin_url: str) -> None:
    """Create the owner and app login roles on the server of `admin_url` (a superuser's) when
    missing: no superuser, no CREATEDB, no CREATEROLE, no BYPASSRLS."""
    with psycopg.connect(admin_url, autocommit=True) as conn:
        for role in (OWNER_ROLE, APP_ROLE):
            if conn.execute("SELECT 1 FROM pg_roles WHERE rolname = %s", (role,)).fetchone():
                continue
            # another process may create it between the check and here
            with contextlib.suppress(psycopg.errors.DuplicateObject):
                conn.execute(
                    sql.SQL(
                        "CREATE ROLE {} LOGIN NOSUPERUSER NOCREATEDB NOCREATEROLE NOBYPASSRLS"
                    ).format(sql.Identifier(role))
                )


def prepare_database(admin_url: str, database: str) -> DatabaseUrls:
    """Both roles, and `database` owned by the owner role (created when missing), with its
    `public` schema the owner's and nobody else allowed to create in it. Returns its URLs."""
    ensure_roles(admin_url)
    with psycopg.connect(admin_url, autocommit=True) as conn:
        exists = conn.execute(
            "SELECT 1 FROM pg_database WHERE datname = %s", (database,)
        ).fetchone()
        db = sql.Identifier(database)
        if not exists:
            with contextlib.suppress(psycopg.errors.DuplicateDatabase):
                conn.execute(
                    sql.SQL("CREATE DATABASE {} OWNER {}").format(db, sql.Identifier(OWNER_ROLE))
                )
        conn.execute(
            sql.SQL("ALTER DATABASE {} OWNER TO {}").format(db, sql.Identifier(OWNER_ROLE))
        )
        conn.execute(sql.SQL("REVOKE ALL ON DATABASE {} FROM PUBLIC").format(db))
        conn.execute(
            sql.SQL("GRANT CONNECT, TEMPORARY ON DATABASE {} TO {}").format(
                db, sql.Identifier(APP_ROLE)
            )
        )
    with psycopg.connect(with_database(admin_url, database), autocommit=True) as conn:
        conn.execute(sql.SQL("ALTER SCHEMA public OWNER TO {}").format(sql.Identifier(OWNER_ROLE)))
        conn.execute("REVOKE CREATE ON SCHEMA public FROM PUBLIC")
        _hand_over(conn)
    url = with_database(admin_url, database)
    return DatabaseUrls(owner=as_role(url, OWNER_ROLE), app=as_role(url, APP_ROLE))


# What `public` holds that another role may own, and how to give it away.
_OWNED = (
    # tables first: their serial sequences follow them
    (
        "TABLE",
        "SELECT quote_ident(c.relname) FROM pg_class c JOIN pg_namespace n ON n.oid = c.relnamespace"
        " WHERE n.nspname = 'public' AND c.relkind IN ('r', 'p') AND c.relowner <> %s::regrole",
    ),
    (
        "SEQUENCE",
        "SELECT quote_ident(c.relname) FROM pg_class c JOIN pg_namespace n ON n.oid = c.relnamespace"
        " WHERE n.nspname = 'public' AND c.relkind = 'S' AND c.relowner <> %s::regrole",
    ),
    (
        "FUNCTION",
        "SELECT p.oid::regprocedure::text FROM pg_proc p JOIN pg_namespace n ON n.oid = p.pronamespace"
        " WHERE n.nspname = 'public' AND p.proowner <> %s::regrole",
    ),
    (
        "TYPE",
        "SELECT quote_ident(t.typname) FROM pg_type t JOIN pg_namespace n ON n.oid = t.typnamespace"
        " WHERE n.nspname = 'public' AND t.typowner <> %s::regrole AND (t.typtype IN ('e', 'd')"
        " OR (t.typtype = 'c' AND (SELECT c.relkind FROM pg_class c WHERE c.oid = t.typrelid) = 'c'))",
    ),
)


def _hand_over(conn: psycopg.Connection) -> None:
    """Make the owner role own everything in `public`: a database created before the roles
    existed (an older data dir) has its tables, functions and types owned by the superuser."""
    owner = sql.Identifier(OWNER_ROLE)
    for kind, query in _OWNED:
        for (name,) in conn.execute(query, (OWNER_ROLE,)).fetchall():
            conn.execute(
                sql.SQL("ALTER {} {} OWNER TO {}").format(sql.SQL(kind), sql.SQL(name), owner)
            )
