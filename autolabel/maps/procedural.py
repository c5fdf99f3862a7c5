"""Seeded procedural road worlds: varied, plausible street layouts for training (DESIGN.md
protocol 3: train on generated maps, evaluate on real cities).

What varies by seed (so a model cannot learn one pattern): the network (1-3 x 2-4 junctions,
straight and curved streets, 4-way and T-junctions), per street the cross-section (1-3 lanes per
direction or one-way, lane width 2.9-3.7 m, centre line double solid / dashed / painted median /
raised median with curbs / unmarked, parking lanes with parked cars, edge lines), per approach
crosswalks (zebra, two transverse lines or ladder), stop lines, turn bays and lane additions
(lane-count changes), mid-block crossings; per world the curb-return radius, dash pattern, line
width, sidewalk width, paint wear, ground slope; obstacles (parked cars, poles, trees, buildings).
The named styles (`urban:SEED`, `skewed:SEED`, ...) and the street changes each makes live in
`procedural_styles.py`.

The GT follows the AV2 conventions of the real readers: divider = every painted longitudinal
line (one per line, dashed or not), boundary = the curbs, i.e. the outline of the drivable area
(carriageways united, concave corners closed with the curb-return radius, raised medians cut
out), ped_crossing = the crossing polygons.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon, box

from autolabel.elements import GeoOrigin, MapElement, VectorMap
from autolabel.grid import BOUNDARY, DIVIDER, PED_CROSSING
from autolabel.maps.geometry import clip_lines, outline_polylines
from autolabel.maps.paint import crossing_stripes, line_paint, with_wear
from autolabel.maps.procedural_layout import Layout, grid_layout
from autolabel.maps.procedural_road import RoadProfile, RoadSpec, build_profile, ramp
from autolabel.maps.procedural_styles import (
    SKEW_DEG,
    STYLES,
    MapStyle,
    with_bike_lanes,
    with_raised_splits,
    with_unmarked_lanes,
    with_wide_lanes,
)
from autolabel.world import Obstacle, Surface, World

Interval = tuple[float, float]


@dataclass(frozen=True)
class WorldStyle:
    """The per-world knobs, drawn once per seed."""

    lane_width_m: float
    curb_radius_m: float
    dash_m: float
    gap_m: float
    line_width_m: float
    crosswalk_p: float
    crosswalk_width_m: float
    crosswalk_style: str  # zebra | lines | ladder
    stripe_m: float
    stop_line_p: float
    bay_p: float
    addition_p: float
    midblock_p: float
    parking_occupancy: float
    sidewalk_m: float
    curb_height_m: float
    max_wear: float
    building_p: float


def sample_style(rng: np.random.Generator) -> WorldStyle:
    dash, gap = [(3.0, 9.0), (3.0, 6.0), (6.0, 12.0), (4.5, 7.5)][int(rng.integers(4))]
    return WorldStyle(
        lane_width_m=float(rng.uniform(2.9, 3.7)),
        curb_radius_m=float(rng.uniform(3.0, 12.0)),
        dash_m=dash,
        gap_m=gap,
        line_width_m=float(rng.uniform(0.1, 0.2)),
        crosswalk_p=float(rng.uniform(0.3, 1.0)),
        crosswalk_width_m=float(rng.uniform(2.5, 5.0)),
        crosswalk_style=str(rng.choice(["zebra", "zebra", "lines", "ladder"])),
        stripe_m=float(rng.uniform(0.4, 0.6)),
        stop_line_p=float(rng.uniform(0.3, 1.0)),
        bay_p=float(rng.uniform(0.0, 0.4)),
        addition_p=float(rng.uniform(0.0, 0.3)),
        midblock_p=float(rng.uniform(0.0, 0.3)),
        parking_occupancy=float(rng.uniform(0.2, 0.9)),
        sidewalk_m=float(rng.uniform(1.5, 5.0)),
        curb_height_m=float(rng.uniform(0.1, 0.2)),
        max_wear=float(rng.uniform(0.2, 0.9)),
        building_p=float(rng.uniform(0.3, 0.9)),
    )


# Street kinds and their shares: arterial, collector, local, one-way.
STREET_KINDS = ("arterial", "collector", "local", "oneway")
STREET_SHARES = {"default": (0.25, 0.35, 0.28, 0.12), "urban": (0.5, 0.35, 0.05, 0.1)}


def sample_spec(rng: np.random.Generator, style: WorldStyle, *, urban: bool = False) -> RoadSpec:
    """A street cross-section: arterial, collector, local or one-way (mostly the first two
    downtown)."""
    kind = rng.choice(STREET_KINDS, p=STREET_SHARES["urban" if urban else "default"])
    w = style.lane_width_m * rng.uniform(0.95, 1.05)
    parking = rng.random() < (0.15 if kind == "arterial" else 0.45)
    common = dict(
        lane_width_m=float(w),
        parking_width_m=float(rng.uniform(2.1, 2.6)),
        parking_line=bool(rng.random() < 0.7),
        sidewalk_m=style.sidewalk_m,
    )
    if kind == "oneway":
        return RoadSpec(
            lanes_fwd=int(rng.integers(1, 4)),
            lanes_bwd=0,
            centre="none",
            parking_right=parking,
            parking_left=bool(parking and rng.random() < 0.5),
            edge_lines=bool(not parking and rng.random() < 0.5),
            **common,
        )
    if kind == "arterial":
        n = int(rng.integers(2, 4))
        centre = str(rng.choice(["raised", "painted", "double_yellow"], p=[0.45, 0.25, 0.3]))
        width = float(rng.uniform(1.5, 5.0)) if centre == "raised" else float(rng.uniform(1.0, 3.0))
        return RoadSpec(
            lanes_fwd=n,
            lanes_bwd=n,
            centre=centre,
            median_width_m=width,  # type: ignore[arg-type]
            parking_right=parking,
            parking_left=parking,
            edge_lines=bool(rng.random() < 0.3),
            **common,
        )
    if kind == "collector":
        nf = int(rng.integers(1, 3))
        nb = nf if rng.random() < 0.8 else max(1, 3 - nf)
        centre = str(
            rng.choice(
                ["double_yellow", "dashed_yellow", "painted", "raised"], p=[0.45, 0.25, 0.15, 0.15]
            )
        )
        width = float(rng.uniform(1.2, 3.0))
        return RoadSpec(
            lanes_fwd=nf,
            lanes_bwd=nb,
            centre=centre,
            median_width_m=width,  # type: ignore[arg-type]
            parking_right=parking,
            parking_left=bool(parking and rng.random() < 0.7),
            edge_lines=bool(not parking and rng.random() < 0.3),
            **common,
        )
    centre = str(rng.choice(["dashed_yellow", "double_yellow", "none"], p=[0.4, 0.2, 0.4]))
    return RoadSpec(
        lanes_fwd=1,
        lanes_bwd=1,
        centre=centre,  # type: ignore[arg-type]
        parking_right=parking,
        parking_left=parking,
        edge_lines=False,
        **common,
    )


def _spec_half_width(spec: RoadSpec, *, bays: bool = True) -> float:
    """A conservative half-width (one extra lane for a bay, when there may be bays) for
    junction clearances."""
    n = max(spec.lanes_fwd, spec.lanes_bwd) + int(bays)
    park = max(spec.side_width_m(right=True), spec.side_width_m(right=False))
    if spec.lanes_bwd == 0:
        return (n * spec.lane_width_m + park * 2) / 2
    return spec.median_half_m + n * spec.lane_width_m + park


def _subtract(intervals: list[Interval], gaps: list[Interval]) -> list[Interval]:
    out = intervals
    for g0, g1 in gaps:
        nxt = []
        for a, b in out:
            if g1 <= a or g0 >= b:
                nxt.append((a, b))
                continue
            if g0 > a:
                nxt.append((a, g0))
            if g1 < b:
                nxt.append((g1, b))
        out = nxt
    return [(a, b) for a, b in out if b - a > 0.5]


def _where(mask: np.ndarray, s: np.ndarray) -> list[Interval]:
    """Runs of True samples of `mask` as [s0, s1] intervals."""
    out = []
    idx = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    for a, b in zip(idx[::2], idx[1::2], strict=True):
        out.append((float(s[a]), float(s[b - 1])))
    return out


def _intersect(a: list[Interval], b: list[Interval]) -> list[Interval]:
    out = []
    for a0, a1 in a:
        for b0, b1 in b:
            lo, hi = max(a0, b0), min(a1, b1)
            if hi - lo > 0.5:
                out.append((lo, hi))
    return out


@dataclass(frozen=True, eq=False)
class _Road:
    """An edge of the layout with its profile and the stations along it."""

    index: int
    a: int
    b: int
    prof: RoadProfile
    clear_a: float  # junction box edge (0 at an open end)
    clear_b: float
    lines_from: float  # painted lines run in [lines_from, L - lines_to]
    lines_to: float
    crossings: tuple[Interval, ...]  # station extent of each crossing (a sheared one included)
    gaps: tuple[Interval, ...]  # no longitudinal paint here (crossings)
    shears: tuple[float, ...]  # per crossing: station shift per metre of lateral offset (0: square)
    base_fwd: int
    base_bwd: int
    bay_fwd: bool
    bay_bwd: bool


def _clearance(
    layout: Layout, specs: list[RoadSpec], e_idx: int, node: int, style: WorldStyle
) -> float:
    """How far from the junction centre this road's own geometry starts (curb returns end)."""
    if not layout.inside[node]:
        return 0.0
    e = layout.edges[e_idx]
    tan = _end_tangent(e.points, at_start=e.a == node)
    need = 0.0
    for k, other in enumerate(layout.edges):
        if k == e_idx or node not in (other.a, other.b):
            continue
        t2 = _end_tangent(other.points, at_start=other.a == node)
        sin = abs(tan[0] * t2[1] - tan[1] * t2[0])
        if sin < 0.3:  # the same street continuing straight on: its width is ours
            continue
        half = _spec_half_width(specs[layout.edges[k].street], bays=style.bay_p > 0)
        need = max(need, half / max(sin, 0.5))
    return need + style.curb_radius_m + 1.0


def _cross_street_shear(layout: Layout, e_idx: int, node: int) -> float:
    """Station shift per metre of lateral offset that lays a crossing of this road along the
    street it meets at `node` (its walking edges parallel to that street's curbs): 0 at a
    square junction or where only the same street goes on, capped at cot 40 degrees where
    the streets meet at a sharper angle."""
    if not layout.inside[node]:
        return 0.0
    e = layout.edges[e_idx]
    t = _end_tangent(e.points, at_start=e.a == node) * (1.0 if e.a == node else -1.0)
    n = np.array([-t[1], t[0]])  # the profile's left normal (t is the station direction)
    best, shear = 0.0, 0.0
    for k, other in enumerate(layout.edges):
        if k == e_idx or node not in (other.a, other.b):
            continue
        d = _end_tangent(other.points, at_start=other.a == node)
        along, across = float(d @ t), float(d @ n)
        if abs(across) > best:
            best, shear = abs(across), along / across if abs(across) > 1e-9 else 0.0
    if best < 0.3:  # no cross street, only the same street going on
        return 0.0
    cap = 1.0 / np.tan(np.radians(40.0))
    return float(np.clip(shear, -cap, cap))


def _end_tangent(points: np.ndarray, *, at_start: bool) -> np.ndarray:
    """Unit direction pointing AWAY from the node at that end."""
    p = points if at_start else points[::-1]
    k = min(len(p) - 1, 8)
    d = p[k] - p[0]
    return d / np.linalg.norm(d)


def _sheared_reach(
    prof: RoadProfile, start: float, shear: float, cw: float, *, toward_b: bool
) -> float:
    """How much further along the road a crossing of width `cw` from station `start` runs
    when sheared: |shear| x the widest curb-to-curb reach over its own extent (which that
    reach lengthens; 0 when square)."""
    span = prof.left_curb - prof.right_curb - 0.6  # the crossing's curb-to-curb reach
    w = 0.0
    for _ in range(8):
        ends = (start, start + (cw + w if toward_b else -(cw + w)))
        reach = np.interp(np.linspace(min(ends), max(ends), 33), prof.s, span)
        nxt = abs(shear) * float(reach.max())
        if nxt <= w:
            break
        w = nxt
    return w


def _junction_crossings(
    prof: RoadProfile, clear: tuple[float, float], shear: tuple[float, float], cw: float
) -> tuple[Interval, float, Interval, float]:
    """On `prof`, with the junction clearances and crossing shears at its ends a and b: the
    station extent of a crossing at end a and where the lines start after it, and the extent
    of one at end b and how far before the end the lines stop."""
    (ca, cb), (ka, kb), length = clear, shear, prof.length_m
    wa = _sheared_reach(prof, ca, ka, cw, toward_b=True)
    wb = _sheared_reach(prof, length - cb, kb, cw, toward_b=False)
    return (
        (ca, ca + cw + wa),
        ca + cw + wa + 1.0,
        (length - cb - cw - wb, length - cb),
        cb + cw + wb + 1.0,
    )


def _build_roads(
    layout: Layout,
    specs: list[RoadSpec],
    style: WorldStyle,
    rng: np.random.Generator,
    *,
    sheared_crossings: bool = False,
) -> list[_Road]:
    roads = []
    for idx, e in enumerate(layout.edges):
        spec = specs[e.street]
        base = build_profile(e.points, spec)
        s, length = base.s, base.length_m
        ca = _clearance(layout, specs, idx, e.a, style)
        cb = _clearance(layout, specs, idx, e.b, style)
        crossings: list[Interval] = []
        shears: list[float] = []
        cw = style.crosswalk_width_m
        la = ca
        lb = cb
        # A sheared crossing runs |shear| x (curb-to-curb width) further along the road.
        ka = _cross_street_shear(layout, idx, e.a) if sheared_crossings else 0.0
        kb = _cross_street_shear(layout, idx, e.b) if sheared_crossings else 0.0

        xa, la_x, xb, lb_x = _junction_crossings(base, (ca, cb), (ka, kb), cw)
        at_a = at_b = -1  # the junction crossings' places in `crossings`
        if layout.inside[e.a]:
            if rng.random() < style.crosswalk_p:
                at_a = len(crossings)
                crossings.append(xa)
                shears.append(ka)
                la = la_x
            else:
                la = ca + 0.5
        if layout.inside[e.b]:
            if rng.random() < style.crosswalk_p:
                at_b = len(crossings)
                crossings.append(xb)
                shears.append(kb)
                lb = lb_x
            else:
                lb = cb + 0.5
        usable = length - la - lb
        gaps = list(crossings)
        nf = np.full(len(s), float(spec.lanes_fwd))
        nb = np.full(len(s), float(spec.lanes_bwd))
        bay_f = bay_b = False
        both_inside = bool(layout.inside[e.a] and layout.inside[e.b])
        if both_inside and usable > 80 and rng.random() < style.midblock_p:
            sm = la + usable / 2 - cw / 2
            crossings.append((sm, sm + cw))
            shears.append(0.0)
            gaps.append((sm - 1.0, sm + cw + 1.0))
        elif usable > 90 and rng.random() < style.addition_p:
            sc = la + usable * rng.uniform(0.35, 0.65)
            nf += ramp(s, sc - 15.0, sc)  # a lane added on the right (a lane drop seen backwards)
        if usable > 60 and layout.inside[e.b] and rng.random() < style.bay_p:
            bay = rng.uniform(25.0, 45.0)
            nf += ramp(s, length - lb - bay - 15.0, length - lb - bay)
            bay_f = True
        if spec.lanes_bwd and usable > 60 and layout.inside[e.a] and rng.random() < style.bay_p:
            bay = rng.uniform(25.0, 45.0)
            nb += 1.0 - ramp(s, la + bay, la + bay + 15.0)
            bay_b = True
        prof = build_profile(e.points, spec, n_fwd=nf, n_bwd=nb)
        # A lane added or a bay widens the road at a sheared crossing: it reaches further.
        xa, la_x, xb, lb_x = _junction_crossings(prof, (ca, cb), (ka, kb), cw)
        if at_a >= 0:
            crossings[at_a] = gaps[at_a] = xa
            la = la_x
        if at_b >= 0:
            crossings[at_b] = gaps[at_b] = xb
            lb = lb_x
        roads.append(
            _Road(
                idx,
                e.a,
                e.b,
                prof,
                ca,
                cb,
                la,
                lb,
                tuple(crossings),
                tuple(gaps),
                tuple(shears),
                spec.lanes_fwd,
                spec.lanes_bwd,
                bay_f,
                bay_b,
            )
        )
    return roads


@dataclass(frozen=True)
class _Line:
    points: np.ndarray
    pattern: str
    double: bool = False


def _road_lines(r: _Road, style: WorldStyle) -> list[_Line]:
    """Every painted longitudinal line of one road (the divider GT and its paint)."""
    p, sp = r.prof, r.prof.spec
    span = _subtract([(r.lines_from, p.length_m - r.lines_to)], list(r.gaps))
    if not span:
        return []
    out: list[_Line] = []

    def add(offset: np.ndarray, where: list[Interval], pattern: str, double: bool = False) -> None:
        for s0, s1 in _intersect(span, where):
            pts = p.line(offset, s0, s1)
            if len(pts) >= 2:
                out.append(_Line(pts, pattern, double))

    full = [(0.0, p.length_m)]
    for k in range(1, int(np.ceil(p.n_fwd.max() - 1e-6)) if sp.lane_lines else 1):
        solid = k >= r.base_fwd and r.bay_fwd
        add(p.fwd_line(k), _where(p.n_fwd >= k + 1 - 1e-6, p.s), "solid" if solid else "dashed")
    for k in range(1, int(np.ceil(p.n_bwd.max() - 1e-6)) if sp.lane_lines else 1):
        solid = k >= r.base_bwd and r.bay_bwd
        add(p.bwd_line(k), _where(p.n_bwd >= k + 1 - 1e-6, p.s), "solid" if solid else "dashed")
    if sp.lanes_bwd:
        if sp.centre == "double_yellow":
            add(p.fwd_line(0), full, "solid", double=True)
        elif sp.centre == "dashed_yellow":
            add(p.fwd_line(0), full, "dashed")
        elif sp.centre == "painted" or (sp.centre == "raised" and sp.median_lines):
            add(p.fwd_line(0), full, "solid")
            add(p.bwd_line(0), full, "solid")
    if sp.bike_right:  # the bike lane's line; the parking line (if any) lies beyond it
        add(p.fwd_line(p.n_fwd), full, "solid")
    if sp.bike_left:
        add(p.bwd_line(p.n_bwd), full, "solid")
    if sp.parking_right and sp.parking_line:
        add(p.fwd_parking_edge(), full, "solid")
    if sp.parking_left and sp.parking_line:
        add(p.bwd_parking_edge(), full, "solid")
    if sp.edge_lines:
        if not sp.parking_right:
            add(p.right_curb + 0.3, full, "solid")
        if not sp.parking_left:
            add(p.left_curb - 0.3, full, "solid")
    return out


def _crossing(
    r: _Road, s0: float, s1: float, shear: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ring, edge at s0, edge at s1) of a crossing spanning curb to curb over the station
    extent [s0, s1]; a `shear` lays its walking edges along the cross street (a parallelogram:
    each curb's side starts shear x its lateral offset later, the whole inside the extent)."""
    p = r.prof
    o_r = p.right_curb + 0.3
    o_l = p.left_curb - 0.3
    if shear == 0.0:
        right = p.line(o_r, s0, s1)
        left = p.line(o_l, s0, s1)
    else:
        sm = (s0 + s1) / 2
        a, b = float(np.interp(sm, p.s, o_r)), float(np.interp(sm, p.s, o_l))
        base = min(shear * a, shear * b)
        width = s1 - s0 - abs(shear) * (b - a)  # the crossing's own width along the road
        ra, la = s0 + shear * a - base, s0 + shear * b - base
        right = p.line(a, ra, ra + width)
        left = p.line(b, la, la + width)
    ring = np.vstack([right, left[::-1]])
    e0 = np.stack([right[0], left[0]])
    e1 = np.stack([right[-1], left[-1]])
    return ring, e0, e1


def _stop_line(p: RoadProfile, s_m: float, inner: np.ndarray, outer: np.ndarray) -> list[Polygon]:
    """A 0.4 m stop line at station `s_m` between the lateral offsets `inner` and `outer` [N]."""
    seg = p.transverse(s_m, float(np.interp(s_m, p.s, inner)), float(np.interp(s_m, p.s, outer)))
    return line_paint(seg, width_m=0.4)


def _median(r: _Road) -> Polygon | None:
    p, sp = r.prof, r.prof.spec
    if sp.centre != "raised" or not sp.lanes_bwd:
        return None
    m = sp.median_half_m
    pieces = []
    # The round noses (radius m) must stay clear of the crossings: shrink every piece by m.
    for s0, s1 in _subtract([(r.lines_from + 1.0, p.length_m - r.lines_to - 1.0)], list(r.gaps)):
        s0, s1 = s0 + m, s1 - m
        if s1 - s0 > 2.0:
            axis = p.line(p.shift, s0, s1)
            pieces.append(LineString(axis).buffer(m, quad_segs=6))  # round noses
    return shapely.unary_union(pieces) if pieces else None


def _lanes(
    roads: list[_Road], layout: Layout
) -> tuple[list[np.ndarray], dict[int, tuple[int, ...]]]:
    """Lane centerlines per road and direction, plus junction connectors (the road graph)."""
    lanes: list[np.ndarray] = []
    # (road, direction, k) -> lane index; arrivals/departures per node.
    arrive: dict[int, list[tuple[int, int, int, int]]] = {}  # node -> (lane, road, dir, k)
    depart: dict[int, list[tuple[int, int, int, int]]] = {}
    for r in roads:
        p = r.prof
        span = (r.clear_a, p.length_m - r.clear_b)
        for direction, counts, line in ((1, p.n_fwd, p.fwd_line), (-1, p.n_bwd, p.bwd_line)):
            for k in range(int(np.ceil(counts.max() - 1e-6))):
                for s0, s1 in _intersect([span], _where(counts >= k + 1 - 1e-6, p.s)):
                    pts = p.line(line(k + 0.5), s0, s1)
                    if len(pts) < 2:
                        continue
                    if direction < 0:
                        pts = pts[::-1].copy()
                    i = len(lanes)
                    lanes.append(pts)
                    start_node, end_node = (r.a, r.b) if direction > 0 else (r.b, r.a)
                    at_start = (s0 <= span[0] + 1e-6) if direction > 0 else (s1 >= span[1] - 1e-6)
                    at_end = (s1 >= span[1] - 1e-6) if direction > 0 else (s0 <= span[0] + 1e-6)
                    if at_end:
                        arrive.setdefault(end_node, []).append((i, r.index, direction, k))
                    if at_start:
                        depart.setdefault(start_node, []).append((i, r.index, direction, k))
    successors: dict[int, list[int]] = {i: [] for i in range(len(lanes))}
    for node, incoming in arrive.items():
        if not layout.inside[node]:
            continue
        outgoing = depart.get(node, [])
        n_in: dict[tuple[int, int], int] = {}
        for _, road, d, k in incoming:
            n_in[(road, d)] = max(n_in.get((road, d), 0), k + 1)
        groups: dict[tuple[int, int], dict[int, int]] = {}
        for j, road, d, k in outgoing:
            groups.setdefault((road, d), {})[k] = j
        for i, road, d, k in incoming:
            h_in = lanes[i][-1] - lanes[i][-2]
            options = []
            for (road2, _d2), by_k in groups.items():
                if road2 == road:
                    continue  # no U-turns
                j0 = by_k[min(by_k)]
                h_out = lanes[j0][1] - lanes[j0][0]
                turn = np.degrees(np.arctan2(h_in[0] * h_out[1] - h_in[1] * h_out[0], h_in @ h_out))
                n_out = max(by_k) + 1
                if abs(turn) < 35:
                    options.append((by_k, min(k, n_out - 1), True))
                elif 35 <= turn < 150 and k == 0:
                    options.append((by_k, 0, True))
                elif -150 < turn <= -35 and k == n_in[(road, d)] - 1:
                    options.append((by_k, n_out - 1, True))
                elif abs(turn) < 150:
                    options.append((by_k, min(k, n_out - 1), False))
            chosen = [o for o in options if o[2]] or [o for o in options if not o[2]]
            for by_k, k2, _ in chosen:
                j = by_k.get(k2, by_k[max(by_k)])
                c = len(lanes)
                lanes.append(_connector(lanes[i], lanes[j]))
                successors[i].append(c)
                successors[c] = [j]
    return lanes, {i: tuple(v) for i, v in successors.items()}


def _connector(lane_in: np.ndarray, lane_out: np.ndarray, num: int = 16) -> np.ndarray:
    """A cubic Bezier from the end of one lane to the start of the next, tangent to both."""
    p0, p3 = lane_in[-1], lane_out[0]
    t0 = lane_in[-1] - lane_in[-2]
    t1 = lane_out[1] - lane_out[0]
    t0, t1 = t0 / np.linalg.norm(t0), t1 / np.linalg.norm(t1)
    d = np.linalg.norm(p3 - p0) * 0.4
    p1, p2 = p0 + t0 * d, p3 - t1 * d
    t = np.linspace(0.0, 1.0, num)[:, None]
    return (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t**2 * p2 + t**3 * p3


def _parked_cars(r: _Road, style: WorldStyle, rng: np.random.Generator) -> list[Obstacle]:
    p, sp = r.prof, r.prof.spec
    out = []
    for side, enabled in ((1, sp.parking_right), (-1, sp.parking_left)):
        if not enabled:
            continue
        for s0, s1 in _subtract(
            [(r.lines_from + 2.0, p.length_m - r.lines_to - 2.0)], list(r.gaps)
        ):
            for slot in np.arange(s0, s1 - 6.0, 6.5):
                if rng.random() > style.parking_occupancy:
                    continue
                sm = slot + 3.25 + rng.uniform(-0.5, 0.5)
                edge = p.fwd_parking_edge() if side > 0 else p.bwd_parking_edge()
                off = float(np.interp(sm, p.s, edge)) - side * (sp.parking_width_m / 2)
                centre = p.line(off, sm - 0.01, sm + 0.01).mean(axis=0)
                heading = p.tangent_at(sm) * side
                length, width = rng.uniform(4.2, 5.0), rng.uniform(1.75, 1.95)
                yaw = np.arctan2(heading[1], heading[0]) + np.radians(rng.uniform(-3, 3))
                out.append(
                    Obstacle(
                        footprint=_rect(centre, yaw, length, width),
                        height_m=float(rng.uniform(1.4, 1.9)),
                        kind="car",
                    )
                )
    return out


def _rect(centre: np.ndarray, yaw: float, length: float, width: float) -> Polygon:
    c, s = np.cos(yaw), np.sin(yaw)
    corners = np.array([[length, width], [-length, width], [-length, -width], [length, -width]]) / 2
    return Polygon(corners @ np.array([[c, s], [-s, c]]) + centre)


def _street_furniture(r: _Road, style: WorldStyle, rng: np.random.Generator) -> list[Obstacle]:
    p = r.prof
    out = []
    for curb, sign in ((p.right_curb, -1.0), (p.left_curb, 1.0)):
        s = r.clear_a + rng.uniform(2.0, 20.0)
        while s < p.length_m - r.clear_b - 2.0:
            off = float(np.interp(s, p.s, curb)) + sign * min(0.6, style.sidewalk_m / 2)
            xy = p.line(off, s - 0.01, s + 0.01).mean(axis=0)
            if style.sidewalk_m > 2.5 and rng.random() < 0.4:
                out.append(
                    Obstacle(
                        footprint=shapely.Point(xy).buffer(0.25, quad_segs=4),
                        height_m=float(rng.uniform(4, 8)),
                        kind="tree",
                    )
                )
            else:
                out.append(
                    Obstacle(
                        footprint=shapely.Point(xy).buffer(0.12, quad_segs=4),
                        height_m=float(rng.uniform(5, 9)),
                        kind="pole",
                    )
                )
            s += rng.uniform(25.0, 45.0)
    return out


def _ground(rng: np.random.Generator) -> Callable[[np.ndarray], np.ndarray] | None:
    if rng.random() < 0.4:
        return None
    gx, gy = rng.uniform(-0.04, 0.04, size=2)
    amp = rng.uniform(0.0, 1.5)
    lx, ly = rng.uniform(150.0, 400.0, size=2)
    phase = rng.uniform(0, 2 * np.pi, size=2)

    def ground_height(xy_m: np.ndarray) -> np.ndarray:
        """A gentle slope (< 4 %) plus long undulations: [N, 2] -> [N] metres."""
        xy = np.asarray(xy_m, np.float64).reshape(-1, 2)
        wave = np.sin(xy[:, 0] / lx + phase[0]) * np.sin(xy[:, 1] / ly + phase[1])
        return gx * xy[:, 0] + gy * xy[:, 1] + amp * wave

    return ground_height


def generate_world(
    *,
    seed: int = 0,
    style: MapStyle = STYLES["procedural"],
) -> World:
    """The procedural World of `seed` in `style` (deterministic: same seed and style, same
    world). The features of the styles (`MapStyle`, `STYLES`):

    `urban`: the downtown style of the AV2 logs' junctions, where the model has the most to
    learn (3.7 crossings per AV2 keyframe against 1.0 in the default worlds' drives): a
    crosswalk on every junction approach, tight corners (3-6 m curb returns, no turn bays, so
    the crossings lie close to the junction as in the AV2 maps) and mostly multi-lane arterials
    and collectors. The same seed draws the same layout and the same random numbers in both
    styles.

    `skewed` (with `urban`: the `skewed:SEED` spec): the same downtown world with its column
    streets leaning 15-40 degrees off the perpendicular, so every junction between a row and
    a column is skewed (50-75 degrees), as many of the Pittsburgh logs' junctions are, and
    the crossings of the cross streets lie at a slant to the ego's road. The lean comes from
    its own random stream: everything else is drawn as for `urban:SEED`.

    `bike_lanes` (with `urban` and `skewed`: the `bikelane:SEED` spec): the skewed world with
    the Pittsburgh logs' markings, bike lanes and split yellow centres (`with_bike_lanes`),
    drawn from a third stream of their own.

    `sheared_crossings` (with `urban` and `skewed`: the `sheared:SEED` spec): the skewed world
    with each junction crossing laid along the street it meets (a parallelogram whose walking
    edges follow the cross street's curbs) instead of square to the street it crosses, as the
    Pittsburgh junctions are painted: the ego's own crossings then lie at a slant and the side
    crossings along its heading (7fab2350: 39 % of its crossings at 0-15 degrees to the heading,
    47 % at 45-75; `skewed:SEED` 5 % and 6 %). The streets and their lanes are those of
    `skewed:SEED`; lane lines and raised medians stop where the longer crossing starts, and
    what is drawn after the crossings (dash phases, parked cars, paint wear) follows from
    them.

    `unmarked_lanes` (with `sheared_crossings`: the `unmarked:SEED` spec): the sheared world
    with half its streets' lane lines and a third of its yellow centre lines left unpainted
    (`with_unmarked_lanes`, from a fourth random stream), so a wide street is not always
    lined.

    `wide_lanes` (the `wide:SEED` spec, with every flag above): the unmarked world with the
    bikelane style's markings, and most two-way streets of up to two lanes each way made one
    wide lane each way, 12-16 m curb to curb, lined at the centre only (`with_wide_lanes`,
    from a fifth random stream).

    `raised_splits` (the `median:SEED` spec, with every flag above): the wide world with most
    split yellow centres made narrow raised strips whose curbs carry the yellow lines, as the
    Argoverse 2 maps separate the two directions (`with_raised_splits`, from a sixth random
    stream)."""
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if not isinstance(style, MapStyle):
        raise TypeError(f"style must be a MapStyle (see STYLES), got {type(style).__name__}")
    rng = np.random.default_rng(int(seed))
    knobs = sample_style(rng)
    if style.urban:  # the default 3-12 m curb returns mapped onto 3-6 m
        knobs = replace(
            knobs, crosswalk_p=1.0, curb_radius_m=3.0 + (knobs.curb_radius_m - 3.0) / 3, bay_p=0.0
        )
    shear = 0.0
    if style.skewed:
        lean = np.random.default_rng([int(seed), 1])
        shear = float(lean.choice([-1.0, 1.0]) * lean.uniform(*SKEW_DEG))
    layout = grid_layout(rng, shear_deg=shear)
    specs = [sample_spec(rng, knobs, urban=style.urban) for _ in range(layout.streets)]
    if style.bike_lanes:
        specs = with_bike_lanes(specs, np.random.default_rng([int(seed), 2]))
    if style.unmarked_lanes:
        specs = with_unmarked_lanes(specs, np.random.default_rng([int(seed), 3]))
    if style.wide_lanes:
        specs = with_wide_lanes(specs, np.random.default_rng([int(seed), 4]))
    if style.raised_splits:
        specs = with_raised_splits(specs, np.random.default_rng([int(seed), 5]))
    roads = _build_roads(layout, specs, knobs, rng, sheared_crossings=style.sheared_crossings)
    world_box = box(*layout.box_m)

    # Drivable area: carriageways united, concave corners closed by the curb-return radius
    # (curb returns at every junction corner), raised medians cut out.
    ribbons = [shapely.make_valid(Polygon(r.prof.ribbon())) for r in roads]
    rad = knobs.curb_radius_m
    carriage = shapely.unary_union(ribbons).buffer(rad, quad_segs=8).buffer(-rad, quad_segs=8)
    medians = [m for m in (_median(r) for r in roads) if m is not None]
    median_area = shapely.unary_union(medians) if medians else Polygon()
    drivable = shapely.difference(carriage, median_area)

    elements: list[MapElement] = []
    paint: list[Polygon] = []
    inner = world_box.buffer(-1e-6)
    for k, ring in enumerate(clip_lines(outline_polylines(drivable), inner)):
        elements.append(MapElement(BOUNDARY, ring, element_id=f"boundary:{k}"))
    n_div = 0
    for r in roads:
        for ln in _road_lines(r, knobs):
            phase = float(rng.uniform(0, knobs.dash_m + knobs.gap_m))
            paint += line_paint(
                ln.points,
                pattern=ln.pattern,
                double=ln.double,  # type: ignore[arg-type]
                width_m=knobs.line_width_m,
                dash_m=knobs.dash_m,
                gap_m=knobs.gap_m,
                phase_m=phase,
            )
            for piece in clip_lines([ln.points], inner):
                elements.append(MapElement(DIVIDER, piece, element_id=f"divider:{n_div}"))
                n_div += 1
    n_cross = 0
    for r in roads:
        for (s0, s1), shear in zip(r.crossings, r.shears, strict=True):
            ring, e0, e1 = _crossing(r, s0, s1, shear)
            poly = shapely.intersection(shapely.make_valid(Polygon(ring)), world_box)
            parts = [g for g in shapely.get_parts(poly) if isinstance(g, Polygon) and g.area > 1.0]
            if not parts:
                continue
            big = max(parts, key=lambda g: g.area)
            elements.append(
                MapElement(
                    PED_CROSSING,
                    np.asarray(big.exterior.coords)[:-1],
                    element_id=f"ped_crossing:{n_cross}",
                )
            )
            n_cross += 1
            if knobs.crosswalk_style in ("zebra", "ladder"):
                paint += crossing_stripes(e0, e1, stripe_m=knobs.stripe_m, gap_m=knobs.stripe_m)
            if knobs.crosswalk_style in ("lines", "ladder"):
                # US-knobs crossings: two transverse bars along the walking edges.
                paint += line_paint(e0, width_m=0.3) + line_paint(e1, width_m=0.3)
        p = r.prof
        # Stop lines across the lanes arriving at a junction, just before its crossing.
        if layout.inside[r.b] and rng.random() < knobs.stop_line_p:
            paint += _stop_line(
                p, p.length_m - r.lines_to + 0.5, p.fwd_line(0), p.fwd_line(p.n_fwd)
            )
        if p.spec.lanes_bwd and layout.inside[r.a] and rng.random() < knobs.stop_line_p:
            paint += _stop_line(p, r.lines_from - 0.5, p.bwd_line(0), p.bwd_line(p.n_bwd))

    lanes, successors = _lanes(roads, layout)

    obstacles: list[Obstacle] = []
    for r in roads:
        obstacles += _parked_cars(r, knobs, rng)
        obstacles += _street_furniture(r, knobs, rng)
    setback = knobs.sidewalk_m + rng.uniform(1.0, 6.0)
    blocks = shapely.difference(world_box, drivable.buffer(setback))
    for part in shapely.get_parts(blocks):
        if part.area > 300 and rng.random() < knobs.building_p:
            fp = part.buffer(-rng.uniform(0.0, 4.0)).simplify(0.5)
            for g in shapely.get_parts(fp):
                if isinstance(g, Polygon) and g.area > 50:
                    obstacles.append(
                        Obstacle(footprint=g, height_m=float(rng.uniform(4, 20)), kind="building")
                    )
    obstacles = [o for o in obstacles if o.footprint.intersects(world_box)]

    sidewalks = shapely.difference(drivable.buffer(knobs.sidewalk_m, quad_segs=8), drivable)
    raised = shapely.intersection(shapely.unary_union([sidewalks, median_area]), world_box)
    surface = Surface(
        drivable=shapely.intersection(drivable, world_box),
        raised=raised,
        paint=tuple(with_wear(paint, rng, max_wear=knobs.max_wear)),
        curb_height_m=knobs.curb_height_m,
    )
    origin = GeoOrigin(
        lat_deg=float(rng.uniform(-55.0, 60.0)), lon_deg=float(rng.uniform(-179.0, 179.0))
    )
    return World(
        name=f"{style.name}:{int(seed)}",
        gt=VectorMap(tuple(elements), frame="map", origin=origin),
        surface=surface,
        lanes=tuple(lanes),
        successors=successors,
        obstacles=tuple(obstacles),
        ground_height=_ground(rng),
    )
