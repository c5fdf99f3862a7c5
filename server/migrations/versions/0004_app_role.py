"""The app role's privileges, and TRUNCATE refused on the append-only tables.

The service connects as `autolabel_app` (server/db/roles.py), which owns nothing: it gets what
the API and the workers do, table by table. Label versions, elements and reviews: SELECT and
INSERT only (their BEFORE UPDATE / DELETE triggers of 0002 stay as a second line for any role).
A BEFORE TRUNCATE trigger now refuses TRUNCATE on them too, whoever runs it (a statement trigger:
TRUNCATE fires no row triggers, which is how it wiped the history before). No TRUNCATE
privilege anywhere, no DDL (the owner role runs the migrations).

A new table needs its grant in its own migration. Where no `autolabel_app` role exists (an
external server whose administrator has not created it: the one-URL fallback, docs/SERVICE.md)
the grants are skipped with a warning; the triggers are installed regardless.

Revision ID: 0004
Revises: 0003
"""

from __future__ import annotations

import logging

from alembic import op
from sqlalchemy import text

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None

log = logging.getLogger(__name__)

APP_ROLE = "autolabel_app"  # server.db.roles.APP_ROLE (migrations stay importable on their own)
APPEND_ONLY = ("label_versions", "elements", "reviews")
READ_WRITE = ("scenes", "jobs")
QUEUE = (
    "procrastinate_jobs",
    "procrastinate_events",
    "procrastinate_periodic_defers",
    "procrastinate_workers",
)


def upgrade() -> None:
    for table in APPEND_ONLY:
        op.execute(
            f"CREATE TRIGGER {table}_no_truncate BEFORE TRUNCATE ON {table} "
            "FOR EACH STATEMENT EXECUTE FUNCTION autolabel_append_only()"
        )
    bind = op.get_bind()
    if (
        bind.execute(text("SELECT 1 FROM pg_roles WHERE rolname = :r"), {"r": APP_ROLE}).first()
        is None
    ):
        log.warning(
            "no role %s: its grants are skipped (the service runs as the migrating role)", APP_ROLE
        )
        return
    op.execute(f"GRANT USAGE ON SCHEMA public TO {APP_ROLE}")
    op.execute(f"GRANT SELECT ON alembic_version TO {APP_ROLE}")  # `upgrade` at start: a check
    op.execute(f"GRANT SELECT, INSERT ON {', '.join(APPEND_ONLY)} TO {APP_ROLE}")
    op.execute(f"GRANT SELECT, INSERT, UPDATE ON {', '.join(READ_WRITE)} TO {APP_ROLE}")
    op.execute(f"GRANT SELECT, INSERT, UPDATE, DELETE ON {', '.join(QUEUE)} TO {APP_ROLE}")
    op.execute(f"GRANT USAGE, SELECT ON ALL SEQUENCES IN SCHEMA public TO {APP_ROLE}")


def downgrade() -> None:
    if (
        op.get_bind()
        .execute(text("SELECT 1 FROM pg_roles WHERE rolname = :r"), {"r": APP_ROLE})
        .first()
    ):
        op.execute(f"REVOKE ALL ON ALL TABLES IN SCHEMA public FROM {APP_ROLE}")
        op.execute(f"REVOKE ALL ON ALL SEQUENCES IN SCHEMA public FROM {APP_ROLE}")
        op.execute(f"REVOKE USAGE ON SCHEMA public FROM {APP_ROLE}")
    for table in APPEND_ONLY:
        op.execute(f"DROP TRIGGER IF EXISTS {table}_no_truncate ON {table}")
