"""How much of a world's GT boundary the simulator builds as a curb: the share of the GT boundary
length that lies within 0.5 m of the edge of the world's raised surface (the kerb the LiDAR sees
as a height step), per world, and for Lanelet2 maps apart by way type (curbstone, road_border);
and the other way round, the raised surface's edge that lies farther than 0.5 m from every GT
boundary (a step where the GT has none), in all and where it borders the road level (within
0.5 m of the drivable area: a kerb beside the carriageway, not the back of a sidewalk).

    python experiments/l2_curb_geometry.py lanelet2:../shared/data/lanelet2/mapping_example.osm procedural:0 ...
"""

from __future__ import annotations

import sys

import shapely
from shapely.geometry import LineString

NEAR_M = 0.5


def main() -> int:
    from autolabel.grid import BOUNDARY
    from autolabel.maps import load_world

    for spec in sys.argv[1:]:
        world = load_world(spec)
        edge = shapely.boundary(world.surface.raised).buffer(NEAR_M)
        lines = [
            LineString(e.points[:, :2])
            for e in world.gt
            if e.class_id == BOUNDARY and len(e.points) > 1
        ]
        total = sum(ln.length for ln in lines)
        near = sum(ln.intersection(edge).length for ln in lines)
        print(
            f"{spec}: GT boundary {total / 1000:.2f} km, {near / max(total, 1e-9):.2f} of it within {NEAR_M} m of a kerb edge"
        )
        steps = shapely.boundary(world.surface.raised)
        stray = shapely.difference(steps, shapely.unary_union(lines).buffer(NEAR_M))
        by_road = shapely.intersection(stray, world.surface.drivable.buffer(NEAR_M))
        print(
            f"  raised edge {steps.length / 1000:.2f} km, {stray.length / 1000:.2f} km of it off the GT "
            f"boundary, {by_road.length / 1000:.2f} km of that beside the road level"
        )
        if spec.startswith("lanelet2:"):
            import numpy as np

            from autolabel.geodesy import centroid_origin, to_local
            from autolabel.maps.lanelet2 import BOUNDARY_TYPES, parse_osm

            # the node projection of load_lanelet2 without an explicit origin
            osm = parse_osm(spec.split(":", 1)[1])
            ids = list(osm.lonlat)
            ll = np.array([osm.lonlat[i] for i in ids])
            pts = to_local(ll[:, 0], ll[:, 1], origin=centroid_origin(ll[:, 0], ll[:, 1]))
            xy = dict(zip(ids, pts, strict=True))
            for kind in sorted(BOUNDARY_TYPES):
                ways = [
                    LineString([xy[n] for n in w.node_ids])
                    for w in osm.ways.values()
                    if w.tags.get("type") == kind and len(w.node_ids) > 1
                ]
                t = sum(w.length for w in ways)
                n = sum(w.intersection(edge).length for w in ways)
                print(
                    f"  {kind}: {t / 1000:.2f} km, {n / max(t, 1e-9):.2f} within {NEAR_M} m of a kerb edge"
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
