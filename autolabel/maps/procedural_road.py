"""The cross-section of a procedural road and the geometry it implies along a centerline.

Offsets are lateral distances from the network line, positive to the LEFT of its direction
(a -> b). Right-hand traffic: the "forward" lanes (driving a -> b) lie right of the centre.
Lane counts may vary along the road (turn bays, lane additions): `RoadProfile` samples every
offset on the centerline's 1 m grid and interpolates between samples.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

Centre = Literal["none", "double_yellow", "dashed_yellow", "painted", "raised"]


@dataclass(frozen=True)
class RoadSpec:
    """One street's cross-section."""

    lanes_fwd: int
    lanes_bwd: int  # 0: a one-way street
    lane_width_m: float
    centre: Centre
    median_width_m: float = 0.0  # painted or raised medians
    parking_right: bool = False
    parking_left: bool = False
    parking_width_m: float = 2.4
    parking_line: bool = True
    edge_lines: bool = False
    sidewalk_m: float = 3.0
    # bike lanes beside the outer travel lanes (between them and the parking or the curb)
    bike_right: bool = False
    bike_left: bool = False
    bike_width_m: float = 1.7
    lane_lines: bool = True  # the lines between lanes of one direction painted (unmarked: not)
    # a raised median's two curbs painted as yellow lines, each a divider (median style)
    median_lines: bool = False

    def __post_init__(self) -> None:
        if self.lanes_fwd < 1 or self.lanes_bwd < 0:
            raise ValueError(
                f"need lanes_fwd >= 1 and lanes_bwd >= 0, got {self.lanes_fwd}, {self.lanes_bwd}"
            )
        if self.lanes_bwd == 0 and self.centre != "none":
            raise ValueError(f"a one-way street has no centre line, got centre={self.centre!r}")
        if (self.bike_right or self.bike_left) and not self.bike_width_m > 0:
            raise ValueError(f"bike lanes need bike_width_m > 0, got {self.bike_width_m}")

    @property
    def median_half_m(self) -> float:
        return self.median_width_m / 2 if self.centre in ("painted", "raised") else 0.0

    def side_width_m(self, right: bool) -> float:
        """What lies beyond the outer travel lane on one side: bike lane and parking."""
        if right:
            return self.bike_right * self.bike_width_m + self.parking_right * self.parking_width_m
        return self.bike_left * self.bike_width_m + self.parking_left * self.parking_width_m


@dataclass(frozen=True, eq=False)
class RoadProfile:
    """A road's centerline with its cross-section sampled along it.

    `points` [N, 2], `s` [N] arc length, `normals` [N, 2] unit left normals, `n_fwd`/`n_bwd` [N]
    lane counts (fractional inside a taper).
    """

    points: np.ndarray
    s: np.ndarray
    normals: np.ndarray
    spec: RoadSpec
    n_fwd: np.ndarray
    n_bwd: np.ndarray

    @property
    def length_m(self) -> float:
        return float(self.s[-1])

    # Offsets of the cross-section elements, [N] each, before centring.
    def _raw_right(self) -> np.ndarray:
        sp = self.spec
        return -(sp.median_half_m + self.n_fwd * sp.lane_width_m + sp.side_width_m(right=True))

    def _raw_left(self) -> np.ndarray:
        sp = self.spec
        return sp.median_half_m + self.n_bwd * sp.lane_width_m + sp.side_width_m(right=False)

    @property
    def shift(self) -> np.ndarray:
        """Lateral shift that centres the carriageway on the network line (one-way streets)."""
        return -(self._raw_right() + self._raw_left()) / 2

    @property
    def right_curb(self) -> np.ndarray:
        return self._raw_right() + self.shift

    @property
    def left_curb(self) -> np.ndarray:
        return self._raw_left() + self.shift

    def half_width_at(self, s_m: float) -> float:
        return float(
            max(-np.interp(s_m, self.s, self.right_curb), np.interp(s_m, self.s, self.left_curb))
        )

    def fwd_line(self, k: float) -> np.ndarray:
        """Offset of the line k lane widths right of the centre (k=0: the centre's right edge)."""
        sp = self.spec
        return -(sp.median_half_m + k * sp.lane_width_m) + self.shift

    def bwd_line(self, k: float) -> np.ndarray:
        sp = self.spec
        return sp.median_half_m + k * sp.lane_width_m + self.shift

    def fwd_parking_edge(self) -> np.ndarray:
        """Offset of the inner edge of the right parking lane (beyond any bike lane)."""
        return self.fwd_line(self.n_fwd) - self.spec.bike_right * self.spec.bike_width_m

    def bwd_parking_edge(self) -> np.ndarray:
        return self.bwd_line(self.n_bwd) + self.spec.bike_left * self.spec.bike_width_m

    def line(self, offset: np.ndarray | float, s0: float, s1: float) -> np.ndarray:
        """The polyline at lateral `offset` ([N] or scalar) for s in [s0, s1], [M, 2]."""
        s0, s1 = max(0.0, s0), min(self.length_m, s1)
        if s1 - s0 < 1e-6:
            return np.zeros((0, 2))
        off = np.broadcast_to(np.asarray(offset, np.float64), self.s.shape)
        inner = (self.s > s0 + 1e-6) & (self.s < s1 - 1e-6)
        sq = np.concatenate([[s0], self.s[inner], [s1]])
        px = np.interp(sq, self.s, self.points[:, 0])
        py = np.interp(sq, self.s, self.points[:, 1])
        nx = np.interp(sq, self.s, self.normals[:, 0])
        ny = np.interp(sq, self.s, self.normals[:, 1])
        norm = np.hypot(nx, ny)
        o = np.interp(sq, self.s, off)
        return np.stack([px + nx / norm * o, py + ny / norm * o], axis=1)

    def transverse(self, s_m: float, off0: float, off1: float) -> np.ndarray:
        """A straight segment across the road at `s_m` from offset off0 to off1, [2, 2]."""
        p = np.array([np.interp(s_m, self.s, self.points[:, k]) for k in (0, 1)])
        n = np.array([np.interp(s_m, self.s, self.normals[:, k]) for k in (0, 1)])
        n /= np.linalg.norm(n)
        return np.stack([p + n * off0, p + n * off1])

    def tangent_at(self, s_m: float) -> np.ndarray:
        n = np.array([np.interp(s_m, self.s, self.normals[:, k]) for k in (0, 1)])
        return np.array([n[1], -n[0]]) / np.linalg.norm(n)

    def ribbon(self) -> np.ndarray:
        """The carriageway outline (curb to curb over the whole length), ring [M, 2]."""
        right = self.line(self.right_curb, 0.0, self.length_m)
        left = self.line(self.left_curb, 0.0, self.length_m)
        return np.vstack([right, left[::-1]])


def build_profile(
    points: np.ndarray,
    spec: RoadSpec,
    *,
    n_fwd: np.ndarray | None = None,
    n_bwd: np.ndarray | None = None,
) -> RoadProfile:
    """A RoadProfile on `points` [N, 2] (constant lane counts unless arrays are given)."""
    pts = np.asarray(points, np.float64)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    keep = np.concatenate([[True], seg > 1e-6])
    pts = pts[keep]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    tan = np.gradient(pts, s, axis=0)
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    normals = np.stack([-tan[:, 1], tan[:, 0]], axis=1)
    nf = np.full(len(s), float(spec.lanes_fwd)) if n_fwd is None else np.asarray(n_fwd, float)[keep]
    nb = np.full(len(s), float(spec.lanes_bwd)) if n_bwd is None else np.asarray(n_bwd, float)[keep]
    return RoadProfile(pts, s, normals, spec, nf, nb)


def ramp(s: np.ndarray, s0: float, s1: float) -> np.ndarray:
    """0 before s0, 1 after s1, linear between (a taper), [N]."""
    if s1 <= s0:
        return (s >= s0).astype(np.float64)
    return np.clip((s - s0) / (s1 - s0), 0.0, 1.0)
