"""Lanelet2 OSM maps -> World.

Lanelet2's OSM XML stores nodes in WGS84; we project them with the local transverse Mercator of
autolabel.geodesy around the map's origin (the Lanelet2 examples use lat 49.0, lon 8.4 for the
Karlsruhe map) or, when none is given, the centre of the nodes' bounding box.

GT classes (Lanelet2 linestring tagging, lanelet2_core/doc/LinestringTagging.md):
- divider: ways of type line_thin / line_thick (painted lane markings), joined end to end;
- boundary: ways of type curbstone / road_border, joined end to end; each is a kerb in the
  simulated surface (a raised band on its side away from the road, `kerb_bands`);
- ped_crossing: lanelets of subtype crosswalk, and lanelets bounded by zebra_marking ways on both
  sides: polygon = left way + reversed right way, with the right way first oriented along the
  left one (177 lanelets of the Karlsruhe map store one side reversed).
Lanes: centerlines of the vehicle lanelets, successors where a lanelet's (left, right) end nodes
are the next one's start nodes; lanelets with one_way=no are also listed reversed.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import LineString, MultiPolygon, Polygon
from shapely.strtree import STRtree

from autolabel.elements import GeoOrigin, MapElement, VectorMap
from autolabel.geodesy import centroid_origin, to_local
from autolabel.grid import BOUNDARY, DIVIDER, PED_CROSSING
from autolabel.maps.geometry import (
    MapFormatError,
    centerline,
    crossing_ring,
    merge_polylines,
)
from autolabel.maps.paint import crossing_stripes, line_paint, with_wear
from autolabel.world import Obstacle, Surface, World

DIVIDER_TYPES = frozenset({"line_thin", "line_thick"})
BOUNDARY_TYPES = frozenset({"curbstone", "road_border"})
# Lanelet subtypes a car drives on (LaneletAndAreaTagging.md: road, highway, play_street, exit...).
VEHICLE_SUBTYPES = frozenset(
    {"road", "highway", "play_street", "exit", "bus_lane", "emergency_lane"}
)
RAISED_AREA_SUBTYPES = frozenset({"walkway", "traffic_island"})
# Every GT boundary way (curbstone and road_border) is a kerb, as every GT boundary of the
# generated and AV2 worlds is: a raised band on one side (`kerb_bands`) whose edge is the GT
# line. The band is as wide as their sidewalks (3 m) ...
SIDEWALK_M = 3.0
# ... or reaches the next boundary behind it when that is nearer than this (a median, an
# island between two curbs, raised whole rather than as two 3 m bands with a gap between).
MEDIAN_M = 10.0
# ... or is a strip this wide where a parking area lies behind it: Karlsruhe's parking bays lie
# between a low curbstone to the road and a high one to the walkway, both GT boundaries, and
# with one curb height only a strip keeps both steps (the bay stays at road level, the walkway
# raised); 0.7 m, the narrowest raised strip of the generated worlds (`RAISED_SPLIT_M`).
STRIP_M = 0.7
NEIGHBOUR_M = 25.0  # how far along a way's normal the next boundary or lane line is looked for
PROBE_M = 0.75  # beside the line, where a lanelet or a parking area says which side is road
STATION_M = 1.0  # along the line, between the points each side is probed at


@dataclass(frozen=True)
class OsmWay:
    way_id: str
    node_ids: tuple[str, ...]
    tags: dict[str, str]


@dataclass(frozen=True)
class OsmRelation:
    relation_id: str
    members: tuple[tuple[str, str, str], ...]  # (type, ref, role)
    tags: dict[str, str]


@dataclass(frozen=True)
class OsmMap:
    """The parsed file: node positions (WGS84 degrees) and raw ways and relations."""

    path: str
    lonlat: dict[str, tuple[float, float]]
    ways: dict[str, OsmWay]
    relations: dict[str, OsmRelation]


def _tags(el: ET.Element) -> dict[str, str]:
    return {t.get("k", ""): t.get("v", "") for t in el.findall("tag")}


def parse_osm(path: str | Path) -> OsmMap:
    """Parse a Lanelet2 OSM XML file; broken references raise MapFormatError naming the id."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"Lanelet2 map not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise MapFormatError(path, "file", f"invalid XML: {exc}") from None
    if root.tag != "osm":
        raise MapFormatError(path, "file", f"root element is <{root.tag}>, expected <osm>")
    lonlat: dict[str, tuple[float, float]] = {}
    for n in root.iter("node"):
        nid = n.get("id")
        try:
            lonlat[str(nid)] = (float(n.get("lon", "nan")), float(n.get("lat", "nan")))
        except ValueError:
            raise MapFormatError(path, f"node {nid}", "lat/lon are not numbers") from None
        if not all(np.isfinite(lonlat[str(nid)])):
            raise MapFormatError(path, f"node {nid}", "missing lat/lon")
    ways: dict[str, OsmWay] = {}
    for w in root.iter("way"):
        wid = str(w.get("id"))
        refs = tuple(str(nd.get("ref")) for nd in w.findall("nd"))
        for ref in refs:
            if ref not in lonlat:
                raise MapFormatError(path, f"way {wid}", f"references missing node {ref}")
        ways[wid] = OsmWay(wid, refs, _tags(w))
    relations: dict[str, OsmRelation] = {}
    for r in root.iter("relation"):
        rid = str(r.get("id"))
        members = tuple(
            (str(m.get("type")), str(m.get("ref")), str(m.get("role", "")))
            for m in r.findall("member")
        )
        relations[rid] = OsmRelation(rid, members, _tags(r))
    known = {"node": lonlat, "way": ways, "relation": relations}
    for rel in relations.values():
        for kind, ref, _ in rel.members:
            if kind in known and ref not in known[kind]:
                raise MapFormatError(
                    path, f"relation {rel.relation_id}", f"references missing {kind} {ref}"
                )
    return OsmMap(str(path), lonlat, ways, relations)


@dataclass(frozen=True)
class _Lanelet:
    lanelet_id: str
    left: np.ndarray  # [N, 2] oriented along the lanelet
    right: np.ndarray
    left_nodes: tuple[str, ...]
    right_nodes: tuple[str, ...]
    tags: dict[str, str]


def _lanelets(osm: OsmMap, xy: dict[str, np.ndarray]) -> list[_Lanelet]:
    out = []
    for rel in osm.relations.values():
        if rel.tags.get("type") != "lanelet":
            continue
        sides = {
            role: ref
            for kind, ref, role in rel.members
            if kind == "way" and role in ("left", "right")
        }
        if set(sides) != {"left", "right"}:
            raise MapFormatError(
                osm.path, f"relation {rel.relation_id}", "lanelet needs a left and a right way"
            )
        lw, rw = osm.ways[sides["left"]], osm.ways[sides["right"]]
        for w in (lw, rw):
            if len(w.node_ids) < 2:
                raise MapFormatError(osm.path, f"way {w.way_id}", "a lanelet side needs >= 2 nodes")
        left = np.array([xy[n] for n in lw.node_ids])
        right = np.array([xy[n] for n in rw.node_ids])
        flip_left, flip_right = align_sides(left, right)
        lnodes = lw.node_ids[::-1] if flip_left else lw.node_ids
        rnodes = rw.node_ids[::-1] if flip_right else rw.node_ids
        out.append(
            _Lanelet(
                rel.relation_id,
                left[::-1].copy() if flip_left else left,
                right[::-1].copy() if flip_right else right,
                lnodes,
                rnodes,
                rel.tags,
            )
        )
    return out


def signed_distance_m(line: np.ndarray, point: np.ndarray) -> float:
    """Distance from `point` [2] to the polyline `line` [N, 2], positive on its left."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(
        np.einsum("ij,ij->i", point - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18),
        0,
        1,
    )
    foot = a + ab * t[:, None]
    d = np.hypot(*(point - foot).T)
    k = int(np.argmin(d))
    cross = ab[k, 0] * (point[1] - a[k, 1]) - ab[k, 1] * (point[0] - a[k, 0])
    return float(d[k] if cross >= 0 else -d[k])


def align_sides(left: np.ndarray, right: np.ndarray) -> tuple[bool, bool]:
    """(invert left?, invert right?) so the left way lies left of the right one (driving direction).

    Lanelet2's loader does the same (lanelet2_core geometry::align): each side is inverted
    independently until the right side's middle point is right of the left side and vice versa.
    Keeping the stored direction of the left way instead gets one-way lanelets backwards when
    the left way is the one stored reversed.
    """

    def middle(p: np.ndarray) -> np.ndarray:
        return p[len(p) // 2] if len(p) > 2 else (p[0] + p[-1]) / 2

    flip_left = not signed_distance_m(left, middle(right)) < 0
    left_oriented = left[::-1] if flip_left else left
    flip_right = not signed_distance_m(right, middle(left_oriented)) > 0
    return flip_left, flip_right


def _polygonize_area(osm: OsmMap, rel: OsmRelation, xy: dict[str, np.ndarray]) -> shapely.Geometry:
    lines = [
        LineString([xy[n] for n in osm.ways[ref].node_ids])
        for kind, ref, role in rel.members
        if kind == "way" and role == "outer" and len(osm.ways[ref].node_ids) >= 2
    ]
    if not lines:
        return Polygon()
    return shapely.unary_union(list(shapely.get_parts(shapely.polygonize(lines))))


def _lanes(
    lanelets: Iterable[_Lanelet],
) -> tuple[tuple[np.ndarray, ...], dict[int, tuple[int, ...]]]:
    lanes: list[np.ndarray] = []
    ends: list[tuple[tuple[str, str], tuple[str, str]]] = []  # (start pair, end pair) of node ids
    for ll in lanelets:
        if ll.tags.get("subtype", "road") not in VEHICLE_SUBTYPES:
            continue
        c = centerline(ll.left, ll.right)
        lanes.append(c)
        ends.append(
            ((ll.left_nodes[0], ll.right_nodes[0]), (ll.left_nodes[-1], ll.right_nodes[-1]))
        )
        if ll.tags.get("one_way", "yes") in ("no", "false"):
            # Driven the other way, the old right side is the new left side.
            lanes.append(c[::-1].copy())
            ends.append(
                ((ll.right_nodes[-1], ll.left_nodes[-1]), (ll.right_nodes[0], ll.left_nodes[0]))
            )
    by_start: dict[tuple[str, str], list[int]] = {}
    for i, (start, _) in enumerate(ends):
        by_start.setdefault(start, []).append(i)
    successors = {}
    for i, (start, end) in enumerate(ends):
        # A lanelet's reverse starts where it ends; it is not a successor (no U-turns in place).
        successors[i] = tuple(j for j in by_start.get(end, []) if j != i and ends[j][1] != start)
    return tuple(lanes), successors


def load_lanelet2(path: str | Path, *, origin: GeoOrigin | None = None, seed: int = 0) -> World:
    """A Lanelet2 OSM file -> World; `origin` defaults to the centre of the nodes' extent."""
    osm = parse_osm(path)
    if not osm.lonlat:
        raise MapFormatError(path, "file", "no nodes")
    ids = list(osm.lonlat)
    ll = np.array([osm.lonlat[i] for i in ids])
    if origin is None:
        origin = centroid_origin(ll[:, 0], ll[:, 1])
    pts = to_local(ll[:, 0], ll[:, 1], origin=origin)
    xy = dict(zip(ids, pts, strict=True))
    rng = np.random.default_rng(seed)

    def way_xy(w: OsmWay) -> np.ndarray:
        return np.array([xy[n] for n in w.node_ids])

    div_lines, bnd_lines, paint = [], [], []
    for w in osm.ways.values():
        if len(w.node_ids) < 2:
            continue
        kind = w.tags.get("type")
        if kind in DIVIDER_TYPES:
            p = way_xy(w)
            div_lines.append(p)
            sub = w.tags.get("subtype", "solid")
            paint += line_paint(
                p,
                pattern="dashed" if "dashed" in sub else "solid",
                double=sub in ("solid_solid", "solid_dashed", "dashed_solid"),
                width_m=0.25 if kind == "line_thick" else 0.12,
                dash_m=3.0,
                gap_m=6.0,
            )
        elif kind in BOUNDARY_TYPES:
            bnd_lines.append(way_xy(w))
        elif kind == "stop_line":
            paint += line_paint(way_xy(w), width_m=0.5)

    elements: list[MapElement] = []
    for k, p in enumerate(merge_polylines(div_lines)):
        elements.append(MapElement(DIVIDER, p, element_id=f"divider:{k}"))
    for k, p in enumerate(merge_polylines(bnd_lines)):
        elements.append(MapElement(BOUNDARY, p, element_id=f"boundary:{k}"))

    lanelets = _lanelets(osm, xy)
    drive_polys, crossing_polys, walkways = [], [], []
    for lt in lanelets:
        side_types = {
            osm.ways[r].tags.get("type")
            for k, r, role in osm.relations[lt.lanelet_id].members
            if role in ("left", "right")
        }
        is_crossing = lt.tags.get("subtype") == "crosswalk" or side_types == {"zebra_marking"}
        ring = crossing_ring(lt.left, lt.right)
        if ring is None:
            continue
        if is_crossing:
            elements.append(
                MapElement(PED_CROSSING, ring, element_id=f"ped_crossing:{lt.lanelet_id}")
            )
            crossing_polys.append(Polygon(ring))
            paint += crossing_stripes(lt.left, lt.right)
        sub = lt.tags.get("subtype", "road")
        # Bicycle lanes lie on the carriageway (road level); walkway lanelets are sidewalks.
        if sub in VEHICLE_SUBTYPES or sub == "bicycle_lane":
            drive_polys.append(shapely.make_valid(Polygon(ring)))
        elif sub == "walkway":
            walkways.append(shapely.make_valid(Polygon(ring)))

    raised_areas = walkways
    parking = []
    for rel in osm.relations.values():
        if rel.tags.get("type") != "multipolygon":
            continue
        sub = rel.tags.get("subtype")
        if sub in RAISED_AREA_SUBTYPES:
            raised_areas.append(_polygonize_area(osm, rel, xy))
        elif sub == "parking":
            parking.append(_polygonize_area(osm, rel, xy))
    road = shapely.unary_union(drive_polys).buffer(0.05).buffer(-0.05)
    parking_area = shapely.unary_union(parking) if parking else Polygon()
    kerb_raised, kerb_level = kerb_bands(bnd_lines, road, parking_area, div_lines)
    raised = _polygons(
        shapely.unary_union(
            [
                shapely.difference(kerb_raised, road),
                shapely.difference(
                    shapely.unary_union(raised_areas), shapely.unary_union([road, parking_area])
                ),
            ]
        )
    )
    # Road level: the lanelets, parking, and the carriageway beside the curbs of streets the
    # map has no lanelets for (the surface raster lets a raised area win where both lie).
    drivable = (
        shapely.unary_union([road, parking_area, shapely.difference(kerb_level, raised)])
        .buffer(0.05)
        .buffer(-0.05)
    )

    lanes, successors = _lanes(lanelets)
    poles = []
    for w in osm.ways.values():
        if w.tags.get("type") in ("traffic_sign", "traffic_light") and w.node_ids:
            p = way_xy(w).mean(axis=0)
            poles.append(
                Obstacle(footprint=shapely.Point(p).buffer(0.1), height_m=4.0, kind="pole")
            )
    return World(
        name=f"lanelet2:{Path(path).name}",
        gt=VectorMap(tuple(elements), frame="map", origin=origin),
        surface=Surface(drivable=drivable, raised=raised, paint=tuple(with_wear(paint, rng))),
        lanes=lanes,
        successors=successors,
        obstacles=tuple(poles),
    )


@dataclass(frozen=True)
class _Stations:
    """Points every STATION_M along each boundary way, with the line's left normal there."""

    xy: np.ndarray  # [S, 2]
    normal: np.ndarray  # [S, 2], unit, to the left of the way's direction
    way: np.ndarray  # [S] index of the way


def _stations(geoms: list[LineString]) -> _Stations:
    xy, normal, way = [], [], []
    for k, g in enumerate(geoms):
        n = max(1, int(g.length / STATION_M))
        f = (np.arange(n) + 0.5) / n
        at = shapely.get_coordinates(shapely.line_interpolate_point(g, f, normalized=True))
        ahead = shapely.line_interpolate_point(g, np.minimum(f + 1e-3, 1), normalized=True)
        behind = shapely.line_interpolate_point(g, np.maximum(f - 1e-3, 0), normalized=True)
        t = shapely.get_coordinates(ahead) - shapely.get_coordinates(behind)
        t /= np.maximum(np.hypot(*t.T), 1e-12)[:, None]
        xy.append(at)
        normal.append(np.stack([-t[:, 1], t[:, 0]], axis=1))
        way.append(np.full(len(at), k))
    return _Stations(np.concatenate(xy), np.concatenate(normal), np.concatenate(way))


def _nearest_along_normal(
    geoms: list[LineString], st: _Stations, sign: int, *, own: bool
) -> np.ndarray:
    """Per station, the distance along the normal (`sign` +1 left, -1 right) to the nearest of
    `geoms`, inf where none lies within NEIGHBOUR_M; `own`: `geoms` are the stations' own ways
    (a station's own way is skipped)."""
    best = np.full(len(st.xy), np.inf)
    if not geoms:
        return best
    rays = shapely.linestrings(
        np.stack([st.xy + sign * 0.05 * st.normal, st.xy + sign * NEIGHBOUR_M * st.normal], axis=1)
    )
    ray_i, line_i = STRtree(geoms).query(rays, predicate="intersects")
    if own:
        keep = line_i != st.way[ray_i]
        ray_i, line_i = ray_i[keep], line_i[keep]
    d = shapely.distance(
        shapely.points(st.xy[ray_i]),
        shapely.intersection(rays[ray_i], np.asarray(geoms, dtype=object)[line_i]),
    )
    np.minimum.at(best, ray_i, d)
    return best


def _polygons(g: shapely.Geometry) -> MultiPolygon:
    """The polygons of `g` (differences leave slivers as lines where edges coincide)."""
    return MultiPolygon([p for p in shapely.get_parts(g) if p.geom_type == "Polygon"])


def _band(geoms: list[LineString], tree: STRtree, k: int, width_m: float) -> shapely.Geometry:
    """The single-sided buffer of way k (`width_m` > 0 left, < 0 right), cut where another
    boundary way crosses it: the part between way k and the next line on that side."""
    band = geoms[k].buffer(width_m, single_sided=True)
    others = [geoms[j] for j in tree.query(band) if j != k]
    if not others:
        return band
    cut = shapely.difference(band, shapely.unary_union(others).buffer(0.02))
    touching = geoms[k].buffer(0.05)
    parts = [
        g for g in shapely.get_parts(cut) if g.geom_type == "Polygon" and g.intersects(touching)
    ]
    return shapely.unary_union(parts) if parts else Polygon()


def kerb_bands(
    lines: list[np.ndarray],
    road: shapely.Geometry,
    parking: shapely.Geometry,
    lane_lines: Iterable[np.ndarray] = (),
) -> tuple[shapely.Geometry, shapely.Geometry]:
    """(raised, road level) beside the boundary ways, so that every GT boundary line is the
    edge of a raised area with the road at its foot, as in the generated worlds: a band
    SIDEWALK_M wide on each way's raised side, and one as far as the road reaches (the nearest
    other way along the normal, the median over the way) on the other, each cut at the next
    boundary line.

    Which side is raised: the road is the side where a vehicle / bicycle lanelet lies beside
    the line (probed PROBE_M off it every STATION_M), else where a parking area does (so a curb
    between road and parking raises the parking side, one between parking and walkway the
    walkway side). The Karlsruhe map also has curbed streets without lanelets: there a way
    takes the side its decided neighbours' bands say (beside another curb's road band is road,
    beside its raised band is raised), repeated until nothing changes; then a way with no
    other way within NEIGHBOUR_M on one side (a street's outer curb) raises that side, and the
    propagation runs again; whatever is left raises the side whose nearest other way is
    nearer (a median's or an island's curbs face each other across it).
    """
    n_ways = len(lines)
    if not n_ways:
        return Polygon(), Polygon()
    geoms = [LineString(p) for p in lines]
    tree = STRtree(geoms)
    st = _stations(geoms)
    per_way = np.bincount(st.way, minlength=n_ways)
    nearest = {sign: _nearest_along_normal(geoms, st, sign, own=True) for sign in (1, -1)}
    paint = [LineString(p) for p in lane_lines]
    painted = {
        sign: _nearest_along_normal(paint, st, sign, own=False) < nearest[sign] for sign in (1, -1)
    }

    def share(hit: np.ndarray) -> np.ndarray:
        return np.bincount(st.way, hit.astype(float), n_ways) / per_way

    def probes(sign: int) -> np.ndarray:
        return shapely.points(st.xy + sign * PROBE_M * st.normal)

    sides = np.zeros(n_ways, int)
    on_parking = {sign: np.zeros(n_ways) for sign in (1, -1)}
    for area in (road, parking):
        if area.is_empty:
            continue
        shapely.prepare(area)
        on = {sign: share(shapely.contains(area, probes(sign))) for sign in (1, -1)}
        if area is parking:
            on_parking = on
        undecided = sides == 0
        sides[undecided & (on[-1] - on[1] >= 0.25)] = 1
        sides[undecided & (on[1] - on[-1] >= 0.25)] = -1
    # a lane line between a way and the next boundary on one side: that side is road
    lined = {sign: share(painted[sign]) for sign in (1, -1)}
    undecided = sides == 0
    sides[undecided & (lined[-1] - lined[1] >= 0.25)] = 1
    sides[undecided & (lined[1] - lined[-1] >= 0.25)] = -1

    raised_band: dict[int, shapely.Geometry] = {}
    level_band: dict[int, shapely.Geometry] = {}

    def build(k: int) -> None:
        if k in raised_band:
            return
        s = int(sides[k])
        across = nearest[-s][st.way == k]
        reach = (
            float(np.median(across[np.isfinite(across)]))
            if np.isfinite(across).any()
            else SIDEWALK_M
        )
        # up to the next boundary behind it when that is near (a median, an island), else a
        # sidewalk's width; a kerb stone's strip where a parking area lies behind the line
        far = float(np.median(nearest[s][st.way == k]))
        if on_parking[s][k] >= 0.5:
            width = STRIP_M
        else:
            width = far if SIDEWALK_M < far <= MEDIAN_M else SIDEWALK_M
        raised_band[k] = _band(geoms, tree, k, s * width)
        level_band[k] = _band(geoms, tree, k, -s * reach)

    def propagate() -> None:
        while (sides == 0).any():
            decided = np.flatnonzero(sides != 0)
            for k in decided:
                build(int(k))
            score = {}
            for sign in (1, -1):
                pts = probes(sign)
                hit = np.zeros(len(pts))
                for bands, weight in ((level_band, 1.0), (raised_band, -1.0)):
                    polys = [bands[int(k)] for k in decided]
                    pt_i, _ = STRtree(polys).query(pts, predicate="within")
                    hit[np.unique(pt_i)] += weight
                score[sign] = np.bincount(st.way, hit, n_ways) / per_way
            new = (sides == 0) & (np.abs(score[1] - score[-1]) >= 0.25)
            if not new.any():
                return
            sides[new] = np.where(score[1][new] > score[-1][new], -1, 1)

    def median_gap(sign: int) -> np.ndarray:
        return np.array([np.median(nearest[sign][st.way == k]) for k in range(n_ways)])

    propagate()
    gap = {sign: median_gap(sign) for sign in (1, -1)}
    while (sides == 0).any():
        undecided = sides == 0
        anchor_left = undecided & np.isinf(gap[1]) & np.isfinite(gap[-1])
        anchor_right = undecided & np.isinf(gap[-1]) & np.isfinite(gap[1])
        if anchor_left.any() or anchor_right.any():
            sides[anchor_left], sides[anchor_right] = 1, -1
        else:
            # nearer neighbour raised; a tie (none on either side) raises the left
            sides[undecided] = np.where(gap[1][undecided] <= gap[-1][undecided], 1, -1)
        propagate()
    for k in range(n_ways):
        build(k)
    return (
        shapely.unary_union(list(raised_band.values())),
        shapely.unary_union(list(level_band.values())),
    )


def way_stats(path: str | Path) -> dict[str, tuple[int, float]]:
    """(count, total length in m) of the ways of each `type` tag, projected around the centroid.

    For checking a reader against published figures (325 curbstone ways, 6.1 km).
    """
    osm = parse_osm(path)
    ids = list(osm.lonlat)
    ll = np.array([osm.lonlat[i] for i in ids])
    xy = dict(
        zip(
            ids,
            to_local(ll[:, 0], ll[:, 1], origin=centroid_origin(ll[:, 0], ll[:, 1])),
            strict=True,
        )
    )
    out: dict[str, tuple[int, float]] = {}
    for w in osm.ways.values():
        kind = w.tags.get("type", "")
        n, length = out.get(kind, (0, 0.0))
        p = np.array([xy[i] for i in w.node_ids]) if len(w.node_ids) >= 2 else None
        out[kind] = (n + 1, length + (LineString(p).length if p is not None else 0.0))
    return out
