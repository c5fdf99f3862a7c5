"""Map sources: each builds a `World` (GT vector map + what a simulated drive needs).

`load_world(spec)` is the one entry point the CLI and the simulator use:
- ``procedural`` or ``procedural:SEED``: a generated road layout (autolabel/maps/procedural.py);
- ``urban`` or ``urban:SEED``: the same generator in its downtown style (a crossing on every
  junction approach, mostly multi-lane streets), the kind of junction the AV2 logs wait at;
- ``skewed`` or ``skewed:SEED``: the downtown style on a leaning grid (junctions at 50-75
  degrees, as in the Pittsburgh logs);
- ``bikelane`` or ``bikelane:SEED``: the skewed style with the Pittsburgh logs' markings (bike
  lanes, yellow centres drawn as one line per direction);
- ``sheared`` or ``sheared:SEED``: the skewed style with each junction crossing laid along the
  street it meets (its edges follow the cross street's curbs), as the Pittsburgh crossings are;
- ``unmarked`` or ``unmarked:SEED``: the sheared style with half the streets' lane lines and a
  third of the yellow centres unpainted, as on the wide Pittsburgh streets;
- ``wide`` or ``wide:SEED``: the unmarked style with the bikelane style's markings and most
  narrower two-way streets one wide lane each way, 12-16 m curb to curb with only a centre
  line, as 7fab2350's streets;
- ``median`` or ``median:SEED``: the wide style with most split yellow centres made narrow raised
  strips whose curbs carry the yellow lines (a divider on a boundary), as the AV2 maps draw
  3bffdcff's double yellow centres;
- ``lanelet2:PATH`` or ``lanelet2:PATH@LAT,LON``: a Lanelet2 OSM map, projected around the given
  origin (default: the centre of the map's extent);
- ``av2:LOGDIR``: an Argoverse 2 log directory (map archive, ego poses, ground height).
"""

from __future__ import annotations

import re

from autolabel.elements import GeoOrigin
from autolabel.maps.geometry import MapFormatError
from autolabel.world import World

# SEED specs of the procedural generator (its styles)
GENERATED_KINDS = (
    "procedural",
    "urban",
    "skewed",
    "bikelane",
    "sheared",
    "unmarked",
    "wide",
    "median",
)
SPEC_KINDS = (*GENERATED_KINDS, "lanelet2", "av2")


def load_world(spec: str, *, seed: int | None = None) -> World:
    """Build the World a spec names; ValueError names a malformed spec.

    `seed` is the procedural seed when the spec carries none (default 0), and the seed of the
    paint wear of the real maps.
    """
    if not isinstance(spec, str):
        raise TypeError(f"map spec must be a str, got {type(spec).__name__}")
    kind, sep, arg = spec.partition(":")
    if kind in GENERATED_KINDS:
        if sep and not re.fullmatch(r"\d+", arg):
            raise ValueError(
                f"bad map spec {spec!r}: {kind}:SEED needs a non-negative integer seed"
            )
        from autolabel.maps.procedural import STYLES, generate_world

        return generate_world(seed=int(arg) if sep else (seed or 0), style=STYLES[kind])
    if kind == "lanelet2" and arg:
        origin = None
        m = re.fullmatch(r"(.+)@(-?[\d.]+),(-?[\d.]+)", arg)
        if m:
            arg = m.group(1)
            try:
                origin = GeoOrigin(lat_deg=float(m.group(2)), lon_deg=float(m.group(3)))
            except ValueError as exc:
                raise ValueError(f"bad map spec {spec!r}: {exc}") from None
        from autolabel.maps.lanelet2 import load_lanelet2

        return load_lanelet2(arg, origin=origin, seed=seed or 0)
    if kind == "av2" and arg:
        from autolabel.maps.av2 import load_av2

        return load_av2(arg, seed=seed or 0)
    raise ValueError(
        f"bad map spec {spec!r}: expected procedural[:SEED], urban[:SEED], skewed[:SEED], "
        "bikelane[:SEED], sheared[:SEED], unmarked[:SEED], wide[:SEED], median[:SEED], lanelet2:PATH[@LAT,LON] "
        "or av2:LOGDIR"
    )


__all__ = ["GENERATED_KINDS", "SPEC_KINDS", "MapFormatError", "load_world"]
