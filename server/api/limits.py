"""Rate and size limits for requests and WebSocket messages."""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Largest teleop message accepted (bytes); a command is ~60 bytes.
TELEOP_MAX_MESSAGE_BYTES = 512
#: Teleop messages per second allowed on average (the page sends 20 Hz) and burst size.
TELEOP_RATE_PER_S = 50.0
TELEOP_BURST = 25
#: Telemetry clients only send pings; anything more is refused.
TELEMETRY_MAX_MESSAGE_BYTES = 256
TELEMETRY_RATE_PER_S = 5.0
#: The proxied viser client sends camera moves and GUI events.
VISER_MAX_MESSAGE_BYTES = 1 << 20
VISER_RATE_PER_S = 300.0
VISER_BURST = 600


@dataclass(slots=True)
class TokenBucket:
    """A token bucket: `take(now)` is True while the average rate stays within `rate_per_s`.

    Parameters
    ----------
    rate_per_s:
        Refill rate (tokens per second).
    burst:
        Bucket size (tokens); the bucket starts full.
    """

    rate_per_s: float
    burst: float
    _tokens: float = math.nan
    _last_s: float = math.nan

    def __post_init__(self) -> None:
        if not (self.rate_per_s > 0 and self.burst >= 1):
            raise ValueError("rate_per_s must be > 0 and burst >= 1")
        self._tokens = float(self.burst)

    def take(self, now_s: float) -> bool:
        """Spend one token at time `now_s` (s, monotonic); False when the bucket is empty."""
        if not math.isnan(self._last_s):
            elapsed = max(0.0, now_s - self._last_s)
            self._tokens = min(float(self.burst), self._tokens + elapsed * self.rate_per_s)
        self._last_s = now_s
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False

#: Largest recording `POST /api/routes/import` accepts (bytes): ~25 min of 640x480 raw
#: frames at 2 Hz, or hours of unwarped panoramas. Other request bodies stay at
#: `AccessPolicy.max_body_bytes` (64 KiB).
IMPORT_MAX_BYTES = 512 * 1024 * 1024
#: Paths whose request bodies may be up to `IMPORT_MAX_BYTES` (uploads).
UPLOAD_PATHS = frozenset({"/api/routes/import"})
