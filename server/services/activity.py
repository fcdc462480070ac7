"""What the robot is doing — idle, teaching or repeating — behind one lock.

Teaching and repeating exclude each other and the simulator's teleport, so the parts that
start them (`TeachController`, `RunController`) and the runtime check and change the one
`Activity` under its `lock`. Never hold it while waiting on the robot gate's lock: the gate
is taken first when both are needed.
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING

from server.services.errors import Conflict
from server.services.models import Mode

if TYPE_CHECKING:
    from server.services.run import RunSession
    from server.services.teach import TeachSession


class Activity:
    """The active teaching session or run (at most one of them), guarded by `lock`."""

    def __init__(self) -> None:
        self.lock = threading.RLock()
        self.teach: TeachSession | None = None
        self.run: RunSession | None = None
        self.deleting: set[int] = set()  # routes whose deletion is in progress

    def mode(self) -> Mode:
        with self.lock:
            if self.run is not None:
                return "repeating"
            if self.teach is not None:
                return "teaching"
            return "idle"

    def busy(self) -> bool:
        """Teaching or repeating."""
        with self.lock:
            return self.run is not None or self.teach is not None

    def require_idle(self, action: str) -> None:
        """`Conflict` ("cannot <action> while teaching") unless idle."""
        with self.lock:
            if self.run is not None or self.teach is not None:
                raise Conflict(f"cannot {action} while {self.mode()}")
