"""The robotics laboratory that the campus's long route ends in (indoors, issue 17).

The paper's two failures on its 732 m route came 2 m before the end, at the door of its
laboratory: the camera's slow automatic gain left the inside saturated, and the lab was
cluttered (Zhang & Kleeman, Section V-C). This module lays out such a building for
`server.sim.world` (the `campus` realism preset builds it; `easy` keeps the old, closed
lab): a 28 x 22 m building whose west facade has a 2 m double door (2.2 m high) where the
route arrives, an 8 m corridor 2 m wide, then a 20 x 21.6 m lab hall with benches, shelves,
cabinets, crates and columns (seeded), under a 3 m ceiling of tiles and light panels. The
route ends 6 m into the hall. Everything inside is lit by the lab's lamps
(`LAMP_BGR`, the same in every weather, about 4 stops below a sunny day) and none of it by
the sun or the sky; the renderer's auto-gain (a 1.2 s lag) meters the whole view, so it lags
across the door in both directions. From more than `INTERIOR_RANGE_M` away the renderer
skips the interior and a stand-in, lamp-lit like the corridor behind it, fills the doorway.

Nothing here imports the world: the layout is returned as plain specs for its builder.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The building's footprint (x0, y0, x1, y1), m; the long route arrives along y = DOOR_Y_M.
FOOTPRINT_M = (-22.0, -72.0, 6.0, -50.0)
DOOR_Y_M = -60.0
DOOR_WIDTH_M = 2.0
DOOR_HEIGHT_M = 2.2
CEILING_M = 3.0
CORRIDOR_END_X_M = -14.0  # the corridor runs from the door (x0) to here, then the hall
ROUTE_END_X_M = -8.0  # where the long route stops (6 m into the hall)
#: The lamps' irradiance (B, G, R) in the renderer's units (a sunny noon gives ~0.9 on the
#: ground): ~1/18 of it, a bright lab of ~4 stops below the sun, the same in every weather.
LAMP_BGR = (0.052, 0.050, 0.046)
#: The renderer draws the interior (walls, clutter, ceiling) only from this close (m, to
#: the footprint); beyond it the doorway's stand-in (2 m wide: under 4 deg) closes the view.
INTERIOR_RANGE_M = 30.0
WALL_THICKNESS_M = 0.2
AISLE_HALF_M = 1.0  # clutter keeps this far from the route's line up to past its end
CLEAR_M = 0.8  # the builder's check: the route keeps this far from the lab's walls

#: Clutter kinds: (size along, size across, height) m and the wall material.
CLUTTER: dict[str, tuple[tuple[float, float, float], str]] = {
    "bench": ((1.8, 0.8, 0.9), "lab_bench"),
    "shelf": ((1.2, 0.45, 2.0), "shelf"),
    "cabinet": ((0.8, 0.6, 1.3), "shelf"),
    "crate": ((0.6, 0.5, 0.5), "crate"),
    "robot": ((0.6, 0.5, 0.45), "lab_bench"),
}
_TILE_M = {"lab_bench": (1.8, 0.9), "shelf": (1.2, 2.0), "crate": (0.6, 0.5)}
_PLASTER_TILE_M = (4.0, 3.0)


@dataclass(frozen=True, slots=True)
class WallSpec:
    """One wall for the world's builder: a -> b with the outside (its visible side) on
    the right; `base_m` > 0 for a lintel over a door; `view` 0 = always drawn, 1 = only
    within `INTERIOR_RANGE_M`, 2 = only beyond it (the doorway's stand-in)."""

    a: tuple[float, float]
    b: tuple[float, float]
    height_m: float
    material: str
    tile_m: tuple[float, float]
    base_m: float = 0.0
    indoor: bool = True
    view: int = 1
    u0_m: float = 0.0


@dataclass(frozen=True, slots=True)
class Laboratory:
    """The lab for the world's builder: walls, the roofed rectangle (x0, y0, x1, y1) and
    its ceiling height (m), and the floor's rectangle."""

    walls: tuple[WallSpec, ...]
    roof: tuple[float, float, float, float]
    ceiling_m: float


def laboratory(
    rng: np.random.Generator, facade_height_m: float, facade_material: str
) -> Laboratory:
    """The lab's walls (facade with the door, corridor, hall, clutter) and its roof."""
    walls: list[WallSpec] = [*_facade(facade_height_m, facade_material), *_corridor_and_hall()]
    walls += _clutter(rng)
    return Laboratory(tuple(walls), FOOTPRINT_M, CEILING_M)


def _facade(height_m: float, material: str) -> list[WallSpec]:
    """The outside walls (CCW, outside on the right), the west one split round the door,
    a lintel over it, and the stand-in that closes the doorway from afar."""
    x0, y0, x1, y1 = FOOTPRINT_M
    d0, d1 = DOOR_Y_M - DOOR_WIDTH_M / 2, DOOR_Y_M + DOOR_WIDTH_M / 2
    bay = (6.0 if material == "facade_glass" else 4.0, 3.6)
    runs = [((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, d1))]
    out: list[WallSpec] = []
    u = 0.0
    for a, b in runs:
        out.append(WallSpec(a, b, height_m, material, bay, indoor=False, view=0, u0_m=u))
        u += float(np.hypot(b[0] - a[0], b[1] - a[1]))
    out.append(
        WallSpec(
            (x0, d1), (x0, d0), height_m, material, bay, DOOR_HEIGHT_M, False, 0, u
        )
    )
    u += DOOR_WIDTH_M
    out.append(WallSpec((x0, d0), (x0, y0), height_m, material, bay, indoor=False, view=0, u0_m=u))
    out.append(  # the doorway from afar, flush with the facade: the corridor, lamp-lit
        WallSpec((x0 - 0.01, d1), (x0 - 0.01, d0), DOOR_HEIGHT_M, "doorway", (2.0, 2.2), view=2)
    )
    return out


def _corridor_and_hall() -> list[WallSpec]:
    """The corridor's two walls, the inside of the lintel and the hall's four walls (each
    listed with the inside on its right)."""
    x0, y0, x1, y1 = FOOTPRINT_M
    t = WALL_THICKNESS_M
    d0, d1 = DOOR_Y_M - DOOR_WIDTH_M / 2, DOOR_Y_M + DOOR_WIDTH_M / 2
    cx = CORRIDOR_END_X_M
    hx0, hy0, hx1, hy1 = cx, y0 + t, x1 - t, y1 - t
    tile = _PLASTER_TILE_M
    c = CEILING_M
    return [
        WallSpec((x0, d1), (cx, d1), c, "plaster", tile),  # corridor, north side
        WallSpec((cx, d0), (x0, d0), c, "plaster", tile, u0_m=1.3),  # south side
        WallSpec((x0 + t, d0), (x0 + t, d1), c, "plaster", tile, DOOR_HEIGHT_M),  # lintel
        WallSpec((hx0, hy0), (hx0, d0), c, "plaster", tile, u0_m=0.7),  # hall, west of
        WallSpec((hx0, d1), (hx0, hy1), c, "plaster", tile, u0_m=2.1),  # ... the corridor
        WallSpec((hx0, hy1), (hx1, hy1), c, "plaster", tile),  # north
        WallSpec((hx1, hy1), (hx1, hy0), c, "plaster", tile, u0_m=0.4),  # east
        WallSpec((hx1, hy0), (hx0, hy0), c, "plaster", tile, u0_m=2.9),  # south
    ]


def _box(
    cx: float, cy: float, along: float, across: float, height: float, turned: bool, material: str
) -> list[WallSpec]:
    """A solid box standing on the floor: four walls facing out (CCW corners)."""
    hx, hy = (across / 2, along / 2) if turned else (along / 2, across / 2)
    corners = [(cx - hx, cy - hy), (cx + hx, cy - hy), (cx + hx, cy + hy), (cx - hx, cy + hy)]
    tile = _TILE_M.get(material, _PLASTER_TILE_M)
    out = []
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        out.append(WallSpec(a, b, height, material, tile, u0_m=0.37 * k))
    return out


def _clutter(rng: np.random.Generator, attempts: int = 60) -> list[WallSpec]:
    """Two structural columns and up to `attempts` seeded pieces of furniture in the hall,
    none overlapping another (0.4 m apart) nor the aisle the route takes to past its end."""
    _x0, y0, x1, y1 = FOOTPRINT_M
    t = WALL_THICKNESS_M
    hx0, hy0, hx1, hy1 = CORRIDOR_END_X_M + 0.3, y0 + t + 0.3, x1 - t - 0.3, y1 - t - 0.3
    placed: list[tuple[float, float, float, float]] = []
    out: list[WallSpec] = []
    for cx, cy in ((-3.0, -55.0), (-3.0, -65.0)):
        out += _box(cx, cy, 0.4, 0.4, CEILING_M, False, "plaster")
        placed.append((cx - 0.2, cy - 0.2, cx + 0.2, cy + 0.2))
    kinds = list(CLUTTER)
    weights = np.array([0.3, 0.2, 0.15, 0.25, 0.1])
    for _ in range(attempts):
        kind = kinds[int(rng.choice(len(kinds), p=weights))]
        (along, across, height), material = CLUTTER[kind]
        turned = bool(rng.random() < 0.5)
        hx, hy = (across / 2, along / 2) if turned else (along / 2, across / 2)
        cx = float(rng.uniform(hx0 + hx, hx1 - hx))
        cy = float(rng.uniform(hy0 + hy, hy1 - hy))
        box = (cx - hx, cy - hy, cx + hx, cy + hy)
        in_aisle = box[0] < ROUTE_END_X_M + 2.0 and abs(cy - DOOR_Y_M) < hy + AISLE_HALF_M
        if in_aisle or any(_overlap(box, other, 0.4) for other in placed):
            continue
        placed.append(box)
        out += _box(cx, cy, along, across, height, turned, material)
    return out


def _overlap(a: tuple[float, ...], b: tuple[float, ...], gap: float) -> bool:
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap
