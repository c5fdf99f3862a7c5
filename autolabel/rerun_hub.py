"""The live review hub that `autolabel serve` runs: one `rerun` process (the CLI binary shipped in
the rerun-sdk wheel) hosting a gRPC hub that workers stream recordings to, and the web viewer,
which opens connected to the hub or, with `?url=`, on a served .rrd (REFERENCE.md section 5).

The binary is started directly, not through the wheel's Python wrapper, so the PID we hold is
the server's own: a backgrounded `rerun` may ignore SIGTERM, so `stop` ends it by that PID,
SIGTERM then SIGKILL. On Linux it also dies with its parent (PR_SET_PDEATHSIG): a `serve`
killed with SIGKILL must not leave a hub holding the ports. Ports already in use are refused
up front: otherwise the readiness probe would find the other process listening.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

from autolabel.child_process import die_with_parent

log = logging.getLogger(__name__)


def rerun_binary() -> Path:
    """The `rerun` CLI of the installed rerun-sdk (RERUN_CLI_PATH overrides, as the wheel's does)."""
    override = os.environ.get("RERUN_CLI_PATH")
    if override:
        return Path(override)
    import rerun_cli

    path = Path(rerun_cli.__file__).parent / "rerun"
    if not path.is_file():
        raise FileNotFoundError(f"no rerun binary at {path}: is rerun-sdk installed?")
    return path


def _check_free(bind: str, port: int) -> None:
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((bind, port))
        except OSError as exc:
            raise OSError(f"{bind}:{port} is already in use ({exc.strerror})") from None


def grpc_url(host: str, port: int) -> str:
    return f"rerun+http://{host}:{port}/proxy"


@dataclass(frozen=True)
class RerunHub:
    process: subprocess.Popen[bytes]
    grpc_url: str  # what producers (the workers) send to
    viewer_url: str | None  # the web viewer's page, None without one

    @property
    def live_viewer_url(self) -> str | None:
        """The web viewer connected to the hub (watch jobs as they run)."""
        if self.viewer_url is None:
            return None
        return f"{self.viewer_url}?url={quote(self.grpc_url, safe='')}"

    def stop(self, *, grace_s: float = 5.0) -> None:
        p = self.process
        if p.poll() is not None:
            return
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            log.warning("rerun pid %d ignored SIGTERM for %.0f s; killing it", p.pid, grace_s)
            p.kill()
            p.wait()


def _wait_listening(
    host: str, port: int, process: subprocess.Popen[bytes], timeout_s: float
) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        if process.poll() is not None:
            raise RuntimeError(
                f"rerun exited with {process.returncode} before listening on {host}:{port}"
            )
        try:
            with socket.create_connection((host, port), timeout=0.5):
                return
        except OSError:
            if time.monotonic() > deadline:
                raise RuntimeError(
                    f"rerun did not listen on {host}:{port} within {timeout_s:.0f} s"
                ) from None
            time.sleep(0.1)


def start_hub(
    *,
    port: int = 9876,
    web_port: int | None = 9090,
    bind: str = "127.0.0.1",
    memory_limit: str = "25%",
    log_path: Path | None = None,
    timeout_s: float = 20.0,
) -> RerunHub:
    """Start `rerun` serving a gRPC hub on bind:port and, with `web_port`, the web viewer on
    bind:web_port (both from one process: `--serve-web`). Returns once both accept connections.
    `memory_limit` caps what the hub buffers for late viewers (it drops the oldest data)."""
    if not 0 < port < 65536 or (web_port is not None and not 0 < web_port < 65536):
        raise ValueError(f"ports must be 1..65535, got port={port}, web_port={web_port}")
    cmd = [
        str(rerun_binary()),
        "--bind",
        bind,
        "--port",
        str(port),
        "--server-memory-limit",
        memory_limit,
    ]
    if web_port is None:
        cmd.append("--serve-grpc")
    else:
        cmd += ["--serve-web", "--web-viewer-port", str(web_port)]
    _check_free(bind, port)
    if web_port is not None:
        _check_free(bind, web_port)
    out = open(log_path, "ab") if log_path is not None else subprocess.DEVNULL  # noqa: SIM115
    process = subprocess.Popen(
        cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=out, preexec_fn=die_with_parent()
    )
    if log_path is not None:
        out.close()  # type: ignore[union-attr]
    host = "127.0.0.1" if bind in ("0.0.0.0", "::") else bind
    hub = RerunHub(
        process=process,
        grpc_url=grpc_url(host, port),
        viewer_url=f"http://{host}:{web_port}/" if web_port is not None else None,
    )
    try:
        _wait_listening(host, port, process, timeout_s)
        if web_port is not None:
            _wait_listening(host, web_port, process, timeout_s)
    except BaseException:
        hub.stop(grace_s=2.0)
        raise
    return hub
