"""GET /healthz and GET /metrics (Prometheus text format)."""

from __future__ import annotations

import json
import os

from fastapi import APIRouter, Request
from fastapi.responses import PlainTextResponse
from sqlalchemy import func, select, text
from sqlalchemy.orm import Session

from server.db.models import Job, JobStatus
from server.deps import SessionDep
from server.settings import Settings

router = APIRouter(tags=["health"])


def live_workers(session: Session, settings: Settings) -> int:
    """Queue workers whose heartbeat is younger than STALLED_AFTER_S (the age at which their
    jobs are handed back): a killed worker's row stays until a new worker prunes it."""
    return int(
        session.scalar(
            text(
                "SELECT count(*) FROM procrastinate_workers"
                " WHERE last_heartbeat > now() - make_interval(secs => :s)"
            ),
            {"s": settings.stalled_after_s},
        )
        or 0
    )


def workers_down(settings: Settings) -> list[str]:
    """Workers `serve` has recorded as down (exited, restart pending): known at once, while
    their heartbeat rows still look live. Empty without `serve`'s record."""
    try:
        state = json.loads(settings.worker_state_path.read_text())["workers"]
        return [str(w["name"]) for w in state if not w.get("up")]
    except (OSError, ValueError, KeyError, TypeError):
        return []


def degraded(settings: Settings, live: int, down: list[str]) -> bool:
    return bool(down) or live < settings.expected_workers


@router.get("/healthz")
def healthz(request: Request, session: SessionDep) -> dict[str, str]:
    """`status`: ok, or degraded while a worker is down (`workers_down`: serve restarts it, its
    job is handed back) or fewer heartbeat than the service runs (`serve --workers N`); the API
    still answers (200). `pid`: which API process answered (`serve --api-workers N` runs several);
    `map_cache`: live (hits need no query) or validated (the change listener is down or
    disabled)."""
    session.execute(text("SELECT 1"))
    settings: Settings = request.app.state.settings
    workers, down = live_workers(session, settings), workers_down(settings)
    live = request.app.state.geojson_cache.live
    out = {
        "status": "degraded" if degraded(settings, workers, down) else "ok",
        "database": "ok",
        "workers": f"{workers}/{settings.expected_workers}",
        "pid": str(os.getpid()),
        "map_cache": "live" if live else "validated",
    }
    if down:
        out["workers_down"] = ",".join(down)
    return out


@router.get("/metrics", response_class=PlainTextResponse)
def metrics(request: Request, session: SessionDep) -> str:
    settings: Settings = request.app.state.settings
    workers, down = live_workers(session, settings), workers_down(settings)
    counts = dict(session.execute(select(Job.status, func.count()).group_by(Job.status)).all())
    lines = [
        "# HELP autolabel_workers_live Queue workers heartbeating within STALLED_AFTER_S.",
        "# TYPE autolabel_workers_live gauge",
        f"autolabel_workers_live {workers}",
        "# HELP autolabel_workers_expected Worker processes the service runs (serve --workers).",
        "# TYPE autolabel_workers_expected gauge",
        f"autolabel_workers_expected {settings.expected_workers}",
        "# HELP autolabel_workers_down Worker processes serve has seen exit (restart pending).",
        "# TYPE autolabel_workers_down gauge",
        f"autolabel_workers_down {len(down)}",
        "# HELP autolabel_degraded 1 while a worker is down or fewer are live than expected.",
        "# TYPE autolabel_degraded gauge",
        f"autolabel_degraded {int(degraded(settings, workers, down))}",
        "# HELP autolabel_jobs Jobs by status.",
        "# TYPE autolabel_jobs gauge",
    ]
    lines += [f'autolabel_jobs{{status="{s.value}"}} {counts.get(s.value, 0)}' for s in JobStatus]
    duration = func.extract("epoch", Job.finished_at - Job.started_at)
    rows = session.execute(
        select(Job.status, func.count(), func.coalesce(func.sum(duration), 0.0))
        .where(Job.finished_at.is_not(None), Job.started_at.is_not(None))
        .group_by(Job.status)
    ).all()
    lines += [
        "# HELP autolabel_job_duration_seconds Run time of finished jobs (start to finish).",
        "# TYPE autolabel_job_duration_seconds summary",
    ]
    for status, count, total in rows:
        lines.append(f'autolabel_job_duration_seconds_sum{{status="{status}"}} {float(total):.6f}')
        lines.append(f'autolabel_job_duration_seconds_count{{status="{status}"}} {count}')
    return "\n".join(lines) + "\n"
