"""Golden ARCOS byte vectors from ../shared/notes/p3at-protocol.md (captured on AMRISim)."""

from __future__ import annotations

SYNC2_REPLY = bytes.fromhex(
    "FA FB 18 02 41 4D 52 49 53 69 6D 00 50 69 6F 6E 65 65 72 00 70 33 61 74 00 E7 BA"
)
SIP_IDLE = bytes.fromhex(
    "FA FB 26 32 00 00 00 00 00 00 00 00 00 00 82 00 00 00 00 01 00 00 00 00 00 00 "
    "FF FF 82 00 00 00 00 00 00 00 00 81 00 B5 03"
)
SIP_MOVING = bytes.fromhex(
    "FA FB 26 32 66 03 00 00 00 00 2C 01 2C 01 82 00 00 00 00 01 00 00 00 00 00 00 "
    "FF FF 82 00 00 00 00 00 00 00 00 81 00 BA C1"
)
VEL2_RAW_TWOS_COMPLEMENT = bytes.fromhex("FA FB 06 20 3B 0A F6 2B 31")
