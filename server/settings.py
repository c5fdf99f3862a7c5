"""The service's one settings class (pydantic-settings). Built at the edge (app factory, worker
main, CLI) and passed in; never created at import time (STYLE.md habit 1)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

SCOPES = ("submit", "review", "admin")


class Settings(BaseSettings):
    """Environment variables AUTOLABEL_<NAME> (AUTOLABEL_DATABASE_URL, AUTOLABEL_TOKENS as JSON...)."""

    model_config = SettingsConfigDict(env_prefix="AUTOLABEL_", extra="ignore")

    # None: the CLI starts an embedded PostgreSQL under data_dir/pg; set it to use any server.
    # The service connects with it: the app role's URL (server/db/roles.py).
    database_url: str | None = None
    # The owner role's URL, for the migrations only (`python -m server.db.migrate`); unset:
    # database_url migrates too (one role for both, docs/SERVICE.md). Never exported to the
    # service's own processes (to_env leaves it out).
    database_owner_url: str | None = Field(default=None, exclude=True)
    data_dir: Path = Path("autolabel-data")
    max_upload_bytes: int = Field(default=2 * 1024**3, gt=0)
    # Roots under which {"uri": path} submissions may point (resolved, symlinks followed).
    allowed_roots: list[Path] = Field(default_factory=list)
    # token -> scopes ("submit", "review", "admin"); admin implies every scope.
    tokens: dict[str, list[str]] = Field(default_factory=dict)
    read_requires_token: bool = False
    # Queue behaviour.
    job_max_attempts: int = Field(default=3, ge=1)
    retry_wait_s: float = Field(default=2.0, ge=0)
    worker_heartbeat_s: float = Field(default=5.0, gt=0)
    # A job whose worker has not heartbeated for this long is requeued by the recovery task.
    stalled_after_s: float = Field(default=20.0, gt=0)
    # A worker's statement waiting longer than this for a lock fails and the job is retried.
    db_lock_timeout_s: float = Field(default=30.0, gt=0)
    # Seconds between a worker's stalled-job sweeps (each live worker sweeps beside its jobs).
    recovery_every_s: float = Field(default=5.0, gt=0)
    # Finished queue rows are deleted once this old (hourly task, server/queue.py): a job per
    # periodic run and per labeling run otherwise stays for good. Labeling rows are kept longer
    # than maintenance rows: they say when and how often a job ran.
    queue_keep_label_hours: int = Field(default=24 * 14, ge=1)
    queue_keep_maintenance_hours: int = Field(default=1, ge=1)
    # Worker processes the service should have live (`serve` sets its --workers plus its
    # --finetune-workers): /healthz and /metrics say `degraded` while fewer heartbeat. 0: not
    # checked (external workers).
    expected_workers: int = Field(default=0, ge=0)
    # Labeling: a checkpoint for every log; None: the shipped model of each log's input setting
    # (autolabel/model/shipped.py, what `autolabel label` picks).
    checkpoint: Path | None = None
    # Oracle labels from the log's GT map instead of a model (tests, demos of the pipeline):
    # labels the model did not earn, so never the default.
    oracle: bool = False
    # Fine-tunes (POST /models, workers/finetune.py): a simulated sample cache or mix that each
    # fine-tune mixes in once per epoch beside the reviewed samples (None: reviewed samples
    # only), and the fixed evaluation caches every candidate is scored on.
    finetune_sim_data: Path | None = None
    finetune_eval_sets: list[Path] = Field(default_factory=list)
    # Fine-tune worker processes `autolabel serve` runs beside its `--workers` labeling ones
    # (`serve --finetune-workers`): fine-tunes have their own queue (server/queue.py), so with
    # one or more a fine-tune never holds a labeling worker. 0: serve's workers take both kinds
    # (a fine-tune then holds one of them while it runs).
    finetune_workers: int = Field(default=0, ge=0)
    # Which jobs this worker process takes: "label" (labeling), "finetune" (fine-tunes), or
    # "all" (both: `autolabel worker`'s default, so a scale-out machine runs every job kind).
    worker_role: Literal["all", "label", "finetune"] = "all"
    # API processes (`autolabel serve --api-workers`), each with its own pool and GeoJSON cache.
    api_workers: int = Field(default=1, ge=1)
    # Pooled database connections per API process (one per threadpool thread: anyio's 40).
    api_db_pool_size: int = Field(default=40, ge=1)
    # LISTEN for map changes so a cached map.geojson is served without a query. False behind
    # a transaction-pooling proxy (PgBouncer), where LISTEN does not work: every hit is then
    # validated with one query.
    geojson_listen: bool = True
    # Worker model placement (ignored for oracle labels): auto (GPU when present, else CPU),
    # cpu, cuda, cuda:N. Checked here without torch; autolabel.model.device resolves it.
    device: str = "auto"
    # Auto-accept (docs/CONFIDENCE.md): a fused element whose calibrated confidence reaches
    # its class's threshold for auto_accept_precision on the calibration drives is accepted by
    # the actor `auto` (a review entry like any other, reversible by a person). Needs a
    # checkpoint with a calibrator; oracle labels are never auto-accepted.
    auto_accept: bool = True
    # 0.98: what a mapping team can take unreviewed (measured on unseen drives by
    # bench/auto_accept.py, docs/CONFIDENCE.md)
    auto_accept_precision: float = Field(default=0.98, gt=0, le=1)
    # Keyframes per model call in a worker.
    batch_size: int = Field(default=8, ge=1)
    # `autolabel worker` processes per machine (each loads its own model, one job at a time).
    worker_processes: int = Field(default=1, ge=1)
    # This process's number among them (set by `autolabel worker` for its children; it spreads
    # auto/cuda processes over the machine's GPUs).
    worker_index: int = Field(default=0, ge=0)
    # Seconds a worker sleeps at each progress step. 0 in production; tests and demos raise it
    # to widen the window in which a job can be cancelled or its worker killed.
    slow_down_s: float = Field(default=0.0, ge=0)
    # Review in Rerun (docs/REVIEW.md). A gRPC hub (rerun+http://127.0.0.1:9876/proxy) that
    # workers stream each job's recording to while it runs; None: the .rrd file only.
    rerun_grpc_url: str | None = None
    # The web viewer GET /scenes/{id}/viewer redirects to (`autolabel serve` sets its own).
    rerun_viewer_url: str = "https://app.rerun.io/version/0.41.0/"
    # Origins allowed to read cross-origin (GET): the web viewers that fetch recording.rrd.
    cors_origins: list[str] = Field(
        default_factory=lambda: [
            "https://app.rerun.io",
            "http://127.0.0.1:9090",
            "http://localhost:9090",
        ]
    )

    @field_validator(
        "database_url",
        "database_owner_url",
        "checkpoint",
        "rerun_grpc_url",
        "finetune_sim_data",
        mode="before",
    )
    @classmethod
    def _empty_is_unset(cls, v: object) -> object:
        # AUTOLABEL_CHECKPOINT= (set but empty) means "none", not Path("") == Path(".").
        return None if isinstance(v, str) and not v.strip() else v

    @field_validator("device")
    @classmethod
    def _check_device(cls, v: str) -> str:
        from autolabel.device_spec import check_device_spec

        return check_device_spec(v)

    def to_env(self) -> dict[str, str]:
        """These settings as AUTOLABEL_* environment variables (for child processes that build
        their own `Settings()`); unset (None) fields are left out."""
        out = {}
        for name, value in self.model_dump(mode="json").items():
            if value is not None:
                out[f"AUTOLABEL_{name.upper()}"] = (
                    value if isinstance(value, str) else json.dumps(value)
                )
        return out

    @property
    def upload_dir(self) -> Path:
        return self.data_dir / "uploads"

    @property
    def artifact_dir(self) -> Path:
        return self.data_dir / "artifacts"

    @property
    def worker_state_path(self) -> Path:
        """`serve`'s record of its worker processes (autolabel/worker_pool.py), JSON
        {"workers": [{"name", "up", "pid", "create_time"}]}; /healthz reads who is down."""
        return self.data_dir / "workers.json"
