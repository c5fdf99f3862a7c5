"""Review completions: a version's review marked complete, append-only, announced to the map cache.

The app role (migration 0004) gets SELECT, INSERT on review_completions and USAGE on its id
sequence (review_completions_id_seq): the API appends completions, the workers read them. Like
the other append-only tables it refuses UPDATE, DELETE and TRUNCATE whoever runs them.

Revision ID: 0005
Revises: 0004
"""

from __future__ import annotations

import logging

import sqlalchemy as sa
from alembic import op
from sqlalchemy import text

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None

log = logging.getLogger(__name__)

CHANNEL = "autolabel_map"  # migration 0003's channel: the GeoJSON shows the completion state
APP_ROLE = "autolabel_app"  # server.db.roles.APP_ROLE (migrations stay importable on their own)


def app_role_exists() -> bool:
    """Migration 0004's check: without the role (an external server's one-URL fallback) the
    grants are skipped with a warning."""
    found = op.get_bind().execute(
        text("SELECT 1 FROM pg_roles WHERE rolname = :r"), {"r": APP_ROLE}
    )
    if found.first() is None:
        log.warning(
            "no role %s: its grants are skipped (the service runs as the migrating role)", APP_ROLE
        )
        return False
    return True


def upgrade() -> None:
    op.create_table(
        "review_completions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("scene_id", sa.Integer(), nullable=False),
        sa.Column("version_id", sa.Integer(), nullable=False),
        sa.Column("review_watermark", sa.Integer(), nullable=False),
        sa.Column("reviewer", sa.String(length=128), nullable=False),
        sa.Column("comment", sa.Text(), nullable=True),
        sa.Column(
            "created_at",
            sa.DateTime(timezone=True),
            server_default=sa.text("now()"),
            nullable=False,
        ),
        sa.ForeignKeyConstraint(["scene_id"], ["scenes.id"]),
        sa.ForeignKeyConstraint(["version_id"], ["label_versions.id"]),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index(
        op.f("ix_review_completions_scene_id"), "review_completions", ["scene_id"], unique=False
    )
    op.create_index(
        op.f("ix_review_completions_version_id"), "review_completions", ["version_id"], unique=False
    )
    # migration 0002's guard: the history is never rewritten
    op.execute(
        "CREATE TRIGGER review_completions_append_only BEFORE UPDATE OR DELETE ON "
        "review_completions FOR EACH ROW EXECUTE FUNCTION autolabel_append_only()"
    )
    op.execute(
        f"""
        CREATE FUNCTION autolabel_review_completions_notify() RETURNS trigger AS $$
        BEGIN
            PERFORM pg_notify('{CHANNEL}', s.id::text)
            FROM (SELECT DISTINCT scene_id FROM changed) AS s(id);
            RETURN NULL;
        END;
        $$ LANGUAGE plpgsql;
        """
    )
    op.execute(
        "CREATE TRIGGER review_completions_notify AFTER INSERT ON review_completions "
        "REFERENCING NEW TABLE AS changed FOR EACH STATEMENT "
        "EXECUTE FUNCTION autolabel_review_completions_notify()"
    )
    op.execute(
        "CREATE TRIGGER review_completions_no_truncate BEFORE TRUNCATE ON review_completions "
        "FOR EACH STATEMENT EXECUTE FUNCTION autolabel_append_only()"
    )
    op.execute(
        "CREATE TRIGGER review_completions_truncate_notify AFTER TRUNCATE ON review_completions "
        "FOR EACH STATEMENT EXECUTE FUNCTION autolabel_truncate_notify()"
    )
    if app_role_exists():
        op.execute(f"GRANT SELECT, INSERT ON review_completions TO {APP_ROLE}")
        op.execute(f"GRANT USAGE, SELECT ON SEQUENCE review_completions_id_seq TO {APP_ROLE}")


def downgrade() -> None:
    op.execute("DROP TRIGGER IF EXISTS review_completions_truncate_notify ON review_completions")
    op.execute("DROP TRIGGER IF EXISTS review_completions_no_truncate ON review_completions")
    op.execute("DROP TRIGGER IF EXISTS review_completions_notify ON review_completions")
    op.execute("DROP FUNCTION IF EXISTS autolabel_review_completions_notify()")
    op.execute("DROP TRIGGER IF EXISTS review_completions_append_only ON review_completions")
    op.drop_index(op.f("ix_review_completions_version_id"), table_name="review_completions")
    op.drop_index(op.f("ix_review_completions_scene_id"), table_name="review_completions")
    op.drop_table("review_completions")
