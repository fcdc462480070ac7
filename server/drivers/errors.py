"""The driver exception tree: what failed, in the driver's terms (never HTTP)."""

from __future__ import annotations


class DriverError(Exception):
    """Base of every hardware driver error."""


class DriverInitError(DriverError):
    """The device could not be opened or the handshake failed."""


class DriverIOError(DriverError):
    """Reading from or writing to an open device failed (port gone, cable pulled)."""


class DriverTimeout(DriverError):
    """The device went silent for longer than allowed."""


class LinkLost(DriverTimeout):
    """No robot status packet (SIP) arrived within the link timeout."""


class CameraStale(DriverTimeout):
    """The newest camera frame is older than the allowed frame age."""
