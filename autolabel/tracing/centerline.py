"""Divider centerlines from thin instance masks ("RemoveLoop" of Algorithm 2, done robustly).

The paper traces the thin divider mask into a closed loop and removes the loop to get the
centerline. Splitting the loop at its farthest point pair fails on hairpins, and any method that
needs ONE connected region fails on predicted masks broken into fragments (REFERENCE.md 7). So:
thin each 8-connected fragment to its skeleton (skimage `thin`: unlike `skeletonize` it keeps
the ends of 4-connected staircase lines, which `skeletonize` eats from one end), take the longest geodesic path through its skeleton, and
chain the fragment paths by nearest endpoints. Closed skeleton loops (a ring-shaped divider) are
walked all the way round instead of being cut at a farthest pair.

Coordinates: continuous pixel coordinates (u = column, v = row), pixel corners on integers, so the
centre of pixel (r, c) is (c + 0.5, r + 0.5) (autolabel/grid.py).
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from skimage.morphology import thin


@njit(cache=True)
def _neighbour_csr(index: np.ndarray, rc: np.ndarray):
    """CSR arrays (indptr, indices, data) of the 8-neighbour graph of skeleton pixels.

    index [H, W] int64: node index of each skeleton pixel, -1 elsewhere; rc [P, 2]: the nodes'
    (row, col) in scan order. Each row lists its neighbours in row-major order, which is scan
    order too, i.e. sorted by node index (scipy's canonical CSR)."""
    h, w = index.shape
    n = len(rc)
    indptr = np.zeros(n + 1, np.int64)
    indices = np.empty(8 * n, np.int32)
    data = np.empty(8 * n, np.float64)
    diag = np.sqrt(2.0)
    k = 0
    for i in range(n):
        r, c = rc[i, 0], rc[i, 1]
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if dr == 0 and dc == 0:
                    continue
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and index[rr, cc] >= 0:
                    indices[k] = index[rr, cc]
                    data[k] = diag if dr != 0 and dc != 0 else 1.0
                    k += 1
        indptr[i + 1] = k
    return indptr, indices[:k], data[:k]


def _skeleton_graph(skel: np.ndarray) -> tuple[np.ndarray, csr_matrix]:
    """Skeleton pixels [P, 2] (row, col) and their 8-neighbour graph weighted by step length
    (symmetric, so scipy's directed Dijkstra on it is the undirected one, without the cost of
    symmetrising it on every call)."""
    rc = np.argwhere(skel)
    index = np.full(skel.shape, -1, dtype=np.int64)
    index[rc[:, 0], rc[:, 1]] = np.arange(len(rc))
    indptr, indices, data = _neighbour_csr(index, rc)
    n = len(rc)
    return rc, csr_matrix((data, indices, indptr), shape=(n, n))


def _farthest(graph, start: int) -> tuple[int, np.ndarray, np.ndarray]:
    """The node farthest (geodesically) from `start`, with the distances and predecessors."""
    dist, pred = dijkstra(graph, directed=True, indices=start, return_predecessors=True)
    return int(np.argmax(np.where(np.isfinite(dist), dist, -1.0))), dist, pred


def _walk(pred: np.ndarray, end: int) -> list[int]:
    path = [end]
    while pred[path[-1]] >= 0:
        path.append(int(pred[path[-1]]))
    return path[::-1]


def _longest_path(rc: np.ndarray, graph) -> np.ndarray:
    """Indices of the longest geodesic path of a connected skeleton (double sweep)."""
    if len(rc) == 1:
        return np.array([0])
    a, _, _ = _farthest(graph, 0)
    b, _, pred = _farthest(graph, a)
    return np.asarray(_walk(pred, b))


def _endpoint_count(skel: np.ndarray) -> int:
    nb = cv2.filter2D(
        skel.astype(np.uint8), -1, np.ones((3, 3), np.float32), borderType=cv2.BORDER_CONSTANT
    )
    return int(np.count_nonzero(skel & (nb == 2)))  # itself + exactly one neighbour


def _loop_path(rc: np.ndarray, graph) -> np.ndarray | None:
    """A closed walk round a skeleton with no endpoints: take pixel 0 out, then the longest
    path between two of its former neighbours goes all the way round; close it through pixel 0.
    None when that path is too short to be a loop."""
    csr = graph.tocsr()
    nbrs = csr[0].indices
    if len(nbrs) < 2:
        return None
    cut = csr.tolil()
    cut[0, :] = 0
    cut[:, 0] = 0
    cut = cut.tocsr()
    best = None
    for a in nbrs:
        dist, pred = dijkstra(cut, directed=False, indices=int(a), return_predecessors=True)
        for b in nbrs:
            if b != a and np.isfinite(dist[b]) and (best is None or dist[b] > best[0]):
                best = (dist[b], _walk(pred, int(b)))
    if best is None or best[0] < 4:
        return None
    return np.asarray([0, *best[1], 0])


def _fragment_path_px(skel: np.ndarray, min_branch_px: float = 0.0) -> list[np.ndarray]:
    """Centre coordinates [N, 2] (u, v) of the longest path (or closed loop) of one fragment,
    or (with `min_branch_px` > 0, when its skeleton branches) of its straight-through lines
    (_branch_lines), longest first."""
    rc, graph = _skeleton_graph(skel)
    order = None
    if len(rc) > 8 and _endpoint_count(skel) == 0:
        order = _loop_path(rc, graph)
    if order is None:
        order = _longest_path(rc, graph)
    lines = [rc[np.asarray(order)].astype(np.float64)]
    if min_branch_px > 0:
        branched = _branch_lines(rc, graph, min_branch_px)
        if branched:
            first, *more = sorted(branched, key=lambda p: -polyline_length_px(p))
            lines = [first] + [p for p in more if polyline_length_px(p) >= min_branch_px]
    return [np.stack([p[:, 1] + 0.5, p[:, 0] + 0.5], axis=1) for p in lines]


def _branch_lines(rc: np.ndarray, graph, min_branch_px: float) -> list[np.ndarray] | None:
    """A branching skeleton as straight-through lines ([N, 2] (row, col) pixel indices, float),
    or None when it does not branch. The skeleton is cut at its junctions (clusters of pixels
    with 3+ neighbours) into edges; an edge with a free end shorter than `min_branch_px` is a
    spur and dropped; at each junction the edges are paired by how straight they continue one
    another (cos < -0.7, most opposite first), and paired edges are followed through it into
    one line."""
    degree = np.diff(graph.indptr)
    junction = degree >= 3
    if not junction.any():
        return None
    jn = np.flatnonzero(junction)
    _, jcomp = connected_components(graph[jn][:, jn], directed=False)
    cluster = np.full(len(rc), -1)
    cluster[jn] = jcomp
    rest = np.flatnonzero(~junction)
    n_edges, ecomp = connected_components(graph[rest][:, rest], directed=False)
    edges = []  # (node path, cluster at its start or -1, cluster at its end or -1)
    for k in range(n_edges):
        nodes = rest[ecomp == k]
        path = nodes[_longest_path(rc[nodes], graph[nodes][:, nodes])]
        ends = []
        for end in (path[0], path[-1]):
            nb = graph.indices[graph.indptr[end] : graph.indptr[end + 1]]
            hit = cluster[nb][cluster[nb] >= 0]
            ends.append(int(hit[0]) if len(hit) else -1)
        length = float(np.hypot(*np.diff(rc[path], axis=0).T).sum()) if len(path) > 1 else 0.0
        if min(ends) < 0 and length < min_branch_px:
            continue  # a spur
        edges.append((path, ends[0], ends[1], length))
    # an X thins into two forks joined by an edge as long as the lines overlap: an edge
    # between two junctions shorter than the branch length is part of one junction (so two
    # lines crossing at a shallow angle, which overlap for longer, are not told apart)
    root = list(range(int(jcomp.max()) + 1))

    def find(c: int) -> int:
        while root[c] != c:
            root[c] = root[root[c]]
            c = root[c]
        return c

    members = {c: [rc[jn[jcomp == c]]] for c in range(len(root))}
    for path, a, b, length in edges:
        if a >= 0 and b >= 0 and length < min_branch_px:
            ra, rb = find(a), find(b)
            if ra != rb:
                root[ra] = rb
                members[rb] += members.pop(ra)
            members[rb].append(rc[path])
    edges = [
        (path, find(a) if a >= 0 else -1, find(b) if b >= 0 else -1)
        for path, a, b, length in edges
        if not (a >= 0 and b >= 0 and length < min_branch_px)
    ]
    centre = {c: np.concatenate(m).mean(axis=0) for c, m in members.items()}

    def leaving(e: int, at_start: bool) -> np.ndarray:
        """The edge's direction away from its junction, over its first 8 px."""
        path = edges[e][0] if at_start else edges[e][0][::-1]
        return (rc[path[min(8, len(path) - 1)]] - rc[path[0]]).astype(np.float64)

    partner: dict[tuple[int, bool], tuple[int, bool]] = {}
    for c in centre:
        ends = [
            (e, s) for e in range(len(edges)) for s in (True, False) if edges[e][1 if s else 2] == c
        ]
        pairs = []
        for i in range(len(ends)):
            for j in range(i + 1, len(ends)):
                u, v = leaving(*ends[i]), leaving(*ends[j])
                cos = float(u @ v) / max(float(np.hypot(*u) * np.hypot(*v)), 1e-9)
                if cos < -0.7 and ends[i][0] != ends[j][0]:
                    pairs.append((cos, ends[i], ends[j]))
        for _, x, y in sorted(pairs):
            if x not in partner and y not in partner:
                partner[x], partner[y] = y, x
    lines, used = [], set()
    for e in range(len(edges)):
        if e in used:
            continue
        used.add(e)
        line = [rc[edges[e][0]].astype(np.float64)]
        for forward in (True, False):  # grow from the edge's end, then from its start
            cur = (e, not forward)
            while cur in partner and partner[cur][0] not in used:
                nxt, at_start = partner[cur]
                used.add(nxt)
                path = rc[edges[nxt][0] if at_start else edges[nxt][0][::-1]].astype(np.float64)
                through = centre[edges[nxt][1 if at_start else 2]][None]
                line = line + [through, path] if forward else [path[::-1], through] + line
                cur = (nxt, not at_start)
            # a line ending at a junction reaches its centre (a fork's stem meets the line)
            e_end, at_start = cur
            c = edges[e_end][1 if at_start else 2]
            if c >= 0:
                line = line + [centre[c][None]] if forward else [centre[c][None]] + line
        lines.append(np.concatenate(line))
    return lines


def _extend_ends(path: np.ndarray, sub: np.ndarray, step_px: float = 0.25) -> np.ndarray:
    """Skeletonization stops short of a thick line's end (about its half width). Move each end
    along its tangent to where the mask ends, minus the local half width (a round cap's radius),
    so thick and thin strokes end where they were drawn."""
    edt = cv2.distanceTransform(
        np.pad(sub, 1).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE
    )[1:-1, 1:-1]
    h, w = sub.shape
    out = path.copy()
    for end, inner in ((0, min(4, len(path) - 1)), (-1, max(len(path) - 5, 0))):
        tangent = path[end] - path[inner]
        norm = float(np.hypot(*tangent))
        if norm == 0:
            continue
        tangent /= norm
        reach = 0.0
        while True:
            q = path[end] + (reach + step_px) * tangent
            c, r = int(np.floor(q[0])), int(np.floor(q[1]))
            if not (0 <= r < h and 0 <= c < w and sub[r, c]):
                break
            reach += step_px
        r0, c0 = int(np.floor(path[end][1])), int(np.floor(path[end][0]))
        half = float(edt[r0, c0]) - 0.5  # pixel-centre distance to background -> to its edge
        out[end] = path[end] + max(0.0, reach + 0.5 * step_px - half) * tangent
    return out


def _crosses(barrier: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the straight segment from a to b ((u, v) pixel coordinates) touches a True
    pixel of `barrier` [H, W]."""
    n = int(np.ceil(np.hypot(*(b - a)) * 2)) + 2
    uv = a + (b - a) * np.linspace(0.0, 1.0, n)[:, None]
    h, w = barrier.shape
    c = np.clip(np.floor(uv[:, 0]).astype(int), 0, w - 1)
    r = np.clip(np.floor(uv[:, 1]).astype(int), 0, h - 1)
    return bool(barrier[r, c].any())


def _chain(
    paths: list[np.ndarray],
    max_gap_px: float = np.inf,
    barrier: np.ndarray | None = None,
    min_branch_px: float = 0.0,
) -> list[np.ndarray]:
    """Join open paths into chains: starting from the longest path, repeatedly attach the path
    whose end is nearest to either end of the chain (flipping it as needed) while that gap is
    at most `max_gap_px` and its straight bridge touches no `barrier` pixel. The paths left
    over start new chains. Longest chain first."""
    paths = sorted(paths, key=lambda p: -polyline_length_px(p))
    chains = []
    while paths:
        chain = paths.pop(0)
        while paths:
            best = None
            for i, p in enumerate(paths):
                for at_head in (False, True):
                    end = chain[0] if at_head else chain[-1]
                    for flip in (False, True):
                        q = p[::-1] if flip else p
                        d = (
                            float(np.hypot(*(q[-1] - end)))
                            if at_head
                            else float(np.hypot(*(q[0] - end)))
                        )
                        if best is None or d < best[0]:
                            best = (d, i, at_head, q)
            d, i, at_head, q = best
            if barrier is not None and _crosses(
                barrier, chain[0] if at_head else chain[-1], q[-1] if at_head else q[0]
            ):
                break
            if d > max_gap_px:
                break
            paths.pop(i)
            chain = np.vstack([q, chain]) if at_head else np.vstack([chain, q])
        chains.append(chain)
    return sorted(chains, key=lambda c: -polyline_length_px(c))


def ends_meet(p: np.ndarray) -> bool:
    """np.allclose(p[0], p[-1]) for a polyline [N, 2] (same tolerances: |a - b| <= 1e-8 +
    1e-5 |b| per coordinate), without numpy's per-call overhead (it is asked thousands of
    times a frame)."""
    a0, a1 = float(p[0, 0]), float(p[0, 1])
    b0, b1 = float(p[-1, 0]), float(p[-1, 1])
    return abs(a0 - b0) <= 1e-8 + 1e-5 * abs(b0) and abs(a1 - b1) <= 1e-8 + 1e-5 * abs(b1)


def polyline_length_px(p: np.ndarray) -> float:
    """Length of a polyline [N, 2] (its units: here pixels)."""
    return float(np.hypot(*np.diff(p, axis=0).T).sum()) if len(p) > 1 else 0.0


def _smooth(p: np.ndarray, passes: int) -> np.ndarray:
    """Moving average over 3 points, ends fixed: takes the 8-neighbour staircase off the path."""
    if len(p) < 3:
        return p
    closed = len(p) > 3 and ends_meet(p)
    q = p.copy()
    for _ in range(passes):
        if closed:
            ring = q[:-1]
            ring = (np.roll(ring, 1, axis=0) + 2 * ring + np.roll(ring, -1, axis=0)) / 4
            q = np.vstack([ring, ring[:1]])
        else:
            q[1:-1] = (q[:-2] + 2 * q[1:-1] + q[2:]) / 4
    return q


def _extend_to_border(p: np.ndarray, mask: np.ndarray, reach_px: float = 2.0) -> np.ndarray:
    """A line whose mask runs into the image edge is cut by the patch edge there (the clipped GT
    polyline ends on the edge): an end within `reach_px` of an edge, with mask pixels on that
    edge's row / column near it, is moved onto the edge."""
    h, w = mask.shape
    p = p.copy()
    for i in (0, -1):
        u, v = p[i]
        r0, r1 = int(max(v - reach_px - 1, 0)), int(min(v + reach_px + 1, h))
        c0, c1 = int(max(u - reach_px - 1, 0)), int(min(u + reach_px + 1, w))
        if u < reach_px and mask[r0:r1, 0].any():
            p[i, 0] = 0.0
        elif u > w - reach_px and mask[r0:r1, w - 1].any():
            p[i, 0] = float(w)
        if v < reach_px and mask[0, c0:c1].any():
            p[i, 1] = 0.0
        elif v > h - reach_px and mask[h - 1, c0:c1].any():
            p[i, 1] = float(h)
    return p


def mask_centerline_px(
    mask: np.ndarray, *, min_fragment_px: int = 3, smooth_passes: int = 2, simplify_px: float = 0.1
) -> np.ndarray | None:
    """The centerline of a thin (possibly fragmented) mask, all fragments chained into one.

    mask: bool [H, W]. Fragments (8-connected) of fewer than `min_fragment_px` pixels are noise
    and dropped unless nothing else is left. Returns [N, 2] (u, v) pixel coordinates, N >= 2, or
    None for an empty mask. A closed loop comes back with its first point repeated at the end.
    """
    lines = mask_centerlines_px(
        mask, min_fragment_px=min_fragment_px, smooth_passes=smooth_passes, simplify_px=simplify_px
    )
    return lines[0] if lines else None


def mask_centerlines_px(
    mask: np.ndarray,
    *,
    min_fragment_px: int = 3,
    smooth_passes: int = 2,
    simplify_px: float = 0.1,
    max_gap_px: float = np.inf,
    barrier: np.ndarray | None = None,
    min_branch_px: float = 0.0,
) -> list[np.ndarray]:
    """The centerlines of a thin (possibly fragmented) mask, longest first: its fragments
    chained end to end across gaps of at most `max_gap_px` (every gap by default: one line),
    never across a `barrier` (bool [H, W]; its pixels are also taken out of the mask).

    A predicted divider mask that runs through a pedestrian crossing, or covers two lanes'
    lines, would otherwise come back as one polyline bridging both pieces, which matches
    neither GT divider (GT dividers end at crossings). Same conventions as
    mask_centerline_px; an empty mask gives [].

    With `min_branch_px` > 0 a fragment's skeleton is also split where it branches: each
    branch at least that long is a line of its own, not chained (dividers that cross or fork,
    melted into one mask by multi-frame fusion).
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"mask must be [H, W], got shape {mask.shape}")
    if barrier is not None:
        mask = mask & ~barrier
    if not mask.any():
        return []
    # label the mask's bounding box only (+ a 1-px margin: every fragment's crop below fits)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    oy, ox = max(int(rows[0]) - 1, 0), max(int(cols[0]) - 1, 0)
    box = mask[oy : int(rows[-1]) + 2, ox : int(cols[-1]) + 2]
    n, labels, stats, _ = cv2.connectedComponentsWithStats(box.astype(np.uint8), connectivity=8)
    keep = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= min_fragment_px]
    if not keep:
        keep = [int(np.argmax(stats[1:, cv2.CC_STAT_AREA])) + 1]
    paths = []
    branches = []
    for i in keep:
        x, y, w, h = stats[i, :4]
        # crop with a 1-px margin: thinning and the graph cost O(box), not O(frame)
        y0, x0 = max(y - 1, 0), max(x - 1, 0)
        sub = labels[y0 : y + h + 1, x0 : x + w + 1] == i
        y0, x0 = y0 + oy, x0 + ox
        skel = thin(sub)
        if not skel.any():
            skel = sub
        path, *more = _fragment_path_px(skel, min_branch_px)
        if len(path) > 1 and not ends_meet(path):
            path = _extend_ends(path, sub)
        paths.append(path + np.array([x0, y0], dtype=np.float64))
        branches += [b + np.array([x0, y0], dtype=np.float64) for b in more]
    if len(paths) == 1:
        chains = paths
    else:
        # a closed loop is only a loop when it is the whole instance; chained, it is a path
        paths = [p[:-1] if len(p) > 3 and ends_meet(p) else p for p in paths]
        chains = _chain(paths, max_gap_px, barrier)
    return [_finish_line(line, mask, smooth_passes, simplify_px) for line in chains + branches]


def _finish_line(
    line: np.ndarray, mask: np.ndarray, smooth_passes: int, simplify_px: float
) -> np.ndarray:
    """A chained centre path -> the output polyline: a dot gets a pixel's extent, the path is
    smoothed, its ends snapped onto the patch edge where the mask runs into it, simplified."""
    if len(line) == 1:
        # a dot: a zero-length divider is still a divider (one pixel wide), give it that extent
        line = np.vstack([line[0] - [0.5, 0.0], line[0] + [0.5, 0.0]])
    line = _smooth(line, smooth_passes)
    snapped = _extend_to_border(line, mask)
    # a line a pixel or two long near a corner can snap both ends onto one edge point; a
    # zero-length polyline has an empty buffer and matches nothing (MapTR's pre-filter)
    if polyline_length_px(snapped) >= 0.5:
        line = snapped
    return simplify_polyline(line, simplify_px)


def simplify_polyline(p: np.ndarray, tolerance: float) -> np.ndarray:
    """Douglas-Peucker on an open (or closed, first == last) polyline [N, 2]; ends kept."""
    if tolerance <= 0 or len(p) < 3:
        return p
    if ends_meet(p) and len(p) > 3:
        # cv2's DP needs distinct ends on a closed path: split at the farthest vertex, join back
        k = int(np.argmax(np.hypot(*(p - p[0]).T)))
        a = simplify_polyline(p[: k + 1], tolerance)
        b = simplify_polyline(p[k:], tolerance)
        return np.vstack([a, b[1:]])
    out = cv2.approxPolyDP(p.astype(np.float32).reshape(-1, 1, 2), tolerance, closed=False)
    out = out.reshape(-1, 2).astype(np.float64)
    # keep the exact float64 ends (approxPolyDP returns them, rounded to float32)
    out[0], out[-1] = p[0], p[-1]
    return out
