"""Run the Alembic migrations (server/migrations) against a database URL.

`python -m server.db.migrate` migrates AUTOLABEL_DATABASE_OWNER_URL (or, without it,
AUTOLABEL_DATABASE_URL): what an external deployment runs as the owner role before it starts
the service as the app role (docs/SERVICE.md, "Database roles")."""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config

from server.db.engine import sqlalchemy_url

MIGRATIONS_DIR = Path(__file__).resolve().parents[1] / "migrations"


def alembic_config(url: str) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    # ConfigParser interpolation: a literal % in the URL must be doubled.
    cfg.set_main_option("sqlalchemy.url", sqlalchemy_url(url).replace("%", "%%"))
    return cfg


def upgrade(url: str, revision: str = "head") -> None:
    """Bring the database at `url` to `revision` (idempotent; safe to call at every start)."""
    command.upgrade(alembic_config(url), revision)


def main() -> int:
    from server.settings import Settings

    settings = Settings()
    url = settings.database_owner_url or settings.database_url
    if not url:
        raise SystemExit("set AUTOLABEL_DATABASE_OWNER_URL (or AUTOLABEL_DATABASE_URL) to migrate")
    upgrade(url)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
