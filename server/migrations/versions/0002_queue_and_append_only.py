"""The Procrastinate queue schema (same database) and append-only guards on labels and reviews.

Revision ID: 0002
Revises: 0001
"""

from __future__ import annotations

from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None

# Versions, their elements and the review history are never rewritten (DESIGN.md "No label is
# lost"): the database refuses UPDATE and DELETE, whatever client writes to it.
APPEND_ONLY = ("label_versions", "elements", "reviews")


def upgrade() -> None:
    from procrastinate.schema import SchemaManager

    # The schema of the installed procrastinate (3.x); later procrastinate releases ship their
    # own SQL migrations, to be wrapped in a new revision here when the pin moves.
    raw = op.get_bind().connection.dbapi_connection
    assert raw is not None
    cur = raw.cursor()
    try:
        cur.execute(SchemaManager.get_schema())
    finally:
        cur.close()
    op.execute(
        """
        CREATE FUNCTION autolabel_append_only() RETURNS trigger AS $$
        BEGIN
            RAISE EXCEPTION 'table % is append-only: % refused', TG_TABLE_NAME, TG_OP
                USING ERRCODE = 'insufficient_privilege';
        END;
        $$ LANGUAGE plpgsql;
        """
    )
    for table in APPEND_ONLY:
        op.execute(
            f"CREATE TRIGGER {table}_append_only BEFORE UPDATE OR DELETE ON {table} "
            "FOR EACH ROW EXECUTE FUNCTION autolabel_append_only()"
        )


def downgrade() -> None:
    for table in APPEND_ONLY:
        op.execute(f"DROP TRIGGER IF EXISTS {table}_append_only ON {table}")
    op.execute("DROP FUNCTION IF EXISTS autolabel_append_only()")
    op.execute(
        "DROP TABLE IF EXISTS procrastinate_jobs, procrastinate_events, "
        "procrastinate_periodic_defers, procrastinate_workers CASCADE"
    )
