"""`with device:` opens the device and closes it even when the block raises."""

from __future__ import annotations

import pytest

from server.drivers.base import OpenCloseContext


class Device(OpenCloseContext):
    def __init__(self) -> None:
        self.calls: list[str] = []

    def open(self) -> None:
        self.calls.append("open")

    def close(self) -> None:
        self.calls.append("close")


def test_the_block_sees_an_open_device_and_it_is_closed_afterwards() -> None:
    with Device() as device:
        assert device.calls == ["open"]
    assert device.calls == ["open", "close"]


def test_the_device_is_closed_when_the_block_raises() -> None:
    device = Device()
    with pytest.raises(RuntimeError, match="cable pulled"), device:
        raise RuntimeError("cable pulled")
    assert device.calls == ["open", "close"]


def test_a_device_that_forgets_open_says_so() -> None:
    with pytest.raises(NotImplementedError):
        OpenCloseContext().__enter__()
