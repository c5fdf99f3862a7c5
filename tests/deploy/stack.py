"""`make deploy-test`: the compose deployment built and run on this machine's Docker engine.

Builds the base image if it is missing (docker/base-image.sh), the build inputs
(docker/build-inputs.sh), the database image (docker/Dockerfile.db) and, with docker-compose,
the API, worker and Rerun images; brings the stack up service by service, waiting for each
healthcheck, then over HTTP on 127.0.0.1:
  1. labels 3 simulated scenes with 2 workers and the image's shipped model (the default): one
     version each, by the model with its calibrator, its `auto` accepts recorded as reviews,
     GeoJSON and recording served;
  2. kills a worker container mid-job (`docker kill`): the job finishes once, on another;
  3. `docker stop`s the API and the workers mid-job: each exits by itself within its stop grace
     period, the running jobs finish, the queued ones wait; `up` again labels them;
  4. scales the workers 1 -> 3 without restarting the API or the database;
  5. stops and starts the database mid-job: the job is retried and labeled once;
  6. the API image has no torch, every container runs as a non-root user, no secret is in
     `docker inspect` or an image's history, no build input is in a final image.
Every step labels with the shipped model (AUTOLABEL_ORACLE=false, the product default); steps
2-5 with slowed-down workers, so a job is caught mid-way and still finishes inside the stop
grace period. Across steps 2, 3 and 5 no job may be lost or labeled twice. Whatever happens, it removes what
it created (containers, volumes, networks, the secrets and scenes; the images stay as cache).
`--throughput N` also times N scenes through 1 and 2 workers (the model) and `autolabel label`
(the same model) on the host.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[2]
DOCKER = REPO / "docker"
COMPOSE_FILE = DOCKER / "compose.yaml"
BASE_TAG = "autolabel-base:bookworm"
DB_TAG = "autolabel-db:15-3"
# workers sleep this long at each progress step in the fault steps: a model job then runs long
# enough (9-11 s here) to be caught mid-way, and short enough to finish inside the stop grace
# period (30 s)
SLOW_DOWN_S = 1.5
ORACLE_VERSION = "oracle"  # autolabel.pipeline's model_version of oracle labels
T0 = time.monotonic()


class StackError(RuntimeError):
    """A step's check failed (the message says which and what was seen)."""


def say(msg: str) -> None:
    print(f"[{time.monotonic() - T0:7.1f} s] {msg}", flush=True)


def run(
    cmd: Sequence[str],
    *,
    env: dict[str, str] | None = None,
    check: bool = True,
    capture: bool = False,
    timeout: float | None = None,
) -> subprocess.CompletedProcess[str]:
    r = subprocess.run(
        list(cmd),
        env=env,
        text=True,
        capture_output=capture,
        timeout=timeout,
        cwd=REPO,
    )
    if check and r.returncode != 0:
        tail = (r.stderr or "")[-3000:] if capture else ""
        raise StackError(f"{' '.join(cmd[:6])} ... exited {r.returncode}\n{tail}")
    return r


def out(cmd: Sequence[str], **kw: object) -> str:
    return run(cmd, capture=True, **kw).stdout.strip()  # type: ignore[arg-type]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def compose_command() -> list[str]:
    """docker-compose (1.29, Debian's) where installed, else the v2 plugin."""
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    if run(["docker", "compose", "version"], check=False, capture=True).returncode == 0:
        return ["docker", "compose"]
    raise StackError("neither docker-compose nor `docker compose` is installed")


# --- images --------------------------------------------------------------------------------


def build_images(env: dict[str, str], compose: Compose) -> None:
    nice = ["nice", "-n", "10"]
    run([*nice, "sh", str(DOCKER / "base-image.sh")], env=env)
    index = out([*nice, "sh", str(DOCKER / "build-inputs.sh")], env=env).splitlines()
    env["PIP_INDEX_URL"] = index[-1] if index else ""
    say(f"build inputs ready (pip index: {env['PIP_INDEX_URL'] or 'PyPI'})")
    legacy = dict(env, DOCKER_BUILDKIT="0")  # one builder and one layer cache with compose 1.29
    started = time.monotonic()
    run(
        [
            *nice,
            "docker",
            "build",
            "-q",
            "-f",
            "docker/Dockerfile.db",
            "--build-arg",
            f"BASE_IMAGE={BASE_TAG}",
            "-t",
            DB_TAG,
            ".",
        ],
        env=legacy,
    )
    say(f"database image {DB_TAG} built ({time.monotonic() - started:.0f} s)")
    started = time.monotonic()
    compose.run("build", "api", "worker", "rerun", env=legacy)
    say(f"API, worker and Rerun images built ({time.monotonic() - started:.0f} s)")


# --- the stack -----------------------------------------------------------------------------


@dataclass
class Compose:
    project: str
    files: list[Path]
    env: dict[str, str]
    cmd: list[str] = field(default_factory=compose_command)

    def argv(self, *args: str) -> list[str]:
        argv = [*self.cmd, "-p", self.project]
        for f in self.files:
            argv += ["-f", str(f)]
        return [*argv, *args]

    def run(self, *args: str, env: dict[str, str] | None = None, **kw: object) -> str:
        r = run(self.argv(*args), env=env or self.env, **kw)  # type: ignore[arg-type]
        return (r.stdout or "").strip()

    def ids(self, service: str) -> list[str]:
        return self.run("ps", "-q", service, capture=True).split()


def inspect(cid: str) -> dict:  # type: ignore[type-arg]
    return json.loads(out(["docker", "inspect", cid]))[0]  # type: ignore[no-any-return]


def logs_tail(cid: str, n: int = 30) -> str:
    r = run(["docker", "logs", "--tail", str(n), cid], check=False, capture=True)
    return (r.stdout + r.stderr).strip()


class Stack:
    def __init__(self, compose: Compose, api_url: str, token: str, password: str) -> None:
        self.compose = compose
        self.http = httpx.Client(base_url=api_url, timeout=60.0)
        self.auth = {"Authorization": f"Bearer {token}"}
        self.password = password

    def up(self, services: Sequence[str], *, workers: int | None = None) -> None:
        args = ["up", "-d", "--no-deps"]
        if workers is not None:
            args += ["--scale", f"worker={workers}"]
        self.compose.run(*args, *services)

    def wait_healthy(self, services: Sequence[str], *, timeout_s: float = 240) -> None:
        """Every container of `services` healthy; an unhealthy, exited or restarting one, or the
        timeout, fails with that container's last log lines."""
        deadline = time.monotonic() + timeout_s
        while True:
            waiting = []
            for svc in services:
                ids = self.compose.ids(svc)
                if not ids:
                    waiting.append((svc, "", "no container"))
                for cid in ids:
                    st = inspect(cid)["State"]
                    health = (st.get("Health") or {}).get("Status", "none")
                    if health == "healthy" and st["Running"]:
                        continue
                    bad = health == "unhealthy" or not st["Running"] or st.get("Restarting")
                    if bad or time.monotonic() > deadline:
                        why = "unhealthy" if health == "unhealthy" else st["Status"]
                        raise StackError(
                            f"{svc} container {cid[:12]} never became healthy ({why}, exit code "
                            f"{st.get('ExitCode')}); its last log lines:\n{logs_tail(cid)}"
                        )
                    waiting.append((svc, cid, health))
            if not waiting:
                return
            time.sleep(1.0)

    def sql(self, query: str) -> list[list[str]]:
        (db,) = self.compose.ids("db")
        text = out(
            [
                "docker",
                "exec",
                db,
                "psql",
                "-U",
                "autolabel",
                "-d",
                "autolabel",
                "-At",
                "-F",
                "\t",
                "-c",
                query,
            ]
        )
        return [line.split("\t") for line in text.splitlines() if line]

    # HTTP

    def submit(self, path: Path) -> tuple[int, int]:
        with path.open("rb") as f:
            r = self.http.post(
                "/scenes",
                files={"file": (path.name, f, "application/octet-stream")},
                data={"name": path.stem},
                headers=self.auth,
            )
        if r.status_code != 202:
            raise StackError(f"POST /scenes {path.name}: {r.status_code} {r.text[:500]}")
        body = r.json()
        return int(body["scene"]["id"]), int(body["job"]["id"])

    def job(self, job_id: int) -> dict:  # type: ignore[type-arg]
        r = self.http.get(f"/jobs/{job_id}")
        r.raise_for_status()
        return r.json()  # type: ignore[no-any-return]

    def wait_jobs(
        self,
        job_ids: Sequence[int],
        *,
        until: Sequence[str] = ("succeeded", "failed", "cancelled"),
        timeout_s: float = 240,
    ) -> list[dict]:  # type: ignore[type-arg]
        deadline = time.monotonic() + timeout_s
        while True:
            jobs = [self.job(j) for j in job_ids]
            if all(j["status"] in until for j in jobs):
                return jobs
            if time.monotonic() > deadline:
                raise StackError(
                    f"jobs not {'/'.join(until)} in {timeout_s:.0f} s: "
                    + ", ".join(f"{j['id']}={j['status']}" for j in jobs)
                )
            time.sleep(0.5)

    def wait_running(self, job_id: int, *, min_progress: float = 0.0) -> dict:  # type: ignore[type-arg]
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            j = self.job(job_id)
            if j["status"] == "running" and j["progress"] >= min_progress:
                return j
            if j["status"] in ("succeeded", "failed", "cancelled"):
                raise StackError(f"job {job_id} ended ({j['status']}) before it was caught running")
            time.sleep(0.2)
        raise StackError(f"job {job_id} never ran")

    def check_labeled(self, scene_id: int, job_id: int) -> int:
        """One version for the scene, made by this job; its GeoJSON and recording served.
        Returns the feature count."""
        versions = self.http.get(f"/scenes/{scene_id}/versions").json()["versions"]
        if [v["job_id"] for v in versions] != [job_id]:
            raise StackError(
                f"scene {scene_id}: versions {[(v['number'], v['job_id']) for v in versions]}, want one by job {job_id}"
            )
        gj = self.http.get(f"/scenes/{scene_id}/map.geojson")
        if gj.status_code != 200:
            raise StackError(f"scene {scene_id} map.geojson: {gj.status_code} {gj.text[:300]}")
        doc = gj.json()
        feats = doc.get("features", [])
        if doc.get("type") != "FeatureCollection" or not feats:
            raise StackError(f"scene {scene_id}: map.geojson has no features: {str(doc)[:300]}")
        for feat in feats:
            geom = feat["geometry"]
            if geom["type"] not in ("LineString", "Polygon", "MultiLineString", "MultiPolygon"):
                raise StackError(f"scene {scene_id}: unexpected geometry {geom['type']}")
            flat = json.dumps(geom["coordinates"])
            nums = [
                float(x) for x in flat.replace("[", " ").replace("]", " ").replace(",", " ").split()
            ]
            lons, lats = nums[0::2], nums[1::2]
            if not (all(-180 <= x <= 180 for x in lons) and all(-90 <= y <= 90 for y in lats)):
                raise StackError(f"scene {scene_id}: coordinates outside WGS84")
        rec = self.http.get(f"/scenes/{scene_id}/recording.rrd")
        if rec.status_code != 200 or rec.content[:4] != b"RRF2" or len(rec.content) < 10_000:
            raise StackError(
                f"scene {scene_id} recording.rrd: {rec.status_code}, {len(rec.content)} bytes, "
                f"magic {rec.content[:4]!r}"
            )
        return len(feats)

    def container_of(self, worker_name: str) -> str:
        host = worker_name.split(":", 1)[0]
        for cid in self.compose.ids("worker"):
            if inspect(cid)["Config"]["Hostname"] == host:
                return cid
        raise StackError(f"no worker container has host name {host} (job worker {worker_name})")


# --- steps ---------------------------------------------------------------------------------


def ledger_check(stack: Stack, job_ids: Sequence[int], step: str) -> None:
    """Every job succeeded with exactly one version; no scene of them has two."""
    jobs = stack.wait_jobs(job_ids)
    lost = [j["id"] for j in jobs if j["status"] != "succeeded"]
    ids = ",".join(str(j) for j in job_ids)
    rows = stack.sql(
        f"SELECT count(*), count(DISTINCT job_id), count(DISTINCT scene_id) FROM label_versions WHERE job_id IN ({ids})"
    )
    n, distinct_jobs, distinct_scenes = (int(x) for x in rows[0])
    if lost or not n == distinct_jobs == distinct_scenes == len(job_ids):
        raise StackError(
            f"{step}: jobs not succeeded {lost}; {n} versions for {len(job_ids)} jobs "
            f"({distinct_jobs} jobs, {distinct_scenes} scenes)"
        )


def step_label(stack: Stack, scenes: list[Path]) -> list[int]:
    subs = [stack.submit(p) for p in scenes]
    jobs = stack.wait_jobs([j for _, j in subs])
    failed = [j for j in jobs if j["status"] != "succeeded"]
    if failed:
        raise StackError(
            f"step 1: jobs failed: {[(j['id'], j['status'], j['error']) for j in failed]}"
        )
    counts = [stack.check_labeled(s, j) for s, j in subs]
    workers = sorted({j["worker"] for j in jobs})
    models, auto = check_model_labels(stack, [j for _, j in subs])
    say(
        f"step 1 ok: {len(subs)} scenes labeled by model {models}, features {counts}, "
        f"`auto` accepts {auto}, recordings served; workers {workers}"
    )
    return [j for _, j in subs]


def check_model_labels(stack: Stack, job_ids: Sequence[int]) -> tuple[list[str], list[int]]:
    """The jobs' versions came from a model (not oracle labels) with a calibrator, and each
    version's auto-accepted elements have exactly one `auto` accept review each, some at all
    (the shipped calibrator's thresholds accept boundaries on these drives). Returns the model
    versions and the `auto` review counts."""
    ids = ",".join(map(str, job_ids))
    rows = stack.sql(
        "SELECT v.job_id, v.model_version, v.summary->'confidence'->>'calibrated', "
        "v.summary->'auto_accept'->>'accepted', "
        "(SELECT count(*) FROM reviews r JOIN elements e ON e.id = r.element_id "
        " WHERE e.version_id = v.id AND r.reviewer = 'auto' AND r.decision = 'accept') "
        f"FROM label_versions v WHERE v.job_id IN ({ids}) ORDER BY v.job_id"
    )
    bad = [
        r
        for r in rows
        if r[1] == ORACLE_VERSION or r[2] != "true" or not r[3] or int(r[3]) != int(r[4])
    ]
    auto = [int(r[4]) for r in rows]
    if len(rows) != len(job_ids) or bad or not sum(auto):
        raise StackError(
            "step 1: want model labels with a calibrator and one `auto` review per auto-accepted "
            f"element (some at all); (job, model, calibrated, accepted, auto reviews): {rows}"
        )
    return sorted({r[1] for r in rows}), auto


def step_kill_worker(stack: Stack, scene: Path) -> int:
    if len(stack.compose.ids("worker")) < 2:
        raise StackError("step 2 needs two workers")
    scene_id, job_id = stack.submit(scene)
    j = stack.wait_running(job_id, min_progress=0.05)
    victim = stack.container_of(j["worker"])
    run(["docker", "kill", victim], capture=True)
    say(f"step 2: killed worker {victim[:12]} running job {job_id} (progress {j['progress']:.2f})")
    (done,) = stack.wait_jobs([job_id], timeout_s=180)
    if done["status"] != "succeeded" or done["attempts"] < 2 or done["worker"] == j["worker"]:
        raise StackError(f"step 2: job {job_id} after the kill: {done}")
    stack.check_labeled(scene_id, job_id)
    say(
        f"step 2 ok: job {job_id} finished on {done['worker']} (attempt {done['attempts']}), one version"
    )
    run(["docker", "rm", "-f", victim], capture=True)
    return job_id


def step_stop_and_resume(stack: Stack, scenes: list[Path], workers: int) -> list[int]:
    subs = [stack.submit(p) for p in scenes]
    job_ids = [j for _, j in subs]
    # wait until every worker holds a job (the rest wait in the queue)
    deadline = time.monotonic() + 120
    while sum(stack.job(j)["status"] == "running" for j in job_ids) < workers:
        if time.monotonic() > deadline:
            raise StackError("step 3: the workers never all ran a job")
        time.sleep(0.2)
    grace = {"api": 20.0, "worker": 30.0}
    targets = [(svc, cid) for svc in ("api", "worker") for cid in stack.compose.ids(svc)]
    took: dict[str, float] = {}

    def stop(cid: str, seconds: float) -> None:
        t = time.monotonic()
        run(["docker", "stop", "-t", str(int(seconds)), cid], capture=True, timeout=seconds + 30)
        took[cid] = time.monotonic() - t

    threads = [threading.Thread(target=stop, args=(cid, grace[svc])) for svc, cid in targets]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for svc, cid in targets:
        st = inspect(cid)["State"]
        # 137 = SIGKILLed when the grace period ran out
        if st["ExitCode"] == 137 or took[cid] >= grace[svc]:
            raise StackError(
                f"step 3: {svc} {cid[:12]} did not stop by itself: exit {st['ExitCode']} after {took[cid]:.1f} s (grace {grace[svc]:.0f} s)"
            )
    states = {
        r[0]: r[1]
        for r in stack.sql(
            f"SELECT id, status FROM jobs WHERE id IN ({','.join(map(str, job_ids))})"
        )
    }
    say(
        "step 3: stopped "
        + ", ".join(
            f"{svc} in {took[c]:.1f} s (exit {inspect(c)['State']['ExitCode']})"
            for svc, c in targets
        )
        + f"; jobs {states}"
    )
    if any(s not in ("succeeded", "queued") for s in states.values()):
        raise StackError(f"step 3: after the stop a job is neither finished nor queued: {states}")
    stack.up(["api"])
    stack.wait_healthy(["api"])
    stack.up(["worker"], workers=workers)
    ledger_check(stack, job_ids, "step 3")
    jobs = [stack.job(j) for j in job_ids]
    if any(j["attempts"] != 1 for j in jobs):
        raise StackError(
            f"step 3: a job was interrupted, not finished: {[(j['id'], j['attempts']) for j in jobs]}"
        )
    for s, j in subs:
        stack.check_labeled(s, j)
    say(
        f"step 3 ok: {len(job_ids)} jobs each labeled once after `up` ({sum(v == 'queued' for v in states.values())} had waited in the queue)"
    )
    stack.wait_healthy(["worker"])
    return job_ids


def step_scale(stack: Stack, scenes: list[Path]) -> list[int]:
    keep = {
        svc: (cid, inspect(cid)["State"]["StartedAt"])
        for svc in ("db", "api")
        for cid in stack.compose.ids(svc)
    }
    before = len(stack.compose.ids("worker"))
    stack.up(["worker"], workers=3)
    stack.wait_healthy(["worker"])
    ids = stack.compose.ids("worker")
    subs = [stack.submit(p) for p in scenes]
    jobs = stack.wait_jobs([j for _, j in subs])
    by = {j["worker"] for j in jobs if j["status"] == "succeeded"}
    for svc, (cid, started) in keep.items():
        now = stack.compose.ids(svc)
        if now != [cid] or inspect(cid)["State"]["StartedAt"] != started:
            raise StackError(f"step 4: scaling restarted {svc}")
    live = stack.sql(
        "SELECT count(*) FROM procrastinate_workers WHERE last_heartbeat > now() - interval '30 seconds'"
    )
    if len(ids) != 3 or len(by) != 3 or len(jobs) != len(by):
        raise StackError(f"step 4: {len(ids)} worker containers, jobs ran on {sorted(by)}")
    say(
        f"step 4 ok: workers {before} -> {len(ids)} (live registrations {live[0][0]}); 3 jobs on 3 workers; API and database not restarted"
    )
    return [j for _, j in subs]


def step_db_restart(stack: Stack, scene: Path) -> int:
    (db,) = stack.compose.ids("db")
    api_started = {c: inspect(c)["State"]["StartedAt"] for c in stack.compose.ids("api")}
    scene_id, job_id = stack.submit(scene)
    stack.wait_running(job_id, min_progress=0.05)
    # down for a few progress steps (a restart alone can be quicker than the job's next write)
    t = time.monotonic()
    run(["docker", "stop", "-t", "30", db], capture=True)
    time.sleep(3 * SLOW_DOWN_S)
    run(["docker", "start", db], capture=True)
    say(f"step 5: database stopped and started again mid-job ({time.monotonic() - t:.1f} s down)")
    stack.wait_healthy(["db"])
    (done,) = stack.wait_jobs([job_id], timeout_s=240)
    if done["status"] != "succeeded" or done["attempts"] < 2:
        raise StackError(f"step 5: job {job_id} after the restart: {done}")
    stack.check_labeled(scene_id, job_id)
    for c, started in api_started.items():
        if inspect(c)["State"]["StartedAt"] != started:
            raise StackError("step 5: the API restarted with the database")
    if stack.http.get("/healthz").status_code != 200:
        raise StackError("step 5: the API does not answer after the database restart")
    say(
        f"step 5 ok: job {job_id} retried (attempt {done['attempts']}), one version; the API kept serving"
    )
    return job_id


def step_hygiene(stack: Stack, secret_values: Sequence[str]) -> None:
    compose = stack.compose
    (api,) = compose.ids("api")
    probe = "import importlib.util as u, sys; sys.exit(u.find_spec('torch') is not None)"
    if (
        run(["docker", "exec", api, "python", "-c", probe], check=False, capture=True).returncode
        != 0
    ):
        raise StackError("step 6: torch is importable in the API container")
    containers = [c for svc in ("db", "api", "worker", "rerun") for c in compose.ids(svc)]
    images = set()
    for cid in containers:
        info = inspect(cid)
        images.add(info["Image"])
        user = info["Config"]["User"]
        status = out(["docker", "exec", cid, "cat", "/proc/1/status"])
        uids = next(line.split()[1:] for line in status.splitlines() if line.startswith("Uid:"))
        if not user or user in ("root", "0") or "0" in uids:
            raise StackError(f"step 6: {info['Name']} runs as root (User={user!r}, uids {uids})")
        if run(
            ["docker", "exec", cid, "test", "!", "-e", "/src/docker/build-inputs"], check=False
        ).returncode:
            raise StackError(f"step 6: {info['Name']} carries the build inputs")
    texts = [out(["docker", "inspect", *containers])]
    for image in sorted(images):
        texts.append(out(["docker", "image", "inspect", image]))
        texts.append(out(["docker", "history", "--no-trunc", "--format", "{{.CreatedBy}}", image]))
    found = [i for i, v in enumerate(secret_values) if any(v in t for t in texts)]
    if found:
        raise StackError(
            f"step 6: {len(found)} secret value(s) appear in docker inspect or image history"
        )
    say(
        f"step 6 ok: no torch in the API; {len(containers)} containers run as non-root users; "
        f"no secret in `docker inspect` of them or the history of {len(images)} images"
    )


def throughput(stack: Stack, scenes: list[Path], n: int) -> dict[str, float]:
    """Scenes per minute through the stack at 2 then 1 workers (first job's creation to the
    last one's finish, database clock), and `autolabel label` run on the host one scene after
    the other (a fresh process each, as a user runs it)."""
    res: dict[str, float] = {}
    picks = [scenes[i % len(scenes)] for i in range(n)]
    for workers in (2, 1):
        stack.up(["worker"], workers=workers)
        stack.wait_healthy(["worker"])
        warm = [stack.submit(p)[1] for p in scenes[:workers]]  # each worker's numba load
        stack.wait_jobs(warm)
        ids = [stack.submit(p)[1] for p in picks]
        jobs = stack.wait_jobs(ids, timeout_s=600)
        if any(j["status"] != "succeeded" for j in jobs):
            raise StackError("throughput: a job failed")
        t0 = min(datetime.fromisoformat(j["created_at"]) for j in jobs)
        t1 = max(datetime.fromisoformat(j["finished_at"]) for j in jobs)
        span = (t1 - t0).total_seconds()
        res[f"stack_{workers}"] = n * 60 / span
        say(
            f"throughput: {workers} worker(s): {n} scenes in {span:.1f} s = {res[f'stack_{workers}']:.1f} scenes/min"
        )
    with tempfile.TemporaryDirectory(prefix="autolabel-label-") as tmp:
        t = time.monotonic()
        for i, p in enumerate(picks):
            run(
                [
                    sys.executable,
                    "-m",
                    "autolabel.cli",
                    "label",
                    str(p),
                    "--quiet",
                    "-o",
                    f"{tmp}/{i}",
                ],
                capture=True,
                env=dict(os.environ, PYTHONPATH=str(REPO)),
            )
        span = time.monotonic() - t
    res["host_label"] = n * 60 / span
    say(
        f"throughput: `autolabel label` (the shipped model) on the host: {n} scenes in {span:.1f} s = {res['host_label']:.1f} scenes/min"
    )
    return res


# --- driver --------------------------------------------------------------------------------


@contextlib.contextmanager
def cleanup_on_exit(compose: Compose, workdir: Path) -> Iterator[None]:
    """Remove the stack's containers, volumes and networks however the run ends (an error,
    Ctrl-C, SIGTERM), then the work directory; the images stay."""

    def on_signal(signum: int, frame: object) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        say("removing the stack's containers, volumes and networks")
        with contextlib.suppress(Exception):
            compose.run("down", "-v", "--remove-orphans", "-t", "10", capture=True, timeout=180)
        left = out(
            [
                "docker",
                "ps",
                "-aq",
                "--filter",
                f"label=com.docker.compose.project={compose.project}",
            ]
        )
        if left:
            run(["docker", "rm", "-f", "-v", *left.split()], check=False, capture=True)
        shutil.rmtree(workdir, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--project", default="autolabel-deploytest", help="compose project name")
    ap.add_argument(
        "--db-image", default=DB_TAG, help=f"database image (default {DB_TAG}, built here)"
    )
    ap.add_argument(
        "--throughput",
        type=int,
        default=0,
        metavar="N",
        help="also time N scenes through 2 and 1 workers and `autolabel label`",
    )
    ap.add_argument("--no-build", action="store_true", help="use the images as they are")
    args = ap.parse_args(argv)

    if run(["docker", "info"], check=False, capture=True).returncode != 0:
        raise StackError("no Docker engine answers (start dockerd)")
    workdir = Path(tempfile.mkdtemp(prefix="autolabel-deploytest-"))
    secrets_dir = workdir / "secrets"
    secrets_dir.mkdir(mode=0o700)
    password = secrets.token_hex(24)
    token = secrets.token_urlsafe(24)
    (secrets_dir / "db_password").write_text(password + "\n")
    (secrets_dir / "api_tokens").write_text(json.dumps({token: ["submit", "review"]}))
    for f in secrets_dir.iterdir():
        f.chmod(0o644)  # read by the containers' non-root users; the folder is 0700
    override = workdir / "compose.test.yaml"
    override.write_text(
        "services:\n  worker:\n    environment:\n"
        "      AUTOLABEL_SLOW_DOWN_S: ${DEPLOY_TEST_SLOW_DOWN_S:-0}\n"
    )
    api_port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("AUTOLABEL_", "PIP_"))}
    env.update(
        AUTOLABEL_BASE_IMAGE=BASE_TAG,
        AUTOLABEL_DB_IMAGE=args.db_image,
        AUTOLABEL_DB_PASSWORD_FILE=str(secrets_dir / "db_password"),
        AUTOLABEL_API_TOKENS_FILE=str(secrets_dir / "api_tokens"),
        AUTOLABEL_PUBLISH_ADDRESS="127.0.0.1",
        AUTOLABEL_API_PORT=str(api_port),
        AUTOLABEL_RERUN_WEB_PORT=str(free_port()),
        AUTOLABEL_RERUN_GRPC_PORT=str(free_port()),
        DEPLOY_TEST_SLOW_DOWN_S="0",
        AUTOLABEL_ORACLE="false",
        PYTHON=sys.executable,
    )
    compose = Compose(args.project, [COMPOSE_FILE, override], env)
    ledger: list[int] = []
    with cleanup_on_exit(compose, workdir):
        if not args.no_build:
            build_images(env, compose)
        scenes_dir = workdir / "scenes"
        run(
            [
                sys.executable,
                "-m",
                "autolabel.cli",
                "simulate",
                "--map",
                "procedural",
                "--scenes",
                "3",
                "--seconds",
                "2",
                "--lidar",
                "vlp32",
                "--quiet",
                "-o",
                str(scenes_dir),
            ],
            capture=True,
            env=dict(os.environ, PYTHONPATH=str(REPO)),
        )
        scenes = sorted(scenes_dir.glob("*.mcap"))
        say(
            f"{len(scenes)} scenes simulated ({sum(p.stat().st_size for p in scenes) / 1e6:.1f} MB)"
        )

        stack = Stack(compose, f"http://127.0.0.1:{api_port}", token, password)
        started = time.monotonic()
        stack.up(["db"])
        stack.wait_healthy(["db"])
        stack.up(["api"])
        stack.wait_healthy(["api"])
        stack.up(["worker", "rerun"], workers=2)
        stack.wait_healthy(["worker", "rerun"])
        say(
            f"stack healthy in {time.monotonic() - started:.0f} s (db, api, 2 workers, rerun) on 127.0.0.1:{api_port}"
        )

        step_label(stack, scenes)
        rates = throughput(stack, scenes, args.throughput) if args.throughput else {}

        env["DEPLOY_TEST_SLOW_DOWN_S"] = str(SLOW_DOWN_S)
        stack.up(["worker"], workers=1)
        stack.wait_healthy(["worker"])
        step_scale(stack, scenes)
        ledger.append(step_kill_worker(stack, scenes[0]))
        ledger.append(step_db_restart(stack, scenes[1]))
        stack.up(["worker"], workers=2)
        stack.wait_healthy(["worker"])
        ledger += step_stop_and_resume(stack, scenes + scenes[:1], workers=2)
        ledger_check(stack, ledger, "steps 2, 3, 5")
        say(f"steps 2, 3, 5: {len(ledger)} jobs, 0 lost, 0 labeled twice")
        step_hygiene(stack, [password, token])
    say("deploy-test passed" + (f"; throughput {rates}" if rates else ""))
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except StackError as exc:
        print(f"deploy-test FAILED: {exc}", file=sys.stderr)
        sys.exit(1)
    except KeyboardInterrupt as exc:
        print(f"deploy-test interrupted ({exc})", file=sys.stderr)
        sys.exit(130)
