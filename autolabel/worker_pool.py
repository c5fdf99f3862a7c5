"""The worker processes of `autolabel serve`: started, watched, restarted, stopped.

One thread owns them (Linux ties a child's death signal to the thread that started it, see
autolabel/child_process.py), so the thread lives until every worker has stopped. A worker that
exits while the service runs (a crash, an OOM kill, SIGKILL) is restarted after a back-off:
1 s, doubling to 30 s while it keeps dying within a minute of its start. Its job is recovered by
the queue's stalled-job task once its heartbeat is STALLED_AFTER_S old (server/queue.py).

The pool records its workers in `state_path` (settings.worker_state_path): name, pid, start time
and whether it is up. /healthz reads it to say `degraded` the moment a worker is down (its
heartbeat row looks live for up to STALLED_AFTER_S more), and a later `serve` on the same data
directory stops any recorded worker still running (`stop_stale_workers`), so a restarted
service never runs two workers under one name.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import psutil

from autolabel.child_process import PARENT_PID_ENV, die_with_parent

log = logging.getLogger("autolabel.serve")

BACKOFF_START_S = 1.0
BACKOFF_MAX_S = 30.0
# A worker that ran this long before dying is treated as a new failure: the back-off restarts.
STABLE_AFTER_S = 60.0
POLL_S = 0.5


def stop_processes(procs: Sequence[subprocess.Popen[bytes]], *, grace_s: float = 10.0) -> None:
    """SIGTERM each (a worker finishes or hands back its job), SIGKILL what is left after grace_s."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for p in procs:
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            log.warning("worker pid %d did not stop in %.0f s; killing it", p.pid, grace_s)
            p.kill()
            p.wait()


@dataclass
class _Slot:
    name: str
    proc: subprocess.Popen[bytes] | None = None
    started: float = 0.0
    backoff_s: float = BACKOFF_START_S
    restart_at: float | None = None
    restarts: int = 0


class WorkerPool:
    def __init__(
        self,
        names: Sequence[str],
        *,
        command: Callable[[str], list[str]],
        env: Mapping[str, str],
        state_path: Path,
        grace_s: float = 10.0,
    ) -> None:
        self._slots = [_Slot(n) for n in names]
        self._command = command
        self._env = {**env, PARENT_PID_ENV: str(os.getpid())}
        self._state_path = state_path
        self._grace_s = grace_s
        self._stopping = threading.Event()
        self._started = threading.Event()
        self._thread = threading.Thread(target=self._run, name="worker-pool", daemon=True)

    def start(self) -> None:
        self._thread.start()
        self._started.wait()

    def stop(self) -> None:
        """Stop every worker (SIGTERM, SIGKILL after the grace period); returns when they are gone."""
        self._stopping.set()
        if self._thread.is_alive():
            self._thread.join()

    def _spawn(self, slot: _Slot) -> None:
        slot.proc = subprocess.Popen(
            self._command(slot.name), env=self._env, preexec_fn=die_with_parent()
        )
        slot.started = time.monotonic()
        slot.restart_at = None
        self._write_state()

    def _run(self) -> None:
        try:
            for slot in self._slots:
                self._spawn(slot)
        finally:
            self._started.set()
        while not self._stopping.wait(POLL_S):
            for slot in self._slots:
                self._watch(slot)
        procs = [s.proc for s in self._slots if s.proc is not None]
        stop_processes(procs, grace_s=self._grace_s)
        self._state_path.unlink(missing_ok=True)

    def _watch(self, slot: _Slot) -> None:
        now = time.monotonic()
        if slot.restart_at is not None:
            if now >= slot.restart_at:
                slot.restarts += 1
                self._spawn(slot)
                pid = slot.proc.pid if slot.proc is not None else -1
                log.info("worker %s restarted (pid %d, restart %d)", slot.name, pid, slot.restarts)
            return
        if slot.proc is None or slot.proc.poll() is None:
            return
        if now - slot.started > STABLE_AFTER_S:
            slot.backoff_s = BACKOFF_START_S
        code = slot.proc.returncode
        how = f"signal {signal.Signals(-code).name}" if code < 0 else f"code {code}"
        log.warning(
            "worker %s (pid %d) exited with %s; restarting it in %.0f s",
            slot.name,
            slot.proc.pid,
            how,
            slot.backoff_s,
        )
        slot.restart_at = now + slot.backoff_s
        slot.backoff_s = min(2 * slot.backoff_s, BACKOFF_MAX_S)
        self._write_state()

    def _write_state(self) -> None:
        state = []
        for s in self._slots:
            entry: dict[str, object] = {"name": s.name, "up": False}
            if s.proc is not None and s.proc.poll() is None:
                try:
                    created = psutil.Process(s.proc.pid).create_time()
                    entry.update(up=True, pid=s.proc.pid, create_time=created)
                except psutil.Error:
                    pass
            state.append(entry)
        tmp = self._state_path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"workers": state}))
        tmp.replace(self._state_path)


def stop_stale_workers(state_path: Path, *, grace_s: float = 10.0) -> list[int]:
    """Stop the workers a previous pool on this data directory recorded and that still run (the
    same pid with the same start time: a reused pid is left alone). Returns their pids."""
    try:
        state = json.loads(state_path.read_text())["workers"]
    except (OSError, ValueError, KeyError, TypeError):
        return []
    stale: list[psutil.Process] = []
    for entry in state:
        if not entry.get("up"):
            continue
        try:
            proc = psutil.Process(int(entry["pid"]))
            if abs(proc.create_time() - float(entry["create_time"])) < 0.01:
                stale.append(proc)
                log.warning(
                    "worker %s (pid %d) of an earlier serve on this data directory still runs:"
                    " stopping it",
                    entry.get("name"),
                    proc.pid,
                )
        except (psutil.Error, KeyError, TypeError, ValueError):
            continue
    for proc in stale:
        proc.terminate()
    _, alive = psutil.wait_procs(stale, timeout=grace_s)
    for proc in alive:
        proc.kill()
    psutil.wait_procs(alive, timeout=grace_s)
    state_path.unlink(missing_ok=True)
    return [p.pid for p in stale]
