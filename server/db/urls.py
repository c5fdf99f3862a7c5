"""libpq URLs: one server, another database."""

from __future__ import annotations

import psycopg


def with_database(url: str, database: str) -> str:
    """The libpq URL `url` pointing at `database` (keeps host, socket dir and user)."""
    info = psycopg.conninfo.conninfo_to_dict(url)
    info["dbname"] = database
    return psycopg.conninfo.make_conninfo(**{k: str(v) for k, v in info.items() if v is not None})
