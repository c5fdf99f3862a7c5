"""Children that must not outlive `autolabel serve`: its workers and its Rerun hub.

On Linux a child asks the kernel for SIGKILL when its parent dies (PR_SET_PDEATHSIG, set
between fork and exec). The kernel ties that to the parent *thread* that started the child, so
a process that starts children from a thread keeps that thread alive until they have stopped
(serve's `WorkerPool` does). The portable fallback is the child's own watch on its parent
(`watch_parent`): workers started with AUTOLABEL_PARENT_PID stop when their parent is gone.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
from collections.abc import Callable

log = logging.getLogger(__name__)

PARENT_PID_ENV = "AUTOLABEL_PARENT_PID"


def die_with_parent() -> Callable[[], None] | None:
    """A preexec_fn making the child get SIGKILL when its parent dies (Linux; else None). libc
    is looked up here, in the parent: the child of a threaded parent must not dlopen."""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    prctl = ctypes.CDLL(None, use_errno=True).prctl

    def preexec() -> None:
        prctl(1, int(signal.SIGKILL))  # 1 = PR_SET_PDEATHSIG

    return preexec


def parent_gone(parent_pid: int | None) -> bool:
    """True when this process was started by `parent_pid` and that parent has died (the
    process was re-parented: to init, or to a subreaper)."""
    return parent_pid is not None and os.getppid() != parent_pid


def expected_parent() -> int | None:
    """The parent pid the starter recorded in AUTOLABEL_PARENT_PID, or None."""
    value = os.environ.get(PARENT_PID_ENV, "").strip()
    return int(value) if value.isdigit() else None
