"""A run says so when it repeats a route under another simulator preset than it was taught
under (`server.services.sim_preset`)."""

from __future__ import annotations

from server.services.sim_preset import INFO_KEY, preset_notice, taught_info


def test_a_route_keeps_the_preset_it_was_taught_under_on_the_simulator_only() -> None:
    assert taught_info("campus") == {INFO_KEY: "campus"}
    assert taught_info(None) == {}  # taught on a robot


def test_a_run_under_another_preset_says_how_to_repeat_the_route_as_taught() -> None:
    assert preset_notice("campus", taught_info("campus"), "campus") is None
    assert preset_notice(None, {}, "campus") is None  # taught on a robot
    assert preset_notice("campus", taught_info("easy"), None) is None  # run on a robot
    notice = preset_notice("campus", taught_info("easy"), "campus")
    assert notice is not None and "'easy'" in notice and "--realism easy" in notice
    back = preset_notice("campus", taught_info("campus"), "easy")
    assert back is not None and "--realism campus" in back
    # taught before the preset was kept: under easy, then the only one
    old = preset_notice("campus", {}, "campus")
    assert old is not None and "--realism easy" in old
    assert preset_notice("campus", {}, "easy") is None
