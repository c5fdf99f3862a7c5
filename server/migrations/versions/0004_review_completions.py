"""Review completions: a version's review marked complete, append-only, announced to the map cache.

Privileges the API role needs on it: SELECT, INSERT on review_completions and USAGE on its id
sequence (review_completions_id_seq); the workers only read it (SELECT).

Revision ID: 0004
Revises: 0003
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None

CHANNEL = "autolabel_map"  # migration 0003's channel: the GeoJSON shows the completion state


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
            "created_at", sa.DateTime(timezone=True), server_default=sa.text("now()"), nullable=False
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
        "CREATE TRIGGER review_completions_truncate_notify AFTER TRUNCATE ON review_completions "
        "FOR EACH STATEMENT EXECUTE FUNCTION autolabel_truncate_notify()"
    )


def downgrade() -> None:
    op.execute("DROP TRIGGER IF EXISTS review_completions_truncate_notify ON review_completions")
    op.execute("DROP TRIGGER IF EXISTS review_completions_notify ON review_completions")
    op.execute("DROP FUNCTION IF EXISTS autolabel_review_completions_notify()")
    op.execute("DROP TRIGGER IF EXISTS review_completions_append_only ON review_completions")
    op.drop_index(op.f("ix_review_completions_version_id"), table_name="review_completions")
    op.drop_index(op.f("ix_review_completions_scene_id"), table_name="review_completions")
    op.drop_table("review_completions")
