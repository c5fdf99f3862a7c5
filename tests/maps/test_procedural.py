"""Procedural worlds: determinism by seed, valid geometry, a connected road graph, variety."""

from __future__ import annotations

import collections
import types
from dataclasses import replace

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, box

from autolabel.grid import BOUNDARY, DIVIDER, PED_CROSSING
from autolabel.maps import load_world
from autolabel.maps.geometry import nearest_line_distances
from autolabel.maps.procedural import (
    _crossing,
    _sheared_reach,
    generate_world,
    sample_spec,
    sample_style,
)
from autolabel.maps.procedural_layout import grid_layout
from autolabel.maps.procedural_road import RoadSpec, build_profile, ramp
from autolabel.maps.procedural_styles import (
    BIKE_WIDTH_M,
    SPLIT_YELLOW_GAP_M,
    STYLES,
    MapStyle,
    with_bike_lanes,
    with_raised_splits,
    with_unmarked_lanes,
    with_wide_lanes,
)

SEEDS = range(10)


@pytest.fixture(scope="module")
def worlds():
    return {s: generate_world(seed=s) for s in SEEDS}


def _box(world):
    return box(*shapely.total_bounds(world.surface.drivable))


def test_same_seed_same_world() -> None:
    a, b = load_world("procedural:7"), generate_world(seed=7)
    assert a.name == b.name == "procedural:7"
    assert len(a.gt) == len(b.gt) and len(a.lanes) == len(b.lanes)
    for ea, eb in zip(a.gt, b.gt, strict=True):
        assert ea.class_id == eb.class_id and np.array_equal(ea.points, eb.points)
    assert all(np.array_equal(la, lb) for la, lb in zip(a.lanes, b.lanes, strict=True))
    assert a.successors == b.successors
    assert [o.footprint.wkb for o in a.obstacles] == [o.footprint.wkb for o in b.obstacles]
    assert [m.wear for m in a.surface.paint] == [m.wear for m in b.surface.paint]
    c = generate_world(seed=8)
    assert len(c.gt) != len(a.gt) or not np.array_equal(
        c.gt.elements[0].points, a.gt.elements[0].points
    )
    assert load_world("procedural", seed=3).name == "procedural:3"


def test_geometry_is_valid_and_consistent(worlds) -> None:
    for seed, w in worlds.items():
        world_box = _box(w)
        drivable = w.surface.drivable
        assert drivable.is_valid and w.surface.raised.is_valid, seed
        assert shapely.intersection(drivable, w.surface.raised).area < 1.0, seed
        for e in w.gt:
            assert np.all(np.isfinite(e.points))
            assert world_box.buffer(0.01).contains(e.geometry()), (seed, e.element_id)
        for e in w.gt.of_class(PED_CROSSING):
            g = e.geometry()
            assert g.is_valid and g.area > 3.0, (seed, e.element_id)
            # Crossings span the carriageway only (medians end before them).
            assert shapely.intersection(g, drivable).area > 0.99 * g.area, (seed, e.element_id)
        div = np.vstack([e.points for e in w.gt.of_class(DIVIDER)])
        assert shapely.contains_xy(drivable.buffer(0.05), div[:, 0], div[:, 1]).all(), seed
        # Boundaries are the curbs: they lie on the drivable area's outline.
        for e in w.gt.of_class(BOUNDARY):
            assert drivable.boundary.buffer(1e-3).contains(e.geometry()), (seed, e.element_id)
        assert all(m.polygon.is_valid and 0.0 <= m.wear <= 1.0 for m in w.surface.paint)
        cars = [o for o in w.obstacles if o.kind == "car" and world_box.contains(o.footprint)]
        assert all(drivable.buffer(0.2).contains(o.footprint) for o in cars), seed


def test_lanes_form_a_drivable_graph(worlds) -> None:
    for seed, w in worlds.items():
        inner = _box(w).buffer(-5.0)
        drivable = w.surface.drivable.buffer(0.5)
        pts = np.vstack(w.lanes)
        inside = shapely.contains_xy(inner, pts[:, 0], pts[:, 1])
        assert shapely.contains_xy(drivable, pts[inside, 0], pts[inside, 1]).mean() > 0.99, seed
        for i, succ in w.successors.items():
            for j in succ:
                assert np.linalg.norm(w.lanes[i][-1] - w.lanes[j][0]) < 1e-6, (seed, i, j)
        # No dead ends inside the world: a lane without successors leaves the GT area.
        dead = [
            i
            for i, lane in enumerate(w.lanes)
            if not w.successors.get(i) and inner.contains(Point(lane[-1]))
        ]
        assert dead == [], seed
        # Random drives of 15 lanes stay on the graph until they leave the world.
        rng = np.random.default_rng(seed)
        for _ in range(10):
            i = int(rng.integers(len(w.lanes)))
            for _ in range(15):
                if not w.successors.get(i):
                    assert not inner.contains(Point(w.lanes[i][-1]))
                    break
                i = int(rng.choice(w.successors[i]))


def test_variety_across_seeds(worlds) -> None:
    degrees: collections.Counter[int] = collections.Counter()
    kinds: collections.Counter[str] = collections.Counter()
    centres: collections.Counter[str] = collections.Counter()
    curved = 0
    for seed in range(40):
        rng = np.random.default_rng(seed)
        style = sample_style(rng)
        layout = grid_layout(rng)
        for v in np.flatnonzero(layout.inside):
            degrees[sum(v in (e.a, e.b) for e in layout.edges)] += 1
        for e in layout.edges:
            chord = np.linalg.norm(e.points[-1] - e.points[0])
            curved += float(np.hypot(*np.diff(e.points, axis=0).T).sum()) > chord * 1.002
        for _ in range(layout.streets):
            spec = sample_spec(rng, style)
            centres[spec.centre] += 1
            kinds["parking"] += spec.parking_right or spec.parking_left
            kinds["oneway"] += spec.lanes_bwd == 0
            kinds["multilane"] += spec.lanes_fwd >= 2
    assert degrees[3] > 10 and degrees[4] > 10 and set(degrees) <= {3, 4}
    assert curved > 20
    assert (
        min(centres[c] for c in ("none", "double_yellow", "dashed_yellow", "painted", "raised")) > 3
    )
    assert min(kinds.values()) > 5
    # In the generated worlds: medians (closed curb rings inside), parked cars, varying widths.
    closed = sum(
        1
        for w in worlds.values()
        for e in w.gt.of_class(BOUNDARY)
        if np.allclose(e.points[0], e.points[-1])
    )
    assert closed > 3
    obstacle_kinds = {o.kind for w in worlds.values() for o in w.obstacles}
    assert {"car", "pole", "tree", "building"} <= obstacle_kinds
    n_cross = [len(w.gt.of_class(PED_CROSSING)) for w in worlds.values()]
    assert min(n_cross) >= 1 and max(n_cross) > 2 * min(n_cross)
    grounds = [w.ground_height for w in worlds.values()]
    assert any(g is None for g in grounds) and any(g is not None for g in grounds)
    g = next(g for g in grounds if g is not None)
    z = g(np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 100.0]]))
    assert z.shape == (3,) and np.all(np.isfinite(z)) and np.ptp(z) > 0


def test_urban_worlds_cross_every_junction_approach_on_wider_streets(worlds) -> None:
    """The downtown style: the same layouts, a crosswalk on every approach, more lanes."""
    crossings = {"default": 0, "urban": 0}
    lanes = {"default": 0, "urban": 0}
    for s in SEEDS:
        urban = load_world(f"urban:{s}")
        assert urban.name == f"urban:{s}"
        base = worlds[s]
        # same layout (same junctions): the drivable areas overlap almost wholly
        b, u = base.surface.drivable, urban.surface.drivable
        assert b.intersection(u).area > 0.6 * min(b.area, u.area)
        crossings["default"] += sum(e.class_id == PED_CROSSING for e in base.gt)
        crossings["urban"] += sum(e.class_id == PED_CROSSING for e in urban.gt)
        lanes["default"] += len(base.lanes)
        lanes["urban"] += len(urban.lanes)
    assert crossings["urban"] > 1.2 * crossings["default"]
    assert lanes["urban"] > 1.1 * lanes["default"]  # 1,208 against 1,026 on these seeds
    # deterministic like the default style
    a, b = (
        generate_world(seed=4, style=STYLES["urban"]),
        generate_world(seed=4, style=STYLES["urban"]),
    )
    assert [e.points.tobytes() for e in a.gt] == [e.points.tobytes() for e in b.gt]


def test_skewed_worlds_lean_the_columns_and_keep_everything_else() -> None:
    """skewed:SEED = urban:SEED with the column streets leaning 15-40 degrees."""
    for s in (2, 5):
        skewed, urban = load_world(f"skewed:{s}"), load_world(f"urban:{s}")
        assert skewed.name == f"skewed:{s}"
        # the same streets and crossings (the world box clips a piece or two differently)
        assert abs(len(skewed.lanes) - len(urban.lanes)) <= 0.05 * len(urban.lanes), s
        n_cross = len(urban.gt.of_class(PED_CROSSING))
        assert abs(len(skewed.gt.of_class(PED_CROSSING)) - n_cross) <= 0.1 * n_cross, s
        assert skewed.surface.drivable.is_valid
        assert not shapely.equals(skewed.surface.drivable, urban.surface.drivable)
    a, b = load_world("skewed:5"), generate_world(seed=5, style=MapStyle(urban=True, skewed=True))
    assert [e.points.tobytes() for e in a.gt] == [e.points.tobytes() for e in b.gt]
    # the layout: the plain one's junctions, x moved by tan(shear) * y; columns lean that much
    for seed in range(6):
        plain = grid_layout(np.random.default_rng(seed))
        lean = grid_layout(np.random.default_rng(seed), shear_deg=30.0)
        inner = plain.inside
        assert np.array_equal(inner, lean.inside)
        moved = plain.nodes[inner].copy()
        moved[:, 0] += np.tan(np.radians(30.0)) * moved[:, 1]
        assert np.allclose(lean.nodes[inner], moved)
        for e in lean.edges:
            if not lean.street_is_row[e.street] and lean.inside[e.a] and lean.inside[e.b]:
                d = lean.nodes[e.b] - lean.nodes[e.a]
                heading = np.degrees(np.arctan2(abs(d[0]), abs(d[1])))  # 0 = straight up
                assert 5 < heading < 55, (seed, heading)  # 30 +- the jitter
    with pytest.raises(ValueError, match="shear_deg"):
        grid_layout(np.random.default_rng(0), shear_deg=75.0)


def test_with_bike_lanes_changes_only_the_markings_it_names() -> None:
    rng = np.random.default_rng(0)
    style = sample_style(rng)
    specs = [sample_spec(rng, style, urban=True) for _ in range(400)]
    out = with_bike_lanes(specs, np.random.default_rng(1))
    assert out == with_bike_lanes(specs, np.random.default_rng(1))  # deterministic
    biked = [b for b in out if b.bike_right]
    assert 0.35 < len(biked) / len(out) < 0.65
    assert all(BIKE_WIDTH_M[0] <= b.bike_width_m <= BIKE_WIDTH_M[1] for b in biked)
    assert all(b.bike_left == (b.lanes_bwd > 0) and not b.edge_lines for b in biked)
    split = 0
    for a, b in zip(specs, out, strict=True):
        assert (a.lanes_fwd, a.lanes_bwd, a.lane_width_m, a.parking_right) == (
            b.lanes_fwd,
            b.lanes_bwd,
            b.lane_width_m,
            b.parking_right,
        )
        if a.centre == "double_yellow" and b.centre == "painted":
            split += 1
            assert SPLIT_YELLOW_GAP_M[0] <= b.median_width_m <= SPLIT_YELLOW_GAP_M[1]
        else:
            assert b.centre == a.centre and b.median_width_m == a.median_width_m
    n_double = sum(a.centre == "double_yellow" for a in specs)
    assert 0.4 < split / n_double < 0.8


def _twin_dividers(world, lo: float, hi: float) -> int:
    """Dividers of 4 m or more whose midpoint lies lo-hi metres from another divider."""
    dist = nearest_line_distances([e.points for e in world.gt.of_class(DIVIDER)])
    return sum(lo <= d <= hi for d in dist)


def test_bikelane_worlds_add_the_pittsburgh_markings_to_the_skewed_ones() -> None:
    """bikelane:SEED = skewed:SEED with bike lanes (a white line 1.4-2 m beside the outer
    lane's) and split yellow centres; the streets and crossings are the same."""
    a, b = (
        load_world("bikelane:258"),
        generate_world(seed=258, style=MapStyle(urban=True, skewed=True, bike_lanes=True)),
    )
    assert a.name == b.name == "bikelane:258"
    assert [e.points.tobytes() for e in a.gt] == [e.points.tobytes() for e in b.gt]
    twins_bike = twins_skewed = 0
    for s in (258, 260):
        bike, skewed = load_world(f"bikelane:{s}"), load_world(f"skewed:{s}")
        assert len(bike.gt.of_class(DIVIDER)) > len(skewed.gt.of_class(DIVIDER)), s
        assert len(bike.gt.of_class(PED_CROSSING)) == len(skewed.gt.of_class(PED_CROSSING)), s
        assert (
            bike.surface.drivable.is_valid
            and bike.surface.drivable.area > skewed.surface.drivable.area
        )
        drivable = bike.surface.drivable
        div = np.vstack([e.points for e in bike.gt.of_class(DIVIDER)])
        assert shapely.contains_xy(drivable.buffer(0.05), div[:, 0], div[:, 1]).all(), s
        world_box = _box(bike)
        cars = [o for o in bike.obstacles if o.kind == "car" and world_box.contains(o.footprint)]
        assert cars and all(drivable.buffer(0.2).contains(o.footprint) for o in cars), s
        twins_bike += _twin_dividers(bike, *BIKE_WIDTH_M)
        twins_skewed += _twin_dividers(skewed, *BIKE_WIDTH_M)
    assert twins_bike >= twins_skewed + 10
    assert _twin_dividers(load_world("bikelane:260"), 0.3, 0.95) >= 1  # its split yellow centre


def _axis_to_x_deg(polygon: np.ndarray) -> float:
    """Angle of a polygon's long axis (minimum rotated rectangle) to the x axis, 0-90."""
    r = np.asarray(shapely.Polygon(polygon).minimum_rotated_rectangle.exterior.coords)[:4]
    e1, e2 = r[1] - r[0], r[2] - r[1]
    v = e1 if np.linalg.norm(e1) > np.linalg.norm(e2) else e2
    a = float(np.degrees(np.arctan2(v[1], v[0])) % 180.0)
    return min(a, 180.0 - a)


def test_sheared_worlds_lay_the_crossings_along_the_cross_streets() -> None:
    """sheared:SEED = skewed:SEED with every junction crossing a parallelogram whose walking
    edges follow the street it meets. The rows run along x, so the column streets' crossings
    turn from square to their leaning street (15-40 degrees off x) to along x; the streets and
    the crossings' areas stay; no lane line enters a crossing."""
    a, b = (
        load_world("sheared:281"),
        generate_world(seed=281, style=MapStyle(urban=True, skewed=True, sheared_crossings=True)),
    )
    assert a.name == b.name == "sheared:281"
    assert [e.points.tobytes() for e in a.gt] == [e.points.tobytes() for e in b.gt]
    along_x = {"skewed": 0, "sheared": 0}
    total = {"skewed": 0, "sheared": 0}
    for s in (280, 281, 282, 283):
        skewed, sheared = load_world(f"skewed:{s}"), load_world(f"sheared:{s}")
        # the same carriageways; raised medians stop before the longer crossings
        d0, d1 = skewed.surface.drivable, sheared.surface.drivable
        assert d1.is_valid and d0.symmetric_difference(d1).area < 0.02 * d0.area, s
        sq = [shapely.Polygon(e.points) for e in skewed.gt.of_class(PED_CROSSING)]
        sh = [shapely.Polygon(e.points) for e in sheared.gt.of_class(PED_CROSSING)]
        assert sh and all(c.is_valid for c in sh), s
        # a shear keeps the area (the world box may clip a crossing differently)
        assert abs(sum(c.area for c in sh) - sum(c.area for c in sq)) < 0.1 * sum(
            c.area for c in sq
        ), s
        moved = sum(not any(c.equals_exact(d, 0.01) for d in sq) for c in sh)
        assert moved >= 0.8 * len(sh), s
        inside = [c.buffer(-0.3) for c in sh]
        for e in sheared.gt.of_class(DIVIDER):
            line = shapely.LineString(e.points)
            assert not any(line.intersects(c) for c in inside), s
        for kind, world in (("skewed", skewed), ("sheared", sheared)):
            angles = [_axis_to_x_deg(e.points) for e in world.gt.of_class(PED_CROSSING)]
            along_x[kind] += sum(x < 10.0 for x in angles)
            total[kind] += len(angles)
    assert along_x["skewed"] <= 0.1 * total["skewed"]
    assert along_x["sheared"] >= 0.3 * total["sheared"]
    with pytest.raises(ValueError, match="sheared_crossings"):
        MapStyle(urban=True, sheared_crossings=True)
    with pytest.raises(ValueError, match="sheared_crossings"):
        MapStyle(urban=True, skewed=True, bike_lanes=True, sheared_crossings=True)


def test_a_sheared_crossing_reaches_over_a_road_widened_under_it() -> None:
    """A lane added before a sheared crossing widens the road under it: the crossing's
    extent along the road covers the wider reach, so both walking edges keep the crossing's
    width (wide:349 had a 7 m lane added there and drew a crossing of negative width)."""
    sp = RoadSpec(lanes_fwd=1, lanes_bwd=1, lane_width_m=3.5, centre="double_yellow")
    pts = np.stack([np.linspace(0.0, 100.0, 201), np.zeros(201)], axis=1)
    s = build_profile(pts, sp).s
    wider = build_profile(pts, sp, n_fwd=1.0 + ramp(s, 60.0, 75.0), n_bwd=np.ones(len(s)))
    cw, shear, start = 3.0, -0.8, 92.0
    narrow = _sheared_reach(build_profile(pts, sp), start, shear, cw, toward_b=False)
    reach = _sheared_reach(wider, start, shear, cw, toward_b=False)
    assert narrow == pytest.approx(0.8 * (7.0 - 0.6))
    assert reach == pytest.approx(0.8 * (10.5 - 0.6))
    assert _sheared_reach(wider, start, 0.0, cw, toward_b=False) == 0.0
    road = types.SimpleNamespace(prof=wider)
    ring, e0, e1 = _crossing(road, start - cw - reach, start, shear)  # type: ignore[arg-type]
    for edge in (0, 1):  # the right and the left walking edge, cw apart along the road
        assert np.hypot(*(e1[edge] - e0[edge])) == pytest.approx(cw, abs=1e-6)
    assert shapely.Polygon(ring).is_valid
    for seed in (349, 351, 365):  # wide worlds that failed so
        assert load_world(f"wide:{seed}").gt.of_class(PED_CROSSING)


def test_unmarked_worlds_leave_lane_lines_unpainted_on_some_streets() -> None:
    """unmarked:SEED = sheared:SEED with half the streets' lane lines and a third of the yellow
    centres unpainted: fewer dividers (GT = painted lines), the same streets and crossings."""
    a, b = (
        load_world("unmarked:283"),
        generate_world(
            seed=283,
            style=MapStyle(urban=True, skewed=True, sheared_crossings=True, unmarked_lanes=True),
        ),
    )
    assert a.name == b.name == "unmarked:283"
    assert [e.points.tobytes() for e in a.gt] == [e.points.tobytes() for e in b.gt]
    fewer = 0
    for s in (280, 281, 282, 283):
        sheared, unmarked = load_world(f"sheared:{s}"), load_world(f"unmarked:{s}")
        assert shapely.equals(sheared.surface.drivable, unmarked.surface.drivable), s
        for cls in (PED_CROSSING, BOUNDARY):
            assert [e.points.tobytes() for e in sheared.gt.of_class(cls)] == [
                e.points.tobytes() for e in unmarked.gt.of_class(cls)
            ], s
        n0, n1 = len(sheared.gt.of_class(DIVIDER)), len(unmarked.gt.of_class(DIVIDER))
        assert n1 <= n0, s
        fewer += n0 - n1
        # every divider left is painted: its line lies on (or between, a double line's) paint;
        # longer than a dash period (at most 18 m), so that a dash falls on it
        paint = shapely.unary_union([m.polygon for m in unmarked.surface.paint]).buffer(0.3)
        for e in unmarked.gt.of_class(DIVIDER):
            line = shapely.LineString(e.points)
            if line.length > 20.0:
                assert line.intersection(paint).length > 0.1 * line.length, s
    assert fewer >= 20
    rng = np.random.default_rng(0)
    style = sample_style(rng)
    specs = [sample_spec(rng, style, urban=True) for _ in range(400)]
    out = with_unmarked_lanes(specs, np.random.default_rng(1))
    assert out == with_unmarked_lanes(specs, np.random.default_rng(1))
    assert 0.4 < sum(not o.lane_lines for o in out) / len(out) < 0.6
    yellow = [i for i, sp in enumerate(specs) if sp.centre in ("double_yellow", "dashed_yellow")]
    assert 0.2 < sum(out[i].centre == "none" for i in yellow) / len(yellow) < 0.4
    assert all(
        o.lanes_fwd == sp.lanes_fwd and o.centre in (sp.centre, "none")
        for o, sp in zip(out, specs, strict=True)
    )
    with pytest.raises(ValueError, match="unmarked_lanes"):
        MapStyle(urban=True, skewed=True, unmarked_lanes=True)


def _bikelane_specs() -> list[RoadSpec]:
    """400 downtown streets of one style with the bikelane style's markings."""
    rng = np.random.default_rng(0)
    style = sample_style(rng)
    return with_bike_lanes(
        [sample_spec(rng, style, urban=True) for _ in range(400)], np.random.default_rng(1)
    )


def test_wide_worlds_make_narrower_streets_one_wide_lane_each_way() -> None:
    """wide:SEED = unmarked:SEED with the bikelane style's markings and most two-way streets
    of up to two lanes each way one lane each way, 12-16 m curb to curb, lined at the centre
    only: the other streets are left as they were."""
    a = load_world("wide:341")
    b = generate_world(seed=341, style=STYLES["wide"])
    assert a.name == b.name == "wide:341"
    assert [e.points.tobytes() for e in a.gt] == [e.points.tobytes() for e in b.gt]
    for s in (340, 341, 342, 343):
        wide, unmarked = load_world(f"wide:{s}"), load_world(f"unmarked:{s}")
        assert len(wide.gt.of_class(BOUNDARY)) == len(unmarked.gt.of_class(BOUNDARY)), s
        assert wide.surface.drivable.area != unmarked.surface.drivable.area, s
    specs = _bikelane_specs()
    out = with_wide_lanes(specs, np.random.default_rng(2))
    assert out == with_wide_lanes(specs, np.random.default_rng(2))
    fit = [i for i, sp in enumerate(specs) if sp.lanes_bwd and max(sp.lanes_fwd, sp.lanes_bwd) <= 2]
    assert len(fit) >= 100
    widened = [i for i in fit if out[i] != specs[i]]
    assert 0.6 < len(widened) / len(fit) < 0.8
    for i in widened:
        o, sp = out[i], specs[i]
        prof = build_profile(np.array([[0.0, 0.0], [50.0, 0.0]]), o)
        width = float(prof.left_curb[0] - prof.right_curb[0])
        assert 12.0 - 1e-6 <= width <= 16.0 + 1e-6, (width, o)
        assert (o.lanes_fwd, o.lanes_bwd) == (1, 1) and o.lane_width_m >= sp.lane_width_m
        assert not (o.parking_line or o.bike_right or o.bike_left or o.edge_lines), o
        assert (o.centre, o.parking_right, o.parking_left) == (
            sp.centre,
            sp.parking_right,
            sp.parking_left,
        )
    assert all(out[i] == specs[i] for i in range(len(specs)) if i not in widened)


def test_styles_are_the_generated_spec_kinds_and_other_flag_sets_are_refused() -> None:
    from autolabel.maps import GENERATED_KINDS

    assert tuple(STYLES) == GENERATED_KINDS
    for kind in STYLES:
        assert load_world(f"{kind}:5").name == f"{kind}:5"
    for flags in (
        {"urban": True, "skewed": True, "bike_lanes": True, "sheared_crossings": True},
        {"urban": True, "skewed": True, "sheared_crossings": True, "wide_lanes": True},
        {"skewed": True},
    ):
        with pytest.raises(ValueError, match="make no world style"):
            MapStyle(**flags)
    for kind, style in STYLES.items():
        assert style.name == kind and MapStyle(**dict.fromkeys(style.features, True)) == style
    with pytest.raises(TypeError, match="MapStyle"):
        generate_world(seed=1, style="urban")  # type: ignore[arg-type]


def test_bad_specs() -> None:
    for spec in (
        "procedural:x",
        "procedural:-1",
        "urban:x",
        "skewed:-3",
        "bikelane:x",
        "sheared:-2",
        "unmarked:x",
        "wide:-1",
        "lanelet2:",
        "av2:",
        "opendrive:foo",
        "",
    ):
        with pytest.raises(ValueError, match="bad map spec"):
            load_world(spec)
    with pytest.raises(ValueError, match="seed"):
        generate_world(seed=-1)
    with pytest.raises(ValueError, match="bike_lanes"):
        MapStyle(urban=True, bike_lanes=True)
    with pytest.raises(TypeError):
        load_world(3)  # type: ignore[arg-type]


def test_median_worlds_raise_split_yellow_centres_under_their_lines() -> None:
    """median:SEED = wide:SEED with most split yellow centres made 0.7-1.8 m raised strips
    whose curbs carry the two yellow lines: as many dividers, a boundary along each of those
    lines (as the AV2 maps' double yellow centres), the other streets as they were."""
    specs = _bikelane_specs()
    out = with_raised_splits(specs, np.random.default_rng(2))
    assert out == with_raised_splits(specs, np.random.default_rng(2))
    splits = [
        i
        for i, sp in enumerate(specs)
        if sp.centre == "painted" and sp.median_width_m <= SPLIT_YELLOW_GAP_M[1]
    ]
    assert len(splits) >= 50
    raised = [i for i in splits if out[i] != specs[i]]
    assert 0.6 < len(raised) / len(splits) < 0.8
    for i in raised:
        assert out[i].centre == "raised" and out[i].median_lines
        assert 0.7 <= out[i].median_width_m <= 1.8
        assert replace(out[i], centre="painted", median_lines=False, median_width_m=0.5) == replace(
            specs[i], median_width_m=0.5
        )
    assert all(out[i] == specs[i] for i in range(len(specs)) if i not in raised)

    found = {"median": 0, "wide": 0}
    for s in (341, 343):
        median, wide = load_world(f"median:{s}"), load_world(f"wide:{s}")
        assert median.name == f"median:{s}"
        assert len(median.gt.of_class(DIVIDER)) == len(wide.gt.of_class(DIVIDER))
        assert len(median.gt.of_class(BOUNDARY)) > len(wide.gt.of_class(BOUNDARY))
        for kind, world in (("median", median), ("wide", wide)):
            curbs = shapely.union_all(
                [shapely.LineString(e.points[:, :2]) for e in world.gt.of_class(BOUNDARY)]
            ).buffer(0.05)
            for e in world.gt.of_class(DIVIDER):
                line = shapely.LineString(e.points[:, :2])
                found[kind] += line.intersection(curbs).length > 0.5 * line.length
    assert found["median"] >= found["wide"] + 4, found  # the yellow lines on the strips
