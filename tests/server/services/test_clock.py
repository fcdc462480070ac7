"""SimClock: simulated time at a scale of wall time."""

from __future__ import annotations

import time

import pytest

from server.drivers.clock import Clock, WallClock
from server.sim.clock import SimClock

#: Latencies and rates on the wall clock: `make test` runs these alone.
pytestmark = pytest.mark.serial


def test_sim_clock_runs_at_its_scale() -> None:
    clock = SimClock(20.0, start_s=100.0)
    w0, s0 = time.monotonic(), clock.now()
    assert s0 >= 100.0
    time.sleep(0.05)
    ds, dw = clock.now() - s0, time.monotonic() - w0
    assert ds == pytest.approx(20.0 * dw, rel=0.2)


def test_sleep_takes_sim_seconds() -> None:
    clock = SimClock(50.0)
    t0 = clock.now()
    w0 = time.monotonic()
    clock.sleep(1.0)
    assert clock.now() - t0 >= 1.0
    assert time.monotonic() - w0 < 0.5


def test_set_time_scale_is_continuous() -> None:
    clock = SimClock(1000.0)
    time.sleep(0.05)  # 50 s simulated: a clock that restarted its count would jump by that
    t0 = time.monotonic()
    before = clock.now()
    clock.set_time_scale(1.0)
    after = clock.now()
    wall = time.monotonic() - t0
    # no jump: at most what 1000x the wall time between the readings allows (a loaded
    # machine can take milliseconds between them)
    assert 0 <= after - before <= 1000.0 * wall + 1e-6
    assert clock.time_scale == 1.0
    assert clock.wall_seconds(3.0) == 3.0


@pytest.mark.parametrize("bad", [0.0, -1.0, float("inf"), float("nan")])
def test_bad_scale_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="time_scale"):
        SimClock(bad)


def test_clocks_satisfy_the_protocol() -> None:
    assert isinstance(SimClock(), Clock) and isinstance(WallClock(), Clock)
    wall = WallClock()
    assert wall.time_scale == 1.0 and wall.now() <= time.monotonic()


def test_lockstep_time_moves_only_when_advanced() -> None:
    clock = SimClock(1000.0)
    clock.begin_lockstep()
    t0 = clock.now()
    time.sleep(0.02)
    assert clock.now() == t0 and clock.lockstep
    clock.advance_to(t0 + 0.5)
    assert clock.now() == t0 + 0.5
    clock.advance_to(t0)  # never backwards
    assert clock.now() == t0 + 0.5
    clock.end_lockstep()
    assert not clock.lockstep and clock.now() >= t0 + 0.5


def test_lockstep_sleep_waits_for_the_driver() -> None:
    import threading

    clock = SimClock(1.0)
    clock.begin_lockstep()
    t0 = clock.now()
    woke: list[float] = []
    sleeper = threading.Thread(target=lambda: (clock.sleep(1.0), woke.append(clock.now())))
    sleeper.start()
    for k in range(1, 6):
        time.sleep(0.01)
        clock.advance_to(t0 + 0.25 * k)
    sleeper.join(timeout=5.0)
    assert woke and woke[0] >= t0 + 1.0


def test_advance_outside_lockstep_is_an_error() -> None:
    with pytest.raises(RuntimeError, match="lockstep"):
        SimClock().advance_to(5.0)
