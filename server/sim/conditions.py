"""Lighting conditions: the paper's Table I as named presets ``HH:MM-sky``.

Zhang & Kleeman, Table I: 23 runs between 09:14 and 17:57 under sunny, partly sunny, overcast
and dusk skies; the reference route was taught at 12:37 on a sunny day (Section V-C).
`CONDITIONS` holds those 23 presets plus the teaching condition ``12:37-sunny``;
`condition(name)` also synthesises any other well-formed ``HH:MM-sky`` between 06:00 and 19:59.

The sun follows a standard solar-position approximation (declination, equation of time, hour
angle) for Monash University Clayton (37.91 S, 145.13 E, AEST = UTC+10) on 20 May.
Assumption beyond the paper: it gives no dates; late autumn makes its "dusk" label at
16:47-17:57 physical (sunset near 17:15), and gives the low sun and long shadows that make
the paper's shadow problem show up. World frame: x east, y north.

Units: angles in radians unless named `_deg`; light levels are linear radiance in units where
a white surface facing a high noon sun reflects about 1.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Literal

Sky = Literal["sunny", "partly-sunny", "overcast", "dusk"]
SKIES: tuple[str, ...] = ("sunny", "partly-sunny", "overcast", "dusk")

LATITUDE_DEG = -37.91
LONGITUDE_DEG = 145.13
UTC_OFFSET_H = 10.0
DAY_OF_YEAR = 140

TEACHING_CONDITION = "12:37-sunny"

# Table I of the paper (time, sky)
TABLE_I: tuple[tuple[str, str], ...] = (
    ("09:14", "sunny"),
    ("09:24", "sunny"),
    ("10:11", "sunny"),
    ("10:20", "partly-sunny"),
    ("10:38", "overcast"),
    ("10:43", "sunny"),
    ("11:17", "sunny"),
    ("11:47", "sunny"),
    ("12:13", "sunny"),
    ("12:40", "sunny"),
    ("12:49", "overcast"),
    ("13:11", "sunny"),
    ("13:13", "sunny"),
    ("13:21", "partly-sunny"),
    ("13:44", "sunny"),
    ("13:57", "overcast"),
    ("14:54", "sunny"),
    ("14:55", "sunny"),
    ("15:03", "sunny"),
    ("15:21", "sunny"),
    ("16:47", "dusk"),
    ("17:34", "dusk"),
    ("17:57", "dusk"),
)

_NAME = re.compile(r"^(\d{1,2}):(\d{2})-([a-z-]+)$")


@dataclass(frozen=True, slots=True)
class Condition:
    """One lighting condition.

    Attributes
    ----------
    name : ``HH:MM-sky``.
    hour : local clock time (h, fractional).
    sky : sunny | partly-sunny | overcast | dusk.
    sun_azimuth : direction towards the sun on the ground (rad, CCW from world +x).
    sun_elevation : sun elevation above the horizon (rad; negative below).
    sun_bgr : direct-sun irradiance per channel (B, G, R), 0 when overcast or set.
    ambient_bgr : sky light reaching every surface (B, G, R).
    sky_zenith_bgr, sky_horizon_bgr : sky radiance overhead and at the horizon.
    sun_glow : strength of the bright sky around the sun.
    cloud_cover : 0..1 cloud texture in the sky.
    contrast : tone-curve slope about mid grey (1 neutral).
    saturation : colour saturation (1 neutral).
    exposure_bias : auto-gain target offset (EV).
    gain_max : auto-gain ceiling (x); at dusk the image stays dark when it is reached.
    noise_dn : sensor read noise at unit gain (digital numbers, 0..255 scale).
    shadow_softness_m : penumbra width of cast shadows (m).
    """

    name: str
    hour: float
    sky: str
    sun_azimuth: float
    sun_elevation: float
    sun_bgr: tuple[float, float, float]
    ambient_bgr: tuple[float, float, float]
    sky_zenith_bgr: tuple[float, float, float]
    sky_horizon_bgr: tuple[float, float, float]
    sun_glow: float
    cloud_cover: float
    contrast: float
    saturation: float
    exposure_bias: float
    gain_max: float
    noise_dn: float
    shadow_softness_m: float

    @property
    def casts_shadows(self) -> bool:
        return max(self.sun_bgr) > 1e-3 and self.sun_elevation > math.radians(0.5)


def sun_position(hour: float) -> tuple[float, float]:
    """(azimuth CCW from east, elevation) of the sun in radians at local clock `hour`."""
    n = DAY_OF_YEAR
    decl = math.radians(-23.44) * math.cos(2 * math.pi / 365 * (n + 10))
    b = 2 * math.pi * (n - 81) / 364
    eot_min = 9.87 * math.sin(2 * b) - 7.53 * math.cos(b) - 1.5 * math.sin(b)
    solar_h = hour + (4 * (LONGITUDE_DEG - 15 * UTC_OFFSET_H) + eot_min) / 60.0
    ha = math.radians(15.0 * (solar_h - 12.0))
    lat = math.radians(LATITUDE_DEG)
    sin_el = math.sin(lat) * math.sin(decl) + math.cos(lat) * math.cos(decl) * math.cos(ha)
    el = math.asin(max(-1.0, min(1.0, sin_el)))
    az_n = math.atan2(
        -math.cos(decl) * math.sin(ha),
        math.sin(decl) * math.cos(lat) - math.cos(decl) * math.sin(lat) * math.cos(ha),
    )
    return math.pi / 2 - az_n, el  # compass (CW from north) -> CCW from east


def parse_condition_name(name: str) -> tuple[int, int, str]:
    """Split ``HH:MM-sky`` into (hour, minute, sky); ValueError for a malformed name."""
    m = _NAME.match(name.strip()) if isinstance(name, str) else None
    if (
        m is None
        or m.group(3) not in SKIES
        or not (0 <= int(m.group(1)) <= 23)
        or not (0 <= int(m.group(2)) <= 59)
    ):
        raise ValueError(
            f"bad condition name {name!r}: expected 'HH:MM-sky' with sky one of "
            f"{', '.join(SKIES)}; presets: {', '.join(CONDITIONS)}"
        )
    return int(m.group(1)), int(m.group(2)), m.group(3)


def _clear_sky_sun(el: float) -> float:
    """Direct normal irradiance of a clear-sky sun at elevation `el` (relative)."""
    if el <= 0:
        return 0.0
    air_mass: float = 1.0 / (math.sin(el) + 0.50572 * (math.degrees(el) + 6.07995) ** -1.6364)
    transmitted: float = 0.7 ** (air_mass**0.678)  # a real power of positive reals
    return 1.8 * transmitted


def make_condition(hour: int, minute: int, sky: str) -> Condition:
    """Build the condition for local time hour:minute under `sky`."""
    if sky not in SKIES:
        raise ValueError(f"sky must be one of {', '.join(SKIES)}, got {sky!r}")
    if not (6 <= hour <= 19 and 0 <= minute <= 59):
        raise ValueError(f"time must be between 06:00 and 19:59, got {hour:02d}:{minute:02d}")
    h = hour + minute / 60.0
    az, el = sun_position(h)
    s = max(math.sin(el), 0.0)
    dni = _clear_sky_sun(el)
    warm = min(1.0, max(0.0, math.degrees(el) / 25.0))  # 0 at the horizon, 1 when high
    sun_col = (0.55 + 0.45 * warm, 0.78 + 0.22 * warm, 1.0)  # B, G, R
    twilight = min(1.0, max(0.0, (math.degrees(el) + 6.0) / 12.0))  # 0 at -6 deg, 1 at +6 deg
    if sky == "sunny":
        sun = dni
        amb = 0.08 + 0.16 * s
        ambient = (amb * 1.25, amb * 1.05, amb * 0.85)
        zen, hor = (0.55, 0.36, 0.20), (0.80, 0.72, 0.62)
        glow, clouds, contrast, sat, bias = 1.0, 0.0, 1.12, 1.10, 0.0
        soft = 0.15
    elif sky == "partly-sunny":
        sun = dni * 0.8
        amb = 0.14 + 0.28 * s
        ambient = (amb * 1.15, amb * 1.05, amb * 0.95)
        zen, hor = (0.60, 0.45, 0.32), (0.85, 0.80, 0.74)
        glow, clouds, contrast, sat, bias = 0.7, 0.5, 1.05, 1.0, 0.0
        soft = 0.35
    elif sky == "overcast":
        sun = 0.0
        amb = 0.20 + 0.45 * s
        ambient = (amb, amb * 1.0, amb * 0.97)
        zen, hor = (0.78, 0.78, 0.76), (0.92, 0.92, 0.90)
        glow, clouds, contrast, sat, bias = 0.15, 0.85, 0.88, 0.72, 0.2
        soft = 1.0
    else:  # dusk
        sun = dni * 0.85
        amb = 0.006 + 0.09 * twilight + 0.1 * s
        ambient = (amb * 1.2, amb * 0.95, amb * 0.9)
        zen = (0.45 * twilight + 0.02, 0.25 * twilight + 0.01, 0.18 * twilight + 0.01)
        hor = (0.30 * twilight + 0.02, 0.45 * twilight + 0.02, 0.85 * twilight + 0.03)
        glow, clouds, contrast, sat, bias = 1.6, 0.25, 1.0, 0.85, -0.3
        soft = 0.4
    sky_scale = 0.35 + 0.9 * s if sky != "dusk" else 1.0
    return Condition(
        name=f"{hour:02d}:{minute:02d}-{sky}",
        hour=h,
        sky=sky,
        sun_azimuth=az,
        sun_elevation=el,
        sun_bgr=tuple(sun * c for c in sun_col),  # type: ignore[arg-type]
        ambient_bgr=ambient,
        sky_zenith_bgr=tuple(sky_scale * c for c in zen),  # type: ignore[arg-type]
        sky_horizon_bgr=tuple(sky_scale * c for c in hor),  # type: ignore[arg-type]
        sun_glow=glow,
        cloud_cover=clouds,
        contrast=contrast,
        saturation=sat,
        exposure_bias=bias,
        gain_max=12.0,
        noise_dn=1.2,
        shadow_softness_m=soft,
    )


def _presets() -> dict[str, Condition]:
    out: dict[str, Condition] = {}
    for hhmm, sky in (*TABLE_I, ("12:37", "sunny")):
        hh, mm = (int(v) for v in hhmm.split(":"))
        c = make_condition(hh, mm, sky)
        out[c.name] = c
    return dict(sorted(out.items()))


CONDITIONS: dict[str, Condition] = _presets()


def condition(name: str) -> Condition:
    """The preset `name`, or a synthesised condition for another well-formed ``HH:MM-sky``.

    Names are normalised to two-digit hours ("9:14-sunny" == "09:14-sunny").

    Raises
    ------
    ValueError
        For a malformed name (the message lists the presets and the format).
    """
    hh, mm, sky = parse_condition_name(name)
    key = f"{hh:02d}:{mm:02d}-{sky}"
    if key in CONDITIONS:
        return CONDITIONS[key]
    return make_condition(hh, mm, sky)
