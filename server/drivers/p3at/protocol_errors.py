"""The ARCOS codec's errors: who is at fault (h11 style).

`P3atLocalProtocolError`: we tried to encode something illegal. `P3atRemoteProtocolError`:
the peer sent something illegal; `ConfigPacketError` narrows it to a CONFIGpac that cannot be
parsed (the driver fails its connect on it). Kept apart from `protocol` so that the packet
modules (`protocol`, `config_packet`) share them without importing each other in a circle.
"""

from __future__ import annotations


class P3atProtocolError(Exception):
    """Base of the codec's errors."""


class P3atLocalProtocolError(P3atProtocolError, ValueError):
    """We tried to build an illegal packet (value out of range, string too long)."""


class P3atRemoteProtocolError(P3atProtocolError):
    """The peer sent something illegal (impossible count, bad checksum, malformed body)."""


class ConfigPacketError(P3atRemoteProtocolError):
    """A CONFIGpac (type 0x20) that cannot be parsed: it ends inside a field, or a string
    field lacks its NUL terminator."""
