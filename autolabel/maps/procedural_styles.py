"""The named styles of the procedural generator and the street changes they make.

A style is a map spec kind (`load_world("KIND:SEED")`): `MapStyle` holds the features it
turns on, and only the combinations `STYLES` names can be built. Each feature past `urban`
and `skewed` changes the sampled streets from a random stream of its own
(`np.random.default_rng([seed, k])`), so a world's other draws do not depend on it.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from autolabel.maps.procedural_road import RoadSpec

# The features each style turns on. Each style adds to an earlier one: urban to procedural,
# skewed to urban, bikelane and sheared to skewed, unmarked to sheared, wide to unmarked plus
# bikelane's markings, median to wide.
_FEATURES: dict[str, frozenset[str]] = {
    "procedural": frozenset(),
    "urban": frozenset({"urban"}),
    "skewed": frozenset({"urban", "skewed"}),
    "bikelane": frozenset({"urban", "skewed", "bike_lanes"}),
    "sheared": frozenset({"urban", "skewed", "sheared_crossings"}),
    "unmarked": frozenset({"urban", "skewed", "sheared_crossings", "unmarked_lanes"}),
    "wide": frozenset(
        {"urban", "skewed", "sheared_crossings", "unmarked_lanes", "bike_lanes", "wide_lanes"}
    ),
    "median": frozenset(
        {
            "urban",
            "skewed",
            "sheared_crossings",
            "unmarked_lanes",
            "bike_lanes",
            "wide_lanes",
            "raised_splits",
        }
    ),
}


def _style_name(features: frozenset[str]) -> str:
    """The style the features make; ValueError names a combination that makes none."""
    for kind, need in _FEATURES.items():
        if features == need:
            return kind
    known = "; ".join(f"{k} = {' + '.join(sorted(v)) or 'no flags'}" for k, v in _FEATURES.items())
    raise ValueError(
        f"the flags {' + '.join(sorted(features))} make no world style; the styles are: {known}"
    )


@dataclass(frozen=True)
class MapStyle:
    """The features of one named style (`generate_world` says what each does); a combination
    that is no style is refused with a ValueError naming it. Not to be confused with
    `procedural.WorldStyle`, the knobs every seed draws (lane width, dash pattern, ...)."""

    urban: bool = False
    skewed: bool = False
    bike_lanes: bool = False
    sheared_crossings: bool = False
    unmarked_lanes: bool = False
    wide_lanes: bool = False
    raised_splits: bool = False

    def __post_init__(self) -> None:
        _style_name(self.features)

    @property
    def features(self) -> frozenset[str]:
        """The names of the features turned on."""
        return frozenset(f.name for f in fields(self) if getattr(self, f.name))

    @property
    def name(self) -> str:
        """The map spec kind of this style (`urban`, `median`, ...)."""
        return _style_name(self.features)


# One instance per named style, in the order of the map spec kinds.
STYLES: dict[str, MapStyle] = {
    kind: MapStyle(**dict.fromkeys(need, True)) for kind, need in _FEATURES.items()
}


SKEW_DEG = (15.0, 40.0)  # |lean| of the columns in the skewed style
BIKE_LANE_P = 0.5  # bikelane style: the share of streets with bike lanes
BIKE_WIDTH_M = (1.4, 2.0)  # line to line; the Pittsburgh logs' pairs of white lines 1.4-1.7 m apart
SPLIT_YELLOW_P = 0.6  # bikelane style: double yellow centres drawn as two lines, one per direction
SPLIT_YELLOW_GAP_M = (0.4, 0.9)  # the Pittsburgh logs' pairs of solid yellow lines 0.4-0.8 m apart
UNMARKED_P = 0.5  # unmarked style: the share of streets without lines between their lanes
UNCENTRED_P = 0.3  # unmarked style: the share of yellow-centred two-way streets left uncentred


def with_bike_lanes(specs: list[RoadSpec], rng: np.random.Generator) -> list[RoadSpec]:
    """The bikelane style's streets: bike lanes on a share of them (both sides of a two-way
    street, the right side of a one-way one, no edge lines), and double yellow centres split
    into two solid lines with a narrow gap, each its own divider (as the Argoverse 2 maps draw
    one yellow line per direction). Draws the same count of numbers per street, so a street's
    change does not depend on the others'."""
    out = []
    for sp in specs:
        u = rng.random(4)
        if u[0] < BIKE_LANE_P:
            sp = replace(
                sp,
                bike_right=True,
                bike_left=sp.lanes_bwd > 0,
                bike_width_m=float(BIKE_WIDTH_M[0] + u[1] * (BIKE_WIDTH_M[1] - BIKE_WIDTH_M[0])),
                edge_lines=False,
            )
        if sp.centre == "double_yellow" and u[2] < SPLIT_YELLOW_P:
            lo, hi = SPLIT_YELLOW_GAP_M
            sp = replace(sp, centre="painted", median_width_m=float(lo + u[3] * (hi - lo)))
        out.append(sp)
    return out


def with_unmarked_lanes(specs: list[RoadSpec], rng: np.random.Generator) -> list[RoadSpec]:
    """The unmarked style's streets: on a share of them no lines between the lanes of one
    direction (`RoadSpec.lane_lines`), and on a share of the two-way streets with a yellow
    centre no centre line, as on the wide Pittsburgh streets of the Argoverse 2 logs, whose
    lanes are mostly unpainted where they border no same-direction lane (7fab2350: 242 of
    the 266 such lane-segment sides, `lane_mark_type` NONE). Raised medians stay. Draws two
    numbers per street, so a street's change does not depend on the others'."""
    out = []
    for sp in specs:
        u = rng.random(2)
        if u[0] < UNMARKED_P:
            sp = replace(sp, lane_lines=False)
        if sp.lanes_bwd and sp.centre in ("double_yellow", "dashed_yellow") and u[1] < UNCENTRED_P:
            sp = replace(sp, centre="none")
        out.append(sp)
    return out


WIDE_P = 0.7  # wide style: the share of two-way streets of at most two lanes each way widened
WIDE_CURB_M = (12.0, 16.0)  # their width curb to curb, as 7fab2350's streets


def with_wide_lanes(specs: list[RoadSpec], rng: np.random.Generator) -> list[RoadSpec]:
    """The wide style's streets: most two-way streets of at most two lanes each way made one
    wide lane each way, 12-16 m curb to curb, with no bike lane and their parking (if any)
    unmarked, so only the centre line is painted between the curbs. 7fab2350's streets are
    so: of its 29 keyframes with a curb on both sides, 21 lie on streets 12-16 m curb to curb
    with 2 lines between and 6 with 1 (`experiments/cache_gt_stats.py`, "wide bare" 1.00 against
    0.25-0.34 for the other styles' caches). Never narrows a lane. Draws two numbers per
    street, so a street's change does not depend on the others'."""
    lo, hi = WIDE_CURB_M
    out = []
    for sp in specs:
        u = rng.random(2)
        if sp.lanes_bwd and max(sp.lanes_fwd, sp.lanes_bwd) <= 2 and u[0] < WIDE_P:
            one = replace(sp, lanes_fwd=1, lanes_bwd=1, bike_right=False, bike_left=False)
            rest = 2 * one.median_half_m + one.side_width_m(True) + one.side_width_m(False)
            if rest + 2 * one.lane_width_m <= hi:  # a wide raised median may not fit
                lane = max(one.lane_width_m, (lo + u[1] * (hi - lo) - rest) / 2)
                sp = replace(one, lane_width_m=float(lane), parking_line=False, edge_lines=False)
        out.append(sp)
    return out


RAISED_SPLIT_P = 0.7  # median style: the share of split yellow centres made raised strips
RAISED_SPLIT_M = (0.7, 1.8)  # their width: 3bffdcff's strips, p25 0.78 m and p75 1.83 m


def with_raised_splits(specs: list[RoadSpec], rng: np.random.Generator) -> list[RoadSpec]:
    """The median style's streets: most split yellow centres (`with_bike_lanes`: two solid
    lines) made a narrow raised strip 0.7-1.8 m wide whose two curbs carry the yellow lines,
    so each line is a divider and lies on a boundary. The Argoverse 2 maps draw 3bffdcff's
    double yellow centres so: the two directions' drivable areas end at their own yellow
    line, the union keeps the gap between them, and the AV2 GT has a boundary along each line
    (the simulated AV2 world raises the gap: `maps/av2.py`'s sidewalk band). 27 % of its GT
    dividers lie so, and the shipped model finds none of them (docs/experiments/2026-12-21-flip-tta-pittsburgh-dividers.md).
    Draws two numbers per street, so a street's change does not depend on the others'."""
    lo, hi = RAISED_SPLIT_M
    out = []
    for sp in specs:
        u = rng.random(2)
        split = sp.centre == "painted" and sp.median_width_m <= SPLIT_YELLOW_GAP_M[1]
        if split and u[0] < RAISED_SPLIT_P:
            width = float(lo + u[1] * (hi - lo))
            sp = replace(sp, centre="raised", median_width_m=width, median_lines=True)
        out.append(sp)
    return out
