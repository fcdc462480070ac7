"""Lighting presets of the paper's Table I: names, parsing, sun geometry."""

from __future__ import annotations

import math

import pytest

from server.sim.conditions import CONDITIONS, SKIES, TABLE_I, TEACHING_CONDITION, condition


def test_table_one_presets_and_teaching_condition() -> None:
    names = {f"{t}-{s}" for t, s in TABLE_I}
    assert len(TABLE_I) == 23 and len(names) == 23
    assert names | {TEACHING_CONDITION} == set(CONDITIONS)
    assert TEACHING_CONDITION == "12:37-sunny"
    assert min(CONDITIONS) == "09:14-sunny" and max(CONDITIONS) == "17:57-dusk"
    assert {c.sky for c in CONDITIONS.values()} == set(SKIES)
    assert all(c.name == n for n, c in CONDITIONS.items())


def test_names_parse_and_normalise() -> None:
    assert condition("9:14-sunny") is CONDITIONS["09:14-sunny"]
    assert condition(" 12:37-sunny ") is CONDITIONS["12:37-sunny"]
    other = condition("14:29-sunny")  # Fig. 18's reference time: synthesised, not a preset
    assert other.name == "14:29-sunny" and other.name not in CONDITIONS


@pytest.mark.parametrize("bad", ["12:37-rainy", "25:00-sunny", "12:61-sunny", "noon", "", "12:37"])
def test_bad_names_list_the_valid_ones(bad: str) -> None:
    with pytest.raises(ValueError) as info:
        condition(bad)
    text = str(info.value)
    assert "12:37-sunny" in text and "partly-sunny" in text and "HH:MM-sky" in text


def test_time_outside_daylight_is_rejected() -> None:
    with pytest.raises(ValueError, match="06:00"):
        condition("03:00-sunny")


def test_sun_moves_east_north_west_and_sets_at_dusk() -> None:
    morning, noon, afternoon = (
        CONDITIONS[n] for n in ("09:14-sunny", "12:37-sunny", "15:21-sunny")
    )
    # southern hemisphere: the noon sun is in the north (+y), morning east (+x), afternoon west
    assert abs(math.degrees(noon.sun_azimuth) - 90.0) < 20.0
    assert math.cos(morning.sun_azimuth) > 0.5 and math.cos(afternoon.sun_azimuth) < -0.5
    assert noon.sun_elevation > morning.sun_elevation > 0
    assert noon.sun_elevation > afternoon.sun_elevation > 0
    assert CONDITIONS["17:34-dusk"].sun_elevation < 0 < CONDITIONS["16:47-dusk"].sun_elevation


def test_sky_types_light_differently() -> None:
    sunny, overcast, dusk = (CONDITIONS[n] for n in ("13:11-sunny", "13:57-overcast", "17:57-dusk"))
    assert sunny.casts_shadows and not overcast.casts_shadows and not dusk.casts_shadows
    assert max(overcast.sun_bgr) == 0.0
    assert sum(dusk.ambient_bgr) < 0.2 * sum(overcast.ambient_bgr)
    assert overcast.saturation < sunny.saturation and overcast.contrast < sunny.contrast
