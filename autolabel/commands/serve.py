"""`autolabel serve`: embedded PostgreSQL + migrations + REST API + N supervised worker processes,
and a Rerun hub with its web viewer for review (docs/REVIEW.md; `--no-rerun` leaves it out; off
when reads need a token, unless `--allow-open-hub`: the hub has no access control).

Ctrl-C or SIGTERM (what `docker stop` and systemd send) stops the API, then the workers
(SIGTERM, then SIGKILL after a grace period), then the database, then the Rerun hub (by its
PID); a second signal while stopping is ignored, the stop has bounded waits. The workers and the
hub die with `serve` if it is killed outright (autolabel/child_process.py), and a worker that
dies while the service runs is restarted (autolabel/worker_pool.py)."""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from autolabel.commands.model_args import add_model_arguments

if TYPE_CHECKING:
    from autolabel.rerun_hub import RerunHub
    from server.settings import Settings

log = logging.getLogger("autolabel.serve")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_verbose(parser)
    parser.add_argument(
        "--data-dir",
        type=Path,
        help="uploads, artifacts and the embedded database (default: AUTOLABEL_DATA_DIR or ./autolabel-data)",
    )
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8000)
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        help="worker processes, each restarted when it dies (default 1)",
    )
    parser.add_argument(
        "--finetune-workers",
        type=_non_negative_int,
        help="fine-tune worker processes beside the labeling ones (default: "
        "AUTOLABEL_FINETUNE_WORKERS or 0): with one or more, fine-tunes never hold a labeling "
        "worker; 0: the --workers take fine-tunes too",
    )
    parser.add_argument(
        "--api-workers",
        type=_positive_int,
        help="API processes sharing the one listening socket (default 1, or AUTOLABEL_API_WORKERS);"
        " each has its own GeoJSON cache, kept current by LISTEN/NOTIFY",
    )
    parser.add_argument(
        "--token",
        action="append",
        default=[],
        metavar="TOKEN=SCOPE[,SCOPE]",
        help="a bearer token and its scopes (submit, review, admin); repeatable",
    )
    add_model_arguments(parser)
    parser.add_argument(
        "--allowed-root",
        action="append",
        type=Path,
        default=[],
        help="root for {'uri'} submissions; repeatable",
    )
    rr = parser.add_argument_group("review in Rerun (docs/REVIEW.md)")
    rr.add_argument(
        "--no-rerun",
        action="store_true",
        help="no live hub and no web viewer (recordings are still written)",
    )
    rr.add_argument(
        "--rerun-port",
        type=int,
        default=9876,
        help="gRPC hub port workers stream to (default 9876)",
    )
    rr.add_argument(
        "--rerun-web-port",
        type=int,
        default=9090,
        help="web viewer port (default 9090; 0: no web viewer)",
    )
    rr.add_argument(
        "--allow-open-hub",
        action="store_true",
        help="run the live hub even when reads need a token (AUTOLABEL_READ_REQUIRES_TOKEN): "
        "the hub has no access control, anyone reaching its port watches every recording",
    )
    rr.add_argument(
        "--rerun-bind",
        default="127.0.0.1",
        help="address the hub and viewer bind (default 127.0.0.1)",
    )


def add_verbose(parser: argparse.ArgumentParser) -> None:
    """`-v/--verbose` after the subcommand too (`autolabel serve --verbose`); SUPPRESS keeps the
    top-level `autolabel -v serve` from being reset to False by the subparser's default."""
    parser.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        default=argparse.SUPPRESS,
        help="every library's routine lines and debug logging (autolabel/console.py)",
    )


def _int_at_least(minimum: int) -> Callable[[str], int]:
    """An argparse type: a whole number >= minimum, else an error that names the bound."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected a whole number >= {minimum}, got {text!r}"
            ) from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected a whole number >= {minimum}, got {value}")
        return value

    return parse


_non_negative_int = _int_at_least(0)
_positive_int = _int_at_least(1)


def _parse_tokens(items: list[str]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for item in items:
        token, sep, scopes = item.partition("=")
        if not sep or not token:
            raise ValueError(f"--token must be TOKEN=SCOPE[,SCOPE], got {item!r}")
        out[token] = [s for s in scopes.split(",") if s]
    return out


class StopRequested(BaseException):
    """SIGTERM or SIGINT: unwinds `serve` through its cleanup (not an Exception, so no handler
    on the way takes it for an error)."""


def _on_stop_signal(signum: int, frame: object) -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)  # the stop has bounded waits: let it finish
    raise StopRequested(signal.Signals(signum).name)


def run(args: argparse.Namespace) -> int:
    # uvicorn handles both signals while it serves and re-raises the one it caught once it has
    # returned: without a handler of ours SIGTERM's default action ended the process there,
    # before the cleanup, and left the workers and PostgreSQL running.
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _on_stop_signal)
    try:
        _run(args)
    except StopRequested as stop:
        log.info("stopped (%s)", stop)
    return 0


def _run(args: argparse.Namespace) -> None:
    from server.settings import Settings

    overrides: dict[str, object] = {}
    if args.data_dir is not None:
        overrides["data_dir"] = args.data_dir.resolve()
    if args.token:
        overrides["tokens"] = _parse_tokens(args.token)
    if args.checkpoint is not None:
        overrides["checkpoint"] = args.checkpoint.resolve()
    if args.oracle:
        overrides["oracle"] = True
    if args.allowed_root:
        overrides["allowed_roots"] = [p.resolve() for p in args.allowed_root]
    if args.api_workers is not None:
        overrides["api_workers"] = args.api_workers
    if args.finetune_workers is not None:
        overrides["finetune_workers"] = args.finetune_workers
    settings = Settings(**overrides)  # type: ignore[arg-type]
    settings = settings.model_copy(
        update={"expected_workers": args.workers + settings.finetune_workers}
    )
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    if not settings.tokens:
        log.warning(
            "no tokens configured: every write will be refused (use --token TOKEN=submit,review)"
        )
    hub = None
    if args.no_rerun:
        pass
    elif settings.read_requires_token and not args.allow_open_hub:
        log.warning(
            "live Rerun hub off: reads need a token and the hub checks none (anyone reaching"
            " its port would watch every recording); recordings are still served to token"
            " holders (--allow-open-hub runs the hub anyway)"
        )
    else:
        hub = _start_hub(args, settings)
    if hub is not None:
        settings = _with_hub(settings, hub)
    try:
        _serve(args, settings)
    finally:
        if hub is not None:
            hub.stop()
    log.info("stopped")


def _start_hub(args: argparse.Namespace, settings: Settings) -> RerunHub | None:
    from autolabel.rerun_hub import start_hub

    try:
        hub = start_hub(
            port=args.rerun_port,
            web_port=args.rerun_web_port or None,
            bind=args.rerun_bind,
            log_path=settings.data_dir / "rerun.log",
        )
    except (OSError, RuntimeError) as exc:
        # Labeling does not need the hub: without it recordings are still written and served.
        log.warning("Rerun hub not started (%s): no live stream; recordings are still served", exc)
        return None
    log.info(
        "Rerun hub %s (pid %d); live web viewer %s",
        hub.grpc_url,
        hub.process.pid,
        hub.live_viewer_url,
    )
    return hub


def _with_hub(settings: Settings, hub: RerunHub) -> Settings:
    """Workers stream to the hub; /viewer redirects to its web viewer, whose origin may read."""
    update: dict[str, object] = {"rerun_grpc_url": hub.grpc_url}
    if hub.viewer_url is not None:
        origin = hub.viewer_url.rstrip("/")
        port = origin.rsplit(":", 1)[1]
        extra = [origin, f"http://localhost:{port}", f"http://127.0.0.1:{port}"]
        update["rerun_viewer_url"] = hub.viewer_url
        update["cors_origins"] = list(dict.fromkeys([*settings.cors_origins, *extra]))
    return settings.model_copy(update=update)


def _serve(args: argparse.Namespace, settings: Settings) -> None:
    import uvicorn

    from autolabel.worker_pool import WorkerPool, stop_stale_workers
    from server.app import create_app
    from server.db.embedded import database_url
    from server.db.migrate import upgrade

    state = settings.worker_state_path
    stop_stale_workers(state)
    with database_url(
        external_url=settings.database_url,
        data_dir=settings.data_dir,
        owner_url=settings.database_owner_url,
    ) as url:
        upgrade(url)
        env = dict(os.environ)
        env.update(
            AUTOLABEL_DATABASE_URL=url,
            AUTOLABEL_DATA_DIR=str(settings.data_dir.resolve()),
            AUTOLABEL_TOKENS=json.dumps(settings.tokens),
            AUTOLABEL_ORACLE="true" if settings.oracle else "false",
        )
        if settings.checkpoint is not None:
            env["AUTOLABEL_CHECKPOINT"] = str(settings.checkpoint)
        if settings.rerun_grpc_url is not None:
            env["AUTOLABEL_RERUN_GRPC_URL"] = settings.rerun_grpc_url
        verbose = ["-v"] if getattr(args, "verbose", False) else []
        cli = [sys.executable, "-m", "autolabel.cli", *verbose, "worker", "--name"]
        roles = worker_roles(args.workers, settings.finetune_workers)
        pool = WorkerPool(
            list(roles),
            command=lambda name: [*cli, name, "--role", roles[name]],
            env=env,
            state_path=state,
        )
        try:
            pool.start()
            log.info(
                "API on http://%s:%d (docs at /docs), %d API process(es), %d labeling and %d"
                " fine-tune worker(s)",
                args.host,
                args.port,
                settings.api_workers,
                args.workers,
                settings.finetune_workers,
            )
            # keep-alive longer than uvicorn's 5 s: busy clients otherwise race a closing socket
            common = {
                "host": args.host,
                "port": args.port,
                "log_level": "info" if verbose else "warning",
                "timeout_keep_alive": 30,
            }
            if settings.api_workers == 1:
                uvicorn.run(create_app(settings, database_url=url), **common)  # type: ignore[arg-type]
            else:
                _run_api_processes(settings, url, common)
        finally:
            pool.stop()


def worker_roles(label_workers: int, finetune_workers: int) -> dict[str, str]:
    """The worker processes `serve` runs, name -> role (settings.worker_role): labeling-only
    workers and fine-tune workers, or without fine-tune workers workers that take both."""
    if finetune_workers == 0:
        return {f"worker-{i}": "all" for i in range(label_workers)}
    return {f"worker-{i}": "label" for i in range(label_workers)} | {
        f"finetune-{i}": "finetune" for i in range(finetune_workers)
    }


def _run_api_processes(settings: Settings, url: str, common: dict[str, object]) -> None:
    """uvicorn's supervisor: N processes accepting on one socket it binds, each building the
    app from the AUTOLABEL_* environment (server.app.app_from_env). The embedded PostgreSQL is
    shared like any server; the pool is split so N processes stay inside max_connections."""
    import uvicorn

    n = settings.api_workers
    api = settings.model_copy(
        update={"database_url": url, "api_db_pool_size": max(8, settings.api_db_pool_size // n)}
    )
    # spawned children inherit the environment; Settings() there reads these back
    os.environ.update(api.to_env())
    uvicorn.run("server.app:app_from_env", factory=True, workers=n, **common)  # type: ignore[arg-type]
