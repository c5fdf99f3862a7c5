"""Typed errors for bad scene logs (DESIGN.md "Guarantees": bad input gets a clear error).

Every error names the file, the topic (when one is involved) and the problem, so the job runner
can record it verbatim and the server can map the class to an HTTP status in one place. They
subclass ValueError: a bad log is bad input, not a bug. `reading` is the one place where a
parser's own exception becomes one of them.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path


class SceneLogError(ValueError):
    """A scene log that cannot be read. `path`, `topic` (or None) and `problem` are kept."""

    def __init__(self, path: str | Path, problem: str, *, topic: str | None = None) -> None:
        self.path = str(path)
        self.topic = topic
        self.problem = problem
        where = f"{self.path}" + (f" topic {topic}" if topic else "")
        super().__init__(f"{where}: {problem}")


class CorruptLogError(SceneLogError):
    """Not an MCAP file, truncated, or a record / message that does not decode."""


class UnknownSchemaError(SceneLogError):
    """A topic whose schema or encoding this reader does not understand."""


class MissingTopicError(SceneLogError):
    """A topic the scene needs is absent (or an override names a topic the file lacks)."""


class NoPosesError(MissingTopicError):
    """No ego poses (map -> base_link transforms) in the log."""


class NoPointCloudError(MissingTopicError):
    """No LiDAR point cloud topic in the log."""


class PointCloudFormatError(SceneLogError):
    """A point cloud without the required fields, or whose data does not match its layout."""


class MissingTransformError(SceneLogError):
    """A transform the reader needs (e.g. base_link -> the LiDAR frame) is not in the log."""


class MissingCalibrationError(MissingTopicError):
    """A camera image topic without a camera calibration (camera_info) topic or message."""


class ImageDecodeError(SceneLogError):
    """A camera image that does not decode (corrupt, truncated, unknown format, wrong size)."""


def describe(exc: BaseException) -> str:
    """A parser's exception as one line: its class, and its message when it has one."""
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


@contextlib.contextmanager
def reading(
    path: str | Path,
    what: str,
    *,
    topic: str | None = None,
    error: type[SceneLogError] = CorruptLogError,
    catch: type[Exception] | tuple[type[Exception], ...] = Exception,
    with_class: bool = True,
    hint: str = "",
) -> Iterator[None]:
    """Turn a failure inside the block into `error` naming the file, the topic and `what` was
    being read: "`what`: the exception" (its class too unless `with_class=False`, for our own
    ValueErrors whose message says it all), then "; `hint`" when given. A SceneLogError
    raised inside passes through unchanged, and only `catch` is caught."""
    try:
        yield
    except SceneLogError:
        raise
    except catch as exc:
        cause = describe(exc) if with_class else str(exc)
        raise error(path, f"{what}: {cause}" + (f"; {hint}" if hint else ""), topic=topic) from None
