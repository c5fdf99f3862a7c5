"""Debian's `potrace` program as a test oracle: run it on a bitmap, read its curves back.

Only for tests and benchmarks (it starts a process). Potrace's SVG backend writes, per path,
`M` to the curve's start, then `c` (relative, 3 points) per Bezier and `l` (relative, 2
points) per corner, in Potrace's y-up frame scaled by the `-u` unit; the enclosing group's
transform is translate(0, H) scale(1/u, -1/u), which is exactly our (u, v) = (x, H - y).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass

import numpy as np

_UNIT = 1000  # quantise the program's output to 1/1000 px
_TOKEN = re.compile(r"[MmCcLlZz]|-?\d+(?:\.\d+)?")


@dataclass(frozen=True, eq=False)
class OracleCurve:
    """One curve from the program: `is_corner` [M], `points_px` [M, 4, 2] as in potrace.Curve."""

    is_corner: np.ndarray
    points_px: np.ndarray


def potrace_available() -> bool:
    return shutil.which("potrace") is not None


def to_pbm(bitmap: np.ndarray) -> bytes:
    """Binary PBM (P4) bytes of a bool [H, W] bitmap; True = black."""
    bm = np.asarray(bitmap, dtype=bool)
    h, w = bm.shape
    return b"P4\n%d %d\n" % (w, h) + np.packbits(bm, axis=1).tobytes()


def run_potrace(
    bitmap: np.ndarray,
    *,
    turdsize: int = 2,
    turnpolicy: str = "minority",
    alphamax: float = 1.0,
    opticurve: bool = True,
    opttolerance: float = 0.2,
) -> list[OracleCurve]:
    """Trace `bitmap` with the `potrace` program; curves in the order it writes them."""
    args = ["potrace", "-b", "svg", "-u", str(_UNIT), "-t", str(turdsize), "-z", turnpolicy]
    args += ["-a", repr(float(alphamax)), "-O", repr(float(opttolerance)), "-o", "-", "-"]
    if not opticurve:
        args.insert(1, "-n")
    svg = subprocess.run(args, input=to_pbm(bitmap), capture_output=True, check=True).stdout
    return parse_svg(svg.decode(), height=np.asarray(bitmap).shape[0])


def parse_svg(svg: str, *, height: int) -> list[OracleCurve]:
    """The curves of a potrace SVG (M/m, C/c, L/l, Z), in (u, v) pixel coordinates."""
    m = re.search(r"scale\(([-\d.]+),([-\d.]+)\)", svg)
    scale = 1.0 / _UNIT if m is None else float(m.group(1))
    curves: list[OracleCurve] = []
    cur = np.zeros(2)
    for d in re.findall(r'\sd="([^"]*)"', svg):
        cmd = ""
        nums: list[float] = []
        segs: list[tuple[bool, np.ndarray]] = []
        corner: list[np.ndarray] = []
        for tok in _TOKEN.findall(d) + ["Z"]:
            if tok.isalpha():
                cmd, nums = tok, []
                if tok in "Zz" and segs:
                    curves.append(_finish(segs, scale, height))
                    segs = []
                continue
            nums.append(float(tok))
            rel = cur if cmd.islower() else 0.0
            if cmd in "Mm" and len(nums) == 2:
                cur = np.array(nums) + rel
                cmd, nums = ("l" if cmd == "m" else "L"), []
            elif cmd in "Cc" and len(nums) == 6:
                q = np.array(nums).reshape(3, 2) + rel
                segs.append((False, np.vstack([cur, q])))
                cur, nums = q[2], []
            elif cmd in "Ll" and len(nums) == 2:
                corner.append(cur)
                cur, nums = np.array(nums) + rel, []
                if len(corner) == 2:  # a corner is two straight lines: start -> vertex -> end
                    segs.append((True, np.vstack([corner[0], corner[1], corner[1], cur])))
                    corner = []
    return curves


def _finish(segs: list[tuple[bool, np.ndarray]], scale: float, height: int) -> OracleCurve:
    is_corner = np.array([c for c, _ in segs], dtype=bool)
    pts = np.stack([p for _, p in segs]) * scale
    pts[..., 1] = height - pts[..., 1]
    return OracleCurve(is_corner=is_corner, points_px=pts)


def _reversed(points: np.ndarray) -> np.ndarray:
    """The same closed curve run backwards: segments in reverse order, each flipped."""
    return np.ascontiguousarray(points[::-1, ::-1])


def curve_distance(
    ours_corner: np.ndarray, ours_px: np.ndarray, ref_corner: np.ndarray, ref_px: np.ndarray
) -> float:
    """Max distance (px) between corresponding control points of two closed curves of equal
    segment count and kinds, over the best cyclic shift and direction; inf if none fits."""
    m = len(ours_corner)
    if len(ref_corner) != m:
        return float("inf")
    best = float("inf")
    for corner, pts in ((ref_corner, ref_px), (ref_corner[::-1], _reversed(ref_px))):
        for s in range(m):
            c = np.roll(corner, -s)
            if not np.array_equal(c, ours_corner):
                continue
            p = np.roll(pts, -s, axis=0)
            best = min(best, float(np.abs(p - ours_px).max()))
    return best


def compare(ours: list, ref: list[OracleCurve], *, tol_px: float = 0.5) -> tuple[bool, str]:
    """Do our traced paths agree with the program's: same path count, and each path pairs
    with one of its curves (same segment count and kinds, control points within tol_px)?"""
    if len(ours) != len(ref):
        return False, f"{len(ours)} paths vs {len(ref)}"
    free = list(range(len(ref)))
    worst = 0.0
    for k, p in enumerate(ours):
        dists = [
            curve_distance(p.curve.is_corner, p.curve.points_px, ref[j].is_corner, ref[j].points_px)
            for j in free
        ]
        if not dists or min(dists) > tol_px:
            counts = sorted(len(ref[j].is_corner) for j in free)
            return False, f"path {k}: {len(p.curve)} segments, no match (theirs {counts})"
        worst = max(worst, min(dists))
        free.pop(int(np.argmin(dists)))
    return True, f"max {worst:.3f} px"
