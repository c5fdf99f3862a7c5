"""Fixtures for the service tests (tests/server, tests/workers): ONE embedded PostgreSQL per test
session (or AUTOLABEL_TEST_DATABASE_URL), a fresh migrated database per test module, the API
through TestClient, in-process worker threads and subprocess workers, and small scene logs."""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import psycopg
import pytest
from fastapi.testclient import TestClient

from autolabel.elements import GeoOrigin, MapElement, Pose, VectorMap
from autolabel.io.mcap_writer import SceneLogWriter
from autolabel.scene import POINT_DTYPE, LidarSweep, SceneInfo
from server.app import create_app
from server.db.embedded import EmbeddedPostgres, ensure_database
from server.db.migrate import upgrade
from server.db.roles import prepare_database
from server.settings import Settings

REPO = Path(__file__).resolve().parents[2]
ORIGIN = GeoOrigin(49.0, 8.4, 115.0)
TOKENS = {
    "sub-token": ["submit"],
    "rev-token": ["review"],
    "adm-token": ["admin"],
    "read-token": [],
}
SUBMIT = {"Authorization": "Bearer sub-token"}
REVIEW = {"Authorization": "Bearer rev-token"}
ADMIN = {"Authorization": "Bearer adm-token"}

_PG: dict[str, Any] = {}


def _server_url() -> str:
    """One PostgreSQL for the whole pytest process, whichever conftest asks first."""
    if "url" not in _PG:
        external = os.environ.get("AUTOLABEL_TEST_DATABASE_URL")
        if external:
            _PG["url"] = external
        else:
            # Not under pytest's basetemp: concurrent pytest runs prune old basetemps.
            root = Path(tempfile.mkdtemp(prefix="autolabel-test-pg-"))
            root.chmod(0o755)  # the server runs as its own system user when we are root
            pg = EmbeddedPostgres(pgdata=root / "pg").start()
            _PG["root"] = root
            _PG["server"], _PG["url"] = pg, pg.url
    return _PG["url"]


def stop_server() -> None:
    pg = _PG.pop("server", None)
    if pg is not None:
        pg.stop()
        shutil.rmtree(_PG["root"], ignore_errors=True)
    _PG.clear()


@pytest.fixture(scope="session")
def pg_url() -> Iterator[str]:
    yield _server_url()


@pytest.fixture(scope="module")
def db_url(pg_url: str) -> str:
    """A fresh, migrated database for one test module: on the embedded server, owned and
    migrated by the owner role, and the app role's URL returned (the service's own setup, so
    every service test runs with the app role's grants)."""
    name = f"t_{uuid.uuid4().hex[:12]}"
    if "server" not in _PG:  # AUTOLABEL_TEST_DATABASE_URL: as given
        url = ensure_database(pg_url, name)
        upgrade(url)
        return url
    urls = prepare_database(_PG["server"].url, name)
    upgrade(urls.owner)
    _OWNERS[urls.app] = urls.owner
    return urls.app


_OWNERS: dict[str, str] = {}


def owner_url(url: str) -> str:
    """The owner role's URL of a `db_url` database (what an administrator connects as, e.g. to
    LOCK a table); `url` itself on an external test server."""
    return _OWNERS.get(url, url)


def straight_road_gt() -> VectorMap:
    """Two dividers, two curbs along map +x and one crossing (map-frame metres)."""
    xs = np.array([-40.0, 120.0])
    els = [
        MapElement(0, np.column_stack([xs, [1.75, 1.75]]), element_id="div-left"),
        MapElement(0, np.column_stack([xs, [-1.75, -1.75]]), element_id="div-right"),
        MapElement(2, np.column_stack([xs, [5.25, 5.25]]), element_id="curb-left"),
        MapElement(2, np.column_stack([xs, [-5.25, -5.25]]), element_id="curb-right"),
        MapElement(
            1, [[40.0, -5.25], [44.0, -5.25], [44.0, 5.25], [40.0, 5.25]], element_id="xing"
        ),
    ]
    return VectorMap(tuple(els), frame="map", origin=ORIGIN)


def element_name(element: dict[str, Any]) -> str:
    """Name a labeled element of `straight_road_gt` by class and side (the pipeline's own ids
    are positional): div-left, div-right, curb-left, curb-right, xing."""
    geom = element["geometry"]
    pts = np.asarray(geom["coordinates"][0] if geom["type"] == "Polygon" else geom["coordinates"])
    side = "left" if pts[:, 1].mean() > 0 else "right"
    return {"divider": f"div-{side}", "boundary": f"curb-{side}", "ped_crossing": "xing"}[
        element["class_name"]
    ]


def distance_to_gt_m(class_id: int, points_m: np.ndarray) -> float:
    """The largest distance from a labeled element's points to the nearest GT element of its
    class (map metres): how far the label strays from the truth."""
    import shapely

    gts = [
        shapely.MultiPoint(e.closed_points()).convex_hull if e.is_polygon else e.geometry()
        for e in straight_road_gt()
        if e.class_id == class_id
    ]
    pts = shapely.points(np.asarray(points_m)[:, :2])
    return float(
        max(
            min(shapely.distance(g.boundary if g.geom_type == "Polygon" else g, p) for g in gts)
            for p in pts
        )
    )


def write_scene(
    path: Path, *, seconds: float = 2.0, points: int = 500, with_gt: bool = True, seed: int = 0
) -> Path:
    """A small valid scene log: a straight drive at 10 m/s, 10 Hz sweeps, the GT map embedded."""
    rng = np.random.default_rng(seed)
    info = SceneInfo(name=path.stem, origin=ORIGIN, location="test")
    with SceneLogWriter(path, info=info, sensor_to_ego=Pose.from_xy_yaw(0, 0, 0, z=1.8)) as w:
        if with_gt:
            w.write_gt_map(straight_road_gt())
        for k in range(round(seconds * 10)):
            t = k * 100_000_000
            pts = np.zeros(points, POINT_DTYPE)
            pts["x"] = rng.uniform(-30, 30, points)
            pts["y"] = rng.uniform(-15, 15, points)
            pts["z"] = -1.8
            pts["intensity"] = rng.uniform(0, 50, points)
            w.write_sweep(Pose.from_xy_yaw(k, 0.0, 0.0, timestamp_ns=t), LidarSweep(t, pts))
    return path


def build_test_settings(data_dir: Path, **overrides: Any) -> Settings:
    base: dict[str, Any] = {
        "data_dir": data_dir,
        "tokens": TOKENS,
        "allowed_roots": [data_dir / "allowed"],
        "job_max_attempts": 3,
        "retry_wait_s": 0,
        "worker_heartbeat_s": 0.5,
        "stalled_after_s": 2.0,
        "recovery_every_s": 1.0,
        # the service tests check the pipeline's plumbing on GT-derived labels
        "oracle": True,
    }
    base.update(overrides)
    return Settings(**base)


class WorkerThread:
    """A worker inside the test process (its own event loop in a thread); `stop()` cancels it."""

    def __init__(self, settings: Settings, url: str, name: str) -> None:
        from workers.main import run_worker_async

        self.loop = asyncio.new_event_loop()
        self._task: asyncio.Task[None] | None = None
        started = threading.Event()

        def main() -> None:
            asyncio.set_event_loop(self.loop)
            self._task = self.loop.create_task(
                run_worker_async(settings, database_url=url, name=name)
            )
            started.set()
            self.loop.run_until_complete(self._task)
            self.loop.close()

        self.thread = threading.Thread(target=main, name=name, daemon=True)
        self.thread.start()
        started.wait(10)

    def stop(self) -> None:
        if self._task is not None and self.thread.is_alive():
            self.loop.call_soon_threadsafe(self._task.cancel)
        self.thread.join(20)


def worker_process(settings: Settings, url: str, name: str) -> subprocess.Popen[bytes]:
    """`autolabel worker` in a subprocess (what `serve` starts), settings through the env."""
    env = dict(os.environ)
    env.update(
        AUTOLABEL_DATABASE_URL=url,
        AUTOLABEL_DATA_DIR=str(settings.data_dir),
        AUTOLABEL_TOKENS=json.dumps(settings.tokens),
        AUTOLABEL_WORKER_HEARTBEAT_S=str(settings.worker_heartbeat_s),
        AUTOLABEL_STALLED_AFTER_S=str(settings.stalled_after_s),
        AUTOLABEL_RECOVERY_EVERY_S=str(settings.recovery_every_s),
        AUTOLABEL_SLOW_DOWN_S=str(settings.slow_down_s),
        AUTOLABEL_RETRY_WAIT_S=str(settings.retry_wait_s),
        AUTOLABEL_ORACLE=str(settings.oracle).lower(),
        PYTHONUNBUFFERED="1",
    )
    return subprocess.Popen(
        [sys.executable, "-m", "autolabel.cli", "worker", "--name", name],
        env=env,
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=open(settings.data_dir / f"{name}.log", "wb"),  # noqa: SIM115
    )


@dataclass
class Service:
    settings: Settings
    url: str
    client: TestClient
    workers: list[WorkerThread] = field(default_factory=list)

    @property
    def data_dir(self) -> Path:
        return self.settings.data_dir

    def start_worker(self, name: str | None = None) -> WorkerThread:
        w = WorkerThread(self.settings, self.url, name or f"thread-{len(self.workers)}")
        self.workers.append(w)
        return w

    def scene(self, name: str = "scene", **kw: Any) -> Path:
        d = self.data_dir / "logs"
        d.mkdir(parents=True, exist_ok=True)
        return write_scene(d / f"{name}-{uuid.uuid4().hex[:6]}.mcap", **kw)

    def submit(self, path: Path, *, headers: dict[str, str] | None = None, **data: str) -> Any:
        with open(path, "rb") as f:
            return self.client.post(
                "/scenes",
                files={"file": (path.name, f, "application/octet-stream")},
                data=data,
                headers=SUBMIT if headers is None else headers,
            )

    def wait_job(
        self,
        job_id: int,
        *,
        timeout_s: float = 180.0,
        until: tuple[str, ...] = ("succeeded", "failed", "cancelled"),
    ) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while True:
            job = self.client.get(f"/jobs/{job_id}").json()
            if job["status"] in until:
                return job
            if time.monotonic() > deadline:
                raise AssertionError(
                    f"job {job_id} still {job['status']} after {timeout_s} s: {job}"
                )
            time.sleep(0.1)

    def sql(self, query: str, *args: Any) -> list[tuple[Any, ...]]:
        with psycopg.connect(self.url) as conn:
            return conn.execute(query, args).fetchall()

    def close(self) -> None:
        for w in self.workers:
            w.stop()
        self.client.__exit__(None, None, None)


def make_service(url: str, data_dir: Path, **overrides: Any) -> Service:
    settings = build_test_settings(data_dir, **overrides)
    (data_dir / "allowed").mkdir(parents=True, exist_ok=True)
    client = TestClient(create_app(settings, database_url=url))
    client.__enter__()
    return Service(settings=settings, url=url, client=client)


@pytest.fixture(scope="module")
def service(db_url: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Service]:
    """The API on a fresh database with one in-process worker."""
    svc = make_service(db_url, tmp_path_factory.mktemp("svc"))
    svc.start_worker()
    yield svc
    svc.close()
