"""Model versions: the `models` table, the model of each label version, fine-tune jobs.

jobs gets `kind` ("label" | "finetune") and `params`, and a fine-tune job has no scene.
At most one model is active (a partial unique index). The app role (migration 0004) gets
SELECT, INSERT, UPDATE on models (the workers insert a fine-tune's candidate and a configured
checkpoint's registration, the API updates on promotion) and USAGE on models_id_seq; its jobs
grant (SELECT, INSERT, UPDATE on the table) covers the new columns.

Revision ID: 0006
Revises: 0005
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op
from sqlalchemy import text
from sqlalchemy.dialects import postgresql

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None

APP_ROLE = "autolabel_app"  # server.db.roles.APP_ROLE (migrations stay importable on their own)


def upgrade() -> None:
    op.create_table(
        "models",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("parent_id", sa.Integer(), nullable=True),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("input_kind", sa.String(length=16), nullable=False),
        sa.Column("checkpoint_path", sa.Text(), nullable=False),
        sa.Column("checkpoint_sha256", sa.String(length=64), nullable=False),
        sa.Column("model_version", sa.String(length=256), nullable=False),
        sa.Column("calibrator_path", sa.Text(), nullable=True),
        sa.Column("calibrator_sha256", sa.String(length=64), nullable=True),
        sa.Column("scene_versions", postgresql.JSONB(astext_type=sa.Text()), nullable=False),
        sa.Column("sim_mix", postgresql.JSONB(astext_type=sa.Text()), nullable=False),
        sa.Column("train", postgresql.JSONB(astext_type=sa.Text()), nullable=False),
        sa.Column("figures", postgresql.JSONB(astext_type=sa.Text()), nullable=False),
        sa.Column("job_id", sa.Integer(), nullable=True),
        sa.Column("promoted_by", sa.String(length=128), nullable=True),
        sa.Column("promoted_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column(
            "created_at",
            sa.DateTime(timezone=True),
            server_default=sa.text("now()"),
            nullable=False,
        ),
        sa.ForeignKeyConstraint(["parent_id"], ["models.id"]),
        sa.ForeignKeyConstraint(["job_id"], ["jobs.id"]),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("checkpoint_sha256"),
        sa.UniqueConstraint("job_id"),
    )
    op.create_index(
        "ix_models_one_active",
        "models",
        ["status"],
        unique=True,
        postgresql_where=sa.text("status = 'active'"),
    )
    op.add_column("label_versions", sa.Column("model_id", sa.Integer(), nullable=True))
    op.create_foreign_key(
        "fk_label_versions_model_id", "label_versions", "models", ["model_id"], ["id"]
    )
    op.add_column(
        "jobs", sa.Column("kind", sa.String(length=16), server_default="label", nullable=False)
    )
    op.add_column(
        "jobs",
        sa.Column(
            "params",
            postgresql.JSONB(astext_type=sa.Text()),
            server_default=sa.text("'{}'::jsonb"),
            nullable=False,
        ),
    )
    op.alter_column("jobs", "scene_id", existing_type=sa.Integer(), nullable=True)
    # without the role (an external server's one-URL fallback) 0004 and 0005 warned already
    if (
        op.get_bind()
        .execute(text("SELECT 1 FROM pg_roles WHERE rolname = :r"), {"r": APP_ROLE})
        .first()
    ):
        op.execute(f"GRANT SELECT, INSERT, UPDATE ON models TO {APP_ROLE}")
        op.execute(f"GRANT USAGE, SELECT ON SEQUENCE models_id_seq TO {APP_ROLE}")


def downgrade() -> None:
    op.alter_column("jobs", "scene_id", existing_type=sa.Integer(), nullable=False)
    op.drop_column("jobs", "params")
    op.drop_column("jobs", "kind")
    op.drop_constraint("fk_label_versions_model_id", "label_versions", type_="foreignkey")
    op.drop_column("label_versions", "model_id")
    op.drop_index("ix_models_one_active", table_name="models")
    op.drop_table("models")
