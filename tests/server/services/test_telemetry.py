"""Telemetry: latest value per topic, thread and asyncio subscribers, publish never raises."""

from __future__ import annotations

import asyncio
import contextlib
import threading

import numpy as np

from server.services.telemetry import Telemetry


def test_latest_value_per_topic_and_changed_only() -> None:
    tel = Telemetry()
    tel.publish("pose", 1)
    sub = tel.subscribe()
    assert sub.latest() == {"pose": 1}  # current state counts as changed once
    assert sub.latest() == {}
    for i in range(5):
        tel.publish("pose", i)
    tel.publish("run", "x")
    assert sub.latest() == {"pose": 4, "run": "x"}
    assert tel.get("pose") == 4 and tel.get("nothing", "d") == "d"
    assert tel.snapshot(["run", "absent"]) == {"run": "x"}


def test_topic_filter() -> None:
    tel = Telemetry()
    sub = tel.subscribe(["nav"])
    tel.publish("pose", 1)
    tel.publish("nav", {"a": 1})
    assert sub.latest() == {"nav": {"a": 1}}


def test_wait_sync_wakes_on_publish_from_another_thread() -> None:
    tel = Telemetry()
    sub = tel.subscribe()
    timer = threading.Timer(0.05, tel.publish, args=("status", "ok"))
    timer.start()
    got = sub.wait_sync(timeout_s=5.0)
    timer.join()
    assert got == {"status": "ok"}
    assert sub.wait_sync(timeout_s=0.01) == {}


def test_async_wait_wakes_on_publish_from_a_thread() -> None:
    tel = Telemetry()
    image = np.zeros((2, 3), np.uint8)

    async def main() -> dict[str, object]:
        sub = tel.subscribe()
        threading.Timer(0.05, tel.publish, args=("panorama", image)).start()
        return await sub.wait(timeout_s=5.0)

    got = asyncio.run(main())
    assert got["panorama"] is image


def test_async_wait_times_out_empty() -> None:
    tel = Telemetry()

    async def main() -> dict[str, object]:
        return await tel.subscribe().wait(timeout_s=0.02)

    assert asyncio.run(main()) == {}


def test_publish_never_raises_when_a_subscriber_loop_is_gone() -> None:
    tel = Telemetry()
    sub = tel.subscribe()

    async def register_and_leave() -> None:
        task = asyncio.ensure_future(sub.wait(timeout_s=10.0))
        await asyncio.sleep(0.01)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task

    loop = asyncio.new_event_loop()
    loop.run_until_complete(register_and_leave())
    loop.close()
    sub._async_waiters.append((loop, asyncio.Event()))  # a stale waiter on a closed loop
    tel.publish("status", 1)  # must not raise
    assert tel.get("status") == 1 and tel.errors == 0


def test_closed_subscription_stops_receiving() -> None:
    tel = Telemetry()
    with tel.subscribe() as sub:
        tel.publish("a", 1)
    assert sub.closed
    assert sub not in tel._subs
