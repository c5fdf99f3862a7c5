"""The street network of a procedural world: a jittered grid of junctions joined by smooth roads.

Each grid row and column is one street (one cross-section everywhere along it), drawn as a cubic
spline through its junctions, so streets curve gently and stay smooth through 4-way junctions.
Dropping an inner street piece turns two 4-way junctions into T-junctions; streets on the rim
continue as stubs past the world box (their ends, and the flat road caps there, lie outside the
GT area). Every junction inside keeps degree >= 3, so there are no dead ends and no bends that
are not junctions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

STUB_EXTRA_M = 45.0  # a stub ends this far outside the world box


@dataclass(frozen=True, eq=False)
class Edge:
    """A road piece between two network nodes; `points` [N, 2] at ~1 m spacing, from a to b."""

    a: int
    b: int
    street: int
    points: np.ndarray


@dataclass(frozen=True, eq=False)
class Layout:
    nodes: np.ndarray  # [V, 2] metres
    inside: np.ndarray  # [V] bool: a junction inside the world (False: a stub end outside)
    edges: tuple[Edge, ...]
    streets: int  # number of streets (rows + columns)
    street_is_row: tuple[bool, ...]
    box_m: tuple[float, float, float, float]  # the world (GT) extent: x0, y0, x1, y1


def _spline_polyline(points: np.ndarray, step_m: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A dense polyline through `points` [K, 2] and the sample index of each input point."""
    d = np.hypot(*np.diff(points, axis=0).T)
    t = np.concatenate([[0.0], np.cumsum(d)])
    if len(points) == 2:
        n = max(2, int(np.ceil(t[-1] / step_m)) + 1)
        tt = np.linspace(0.0, t[-1], n)
        dense = points[0] + (points[1] - points[0]) * (tt / t[-1])[:, None]
    else:
        cs = CubicSpline(t, points, bc_type="natural")
        pieces = [
            np.linspace(t[k], t[k + 1], max(2, int(np.ceil(d[k] / step_m)) + 1))
            for k in range(len(d))
        ]
        tt = np.unique(np.concatenate(pieces))
        dense = cs(tt)
    idx = np.searchsorted(tt, t - 1e-9)
    return dense, np.minimum(idx, len(tt) - 1)


def grid_layout(rng: np.random.Generator, *, shear_deg: float = 0.0) -> Layout:
    """A random grid network: 1-3 rows x 2-4 columns of junctions, some pieces dropped.

    `shear_deg` leans the columns by that angle off the perpendicular to the rows (the rows
    stay along x): every junction between a row and a column street is then skewed, crossing
    at 90 - |shear_deg| degrees. It draws no random numbers, so a sheared layout has the
    junctions of the plain one, moved."""
    if not -60.0 < shear_deg < 60.0:
        raise ValueError(f"shear_deg must be in (-60, 60) degrees, got {shear_deg!r}")
    rows = int(rng.choice([1, 1, 2, 2, 3]))
    cols = int(rng.integers(2, 5)) if rows < 3 else int(rng.integers(2, 4))
    gap_x = rng.uniform(70.0, 150.0, size=cols - 1)
    gap_y = rng.uniform(70.0, 140.0, size=max(rows - 1, 0))
    xs = np.concatenate([[0.0], np.cumsum(gap_x)])
    ys = np.concatenate([[0.0], np.cumsum(gap_y)])
    curvy = rng.uniform(0.0, 14.0)
    bend = float(rng.choice([0.0, rng.uniform(0.02, 0.1)]))  # bulge / piece length
    pos = np.zeros((rows, cols, 2))
    for i in range(rows):
        for j in range(cols):
            pos[i, j] = [xs[j] + rng.uniform(-1, 1) * curvy, ys[i] + rng.uniform(-1, 1) * curvy]
    if rows == 1 and rng.random() < 0.6:
        # A single long street: bend it along a wide arc (radius ~100-400 m).
        arc = rng.uniform(-1, 1) * 0.004
        pos[0, :, 1] += arc * (pos[0, :, 0] - pos[0, :, 0].mean()) ** 2
    lean = float(np.tan(np.radians(shear_deg)))
    pos[..., 0] += lean * pos[..., 1]
    margin = rng.uniform(40.0, 70.0)
    x0, y0 = pos[..., 0].min() - margin, pos[..., 1].min() - margin
    x1, y1 = pos[..., 0].max() + margin, pos[..., 1].max() + margin

    nid = {(i, j): i * cols + j for i in range(rows) for j in range(cols)}
    # Pieces between neighbouring junctions, keyed by (street, k): row street i piece j..j+1.
    present: dict[tuple[str, int, int], bool] = {}
    for i in range(rows):
        for j in range(cols - 1):
            present[("r", i, j)] = True
    for j in range(cols):
        for i in range(rows - 1):
            present[("c", j, i)] = True
    # Outward stubs of rim junctions.
    stubs: dict[tuple[int, int], list[str]] = {}
    for i, j in nid:
        out = []
        if j == 0:
            out.append("W")
        if j == cols - 1:
            out.append("E")
        if i == 0:
            out.append("S")
        if i == rows - 1:
            out.append("N")
        stubs[(i, j)] = [d for d in out if rng.random() < 0.75]

    def degree(i: int, j: int) -> int:
        deg = len(stubs[(i, j)])
        deg += present.get(("r", i, j - 1), False) + present.get(("r", i, j), False)
        deg += present.get(("c", j, i - 1), False) + present.get(("c", j, i), False)
        return deg

    # Every junction needs degree >= 3: add missing stubs where the rim allows.
    for i, j in nid:
        allowed = [
            d
            for d, ok in (("W", j == 0), ("E", j == cols - 1), ("S", i == 0), ("N", i == rows - 1))
            if ok
        ]
        for d in rng.permutation(allowed):
            if degree(i, j) >= 3:
                break
            if d not in stubs[(i, j)]:
                stubs[(i, j)].append(str(d))
    # Drop some inner pieces (4-way -> T) while both ends keep degree >= 3.
    for key in list(present):
        kind, a, k = key
        ends = [(a, k), (a, k + 1)] if kind == "r" else [(k, a), (k + 1, a)]
        if rng.random() < 0.22:
            present[key] = False
            if min(degree(*e) for e in ends) < 3:
                present[key] = True
    for i, j in nid:
        assert degree(i, j) >= 3, (i, j)

    nodes = [pos[i, j] for i in range(rows) for j in range(cols)]
    inside = [True] * len(nodes)
    edges: list[Edge] = []
    street_is_row: list[bool] = []
    up = np.array([lean, 1.0]) / np.hypot(lean, 1.0)  # the columns' direction
    direction = {"W": (-1.0, 0.0), "E": (1.0, 0.0), "S": tuple(-up), "N": tuple(up)}

    def add_street(cells: list[tuple[int, int]], is_row: bool, lo: str, hi: str) -> None:
        """One street along `cells`, split into runs of present pieces, stubs at both rims."""
        street = len(street_is_row)
        street_is_row.append(is_row)
        runs: list[list[tuple[int, int]]] = [[cells[0]]]
        for c0, c1 in zip(cells[:-1], cells[1:], strict=True):
            key = ("r", c0[0], c0[1]) if is_row else ("c", c0[1], c0[0])
            if present[key]:
                runs[-1].append(c1)
            else:
                runs.append([c1])
        for r, run in enumerate(runs):
            pts = [pos[c] for c in run]
            ids = [nid[c] for c in run]
            ends = []
            if r == 0 and lo in stubs[run[0]]:
                ends.append("lo")
            if r == len(runs) - 1 and hi in stubs[run[-1]]:
                ends.append("hi")
            if len(pts) < 2 and not ends:
                continue
            for side in ends:
                anchor = pts[0] if side == "lo" else pts[-1]
                d = np.array(direction[lo if side == "lo" else hi])
                # Far enough to leave the box on that side.
                reach = {
                    "W": anchor[0] - x0,
                    "E": x1 - anchor[0],
                    "S": anchor[1] - y0,
                    "N": y1 - anchor[1],
                }[lo if side == "lo" else hi]
                # (along a leaning column, reaching the box takes 1 / cos(shear) more)
                stub = anchor + d * ((reach + STUB_EXTRA_M) / max(abs(d[0]), abs(d[1])))
                nodes.append(stub)
                inside.append(False)
                if side == "lo":
                    pts.insert(0, stub)
                    ids.insert(0, len(nodes) - 1)
                else:
                    pts.append(stub)
                    ids.append(len(nodes) - 1)
            # Bulges between junctions bend streets (S-curves, arcs) while the spline still
            # passes through every junction.
            ctrl, is_node = [pts[0]], [True]
            for p, q in zip(pts[:-1], pts[1:], strict=True):
                d = q - p
                nrm = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-9)
                ctrl.append((p + q) / 2 + nrm * rng.uniform(-1, 1) * bend * np.linalg.norm(d))
                ctrl += [q]
                is_node += [False, True]
            dense, idx = _spline_polyline(np.array(ctrl))
            idx = idx[np.array(is_node)]
            for k in range(len(ids) - 1):
                edges.append(
                    Edge(ids[k], ids[k + 1], street, dense[idx[k] : idx[k + 1] + 1].copy())
                )

    for i in range(rows):
        add_street([(i, j) for j in range(cols)], True, "W", "E")
    for j in range(cols):
        add_street([(i, j) for i in range(rows)], False, "S", "N")
    return Layout(
        nodes=np.array(nodes),
        inside=np.array(inside),
        edges=tuple(edges),
        streets=len(street_is_row),
        street_is_row=tuple(street_is_row),
        box_m=(float(x0), float(y0), float(x1), float(y1)),
    )
