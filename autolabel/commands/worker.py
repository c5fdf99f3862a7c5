"""`autolabel worker`: labeling workers on a shared PostgreSQL (for scale-out machines).

`--processes N` (or AUTOLABEL_WORKER_PROCESSES) starts N worker processes on this machine, each
with its own model and one job at a time; SIGTERM/SIGINT stops them all (SIGKILL after 10 s)."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from autolabel.commands.model_args import add_model_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from autolabel.commands.serve import add_verbose

    add_verbose(parser)
    parser.add_argument(
        "--database-url",
        help="PostgreSQL URL of the service (default: AUTOLABEL_DATABASE_URL)",
    )
    parser.add_argument(
        "--data-dir",
        type=Path,
        help="artifact root shared with the server (default: AUTOLABEL_DATA_DIR)",
    )
    parser.add_argument(
        "--name", help="worker name shown in job rows (default host:pid; with --processes, NAME-i)"
    )
    add_model_arguments(parser)
    parser.add_argument(
        "--device",
        help="where the model runs: auto (GPU when present, else CPU), cpu, cuda, cuda:N "
        "(default: AUTOLABEL_DEVICE or auto)",
    )
    parser.add_argument(
        "--batch-size",
        type=int,
        help="keyframes per model call (default: AUTOLABEL_BATCH_SIZE or 8)",
    )
    parser.add_argument(
        "--role",
        choices=("all", "label", "finetune"),
        help="which jobs it takes: labeling, fine-tunes or all (default: AUTOLABEL_WORKER_ROLE "
        "or all)",
    )
    parser.add_argument(
        "--processes",
        type=int,
        help="worker processes on this machine (default: AUTOLABEL_WORKER_PROCESSES or 1); "
        "with auto/cuda they are spread over the GPUs",
    )


def _children(n: int, *, name: str | None, url: str, settings_env: dict[str, str]) -> int:
    """Run n single-process workers as children until a stop signal or until one of them
    exits; the worst exit code."""
    from autolabel.child_process import PARENT_PID_ENV, die_with_parent
    from autolabel.worker_pool import stop_processes
    from workers.main import default_worker_name

    base = name or default_worker_name()
    procs: list[subprocess.Popen[bytes]] = []
    for i in range(n):
        env = dict(os.environ, **settings_env)
        env.update(
            AUTOLABEL_DATABASE_URL=url,
            AUTOLABEL_WORKER_PROCESSES="1",
            AUTOLABEL_WORKER_INDEX=str(i),
        )
        env[PARENT_PID_ENV] = str(os.getpid())
        procs.append(
            subprocess.Popen(
                [sys.executable, "-m", "autolabel.cli", "worker", "--name", f"{base}-{i}"],
                env=env,
                preexec_fn=die_with_parent(),
            )
        )

    def stop(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
    try:
        # one child gone (crash, OOM kill) stops the rest: the machine's supervisor (compose
        # restart policy, systemd) then restarts the whole set rather than running short
        while all(p.poll() is None for p in procs):
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        stop_processes(procs)
    return max((abs(p.returncode or 0) for p in procs), default=0)


def run(args: argparse.Namespace) -> int:
    from autolabel.cli import UserError
    from server.settings import Settings
    from workers.main import run_worker

    overrides = {
        k: v
        for k, v in {
            "data_dir": args.data_dir,
            "checkpoint": args.checkpoint,
            "device": args.device,
            "batch_size": args.batch_size,
            "worker_processes": args.processes,
            "worker_role": args.role,
            "oracle": True if args.oracle else None,
        }.items()
        if v is not None
    }
    try:
        settings = Settings(**overrides)
    except ValueError as exc:  # pydantic's ValidationError: one line naming the bad value
        errors = getattr(exc, "errors", None)
        msg = "; ".join(f"{e['loc'][0]}: {e['msg']}" for e in errors()) if errors else str(exc)
        # a ValueError, not UserError: under `python -m autolabel.cli` that class is __main__'s
        raise ValueError(msg) from None
    url = args.database_url or settings.database_url
    if not url:
        raise UserError(
            "a worker needs the service database: --database-url or AUTOLABEL_DATABASE_URL"
        )
    if settings.worker_processes > 1:
        env = {
            "AUTOLABEL_DATA_DIR": str(settings.data_dir),
            "AUTOLABEL_DEVICE": settings.device,
            "AUTOLABEL_BATCH_SIZE": str(settings.batch_size),
            "AUTOLABEL_ORACLE": "true" if settings.oracle else "false",
            "AUTOLABEL_WORKER_ROLE": settings.worker_role,
        }
        if settings.checkpoint is not None:
            env["AUTOLABEL_CHECKPOINT"] = str(settings.checkpoint)
        return _children(settings.worker_processes, name=args.name, url=url, settings_env=env)
    run_worker(settings, database_url=url, name=args.name)
    return 0
