"""Tracing masks into vectors: our Potrace (potrace.py) and the per-class rules (vectorize.py).

`from autolabel.tracing import trace_bitmap` works; the names load lazily so that importing a
sibling module (e.g. `outline` for the OpenCV baseline) does not pay for numba.
"""

from __future__ import annotations

from typing import Any

__all__ = ["Curve", "TracedPath", "flatten", "trace_bitmap"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from autolabel.tracing import potrace

        return getattr(potrace, name)
    raise AttributeError(f"module 'autolabel.tracing' has no attribute {name!r}")
