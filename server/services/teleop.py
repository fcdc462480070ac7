"""`TeleopGate`: who drives by hand, the dead-man watchdog, and the teleop clamps.

One client at a time holds teleop. The rules, on the wall clock (`time.monotonic`) and, with
a `clock` (the runtime's: the simulator's in lockstep), on that clock too: a silence counts
only once it has lasted on both, so a scripted operator whose simulated time stands still
while the machine is busy is not tripped by the wall clock alone (its teachings stay the
same on every invocation), and a real robot (whose clock is the wall's) sees no change:

- a command from a client takes the role when nobody holds it, or when the holder has sent
  nothing for `holder_idle_s` (2 s); otherwise the client is told who holds it (`TeleopBusy`);
- `takeover()` takes the role at any time (the page asks the operator to confirm first);
- the holder that loses the role, for any reason, is told (a ``revoked`` event);
- the dead-man: `deadman_s` (0.35 s) after the holder's last command, a moving robot is braked
  at its maximum deceleration; so is a zero command, a released holder and a dropped one;
- `drop()` (E-STOP, a run starting, the simulator reset) takes the role from whoever has it.

Events reach the clients through `subscribe()`; callbacks run on the thread that caused them
and must not block (the WebSocket layer hands them to its event loop).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from server.services.command import EstopLatched, RobotGate
from server.services.errors import Conflict, InvalidRequest

log = logging.getLogger(__name__)

TeleopListener = Callable[[dict[str, Any]], None]


class TeleopBusy(Conflict):
    """Another client holds teleop."""

    def __init__(self, holder: str) -> None:
        super().__init__(f"teleop is held by {holder}")
        self.holder = holder


@dataclass(frozen=True, slots=True)
class TeleopLimits:
    """Teleop clamps (m/s, rad/s) and the dead-man and holder timeouts (wall-clock s)."""

    v_mps: float
    w_radps: float
    deadman_s: float
    holder_idle_s: float


class TeleopGate:
    """The teleop holder, its dead-man watchdog and clamps.

    Parameters
    ----------
    gate:
        The robot's command door (sends, brakes, knows the E-STOP latch).
    limits:
        Clamps and timeouts.
    refusal:
        Returns why teleop is not allowed right now (an autonomous run is active), or None.
    speed_limit:
        The console's speed limit now (m/s); teleop never exceeds it.
    on_stop:
        Told why teleop stopped the robot (dead-man, a holder gone, dropped).
    """

    def __init__(
        self,
        gate: RobotGate,
        limits: TeleopLimits,
        *,
        refusal: Callable[[], str | None] = lambda: None,
        speed_limit: Callable[[], float] = lambda: math.inf,
        on_stop: Callable[[str], None] = lambda reason: None,
        clock: Callable[[], float] | None = None,
    ) -> None:
        self.gate = gate
        self._clock = clock
        self.limits = limits
        self._refusal = refusal
        self._speed_limit = speed_limit
        self._on_stop = on_stop
        self._lock = threading.Lock()
        self._holder: str | None = None
        self._last_s = 0.0
        self._last_clock_s = 0.0  # the same moment on `clock`
        self._moving = False
        self._listeners: dict[str, TeleopListener] = {}
        self._stop_event = threading.Event()
        self._thread: threading.Thread | None = None
        #: wall-clock (monotonic) time of the last dead-man trip, for tests and the log
        self.last_trip_s: float | None = None

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Start the dead-man watchdog thread (idempotent)."""
        if self._thread is not None:
            return
        self._thread = threading.Thread(target=self._watch, name="retrace-teleop", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop_event.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    # ------------------------------------------------------------------ clients
    def subscribe(self, client_id: str, listener: TeleopListener) -> Callable[[], None]:
        """Deliver this client's events to `listener`; returns the unsubscribe call."""
        with self._lock:
            self._listeners[client_id] = listener

        def unsubscribe() -> None:
            with self._lock:
                if self._listeners.get(client_id) is listener:
                    del self._listeners[client_id]

        return unsubscribe

    @property
    def holder(self) -> str | None:
        """The client holding teleop (None when nobody has sent for `holder_idle_s`)."""
        with self._lock:
            if self._holder is not None and self._idle_s() > self.limits.holder_idle_s:
                return None
            return self._holder

    def command(self, client_id: str, v_mps: float, omega_radps: float) -> tuple[float, float]:
        """Drive by hand; returns the clamped command sent (m/s, rad/s).

        Raises `InvalidRequest` for non-finite values, `Conflict` while teleop is not
        allowed, `EstopLatched` for a motion command while the E-STOP is latched (nobody
        takes the role then; a zero command brakes), `TeleopBusy` while another client
        holds it.
        """
        if not (math.isfinite(v_mps) and math.isfinite(omega_radps)):
            raise InvalidRequest("teleop velocities must be finite numbers")
        refusal = self._refusal()
        if refusal is not None:
            raise Conflict(refusal)
        v, w = self.clamp(v_mps, omega_radps)
        revoked: str | None = None
        with self.gate.lock:
            if self.gate.latched:  # nobody takes the role while latched; a zero still brakes
                self.gate.brake()
                if v == 0.0 and w == 0.0:
                    return v, w
                raise EstopLatched("the E-STOP is latched: release it before driving")
            with self._lock:
                holder = self._holder
                if holder is not None and holder != client_id:
                    if self._idle_s() <= self.limits.holder_idle_s:
                        raise TeleopBusy(holder)
                    revoked = holder
                self._holder = client_id
                self._last_s = time.monotonic()
                self._last_clock_s = self._clock_now()
                self._moving = v != 0.0 or w != 0.0
            if v == 0.0 and w == 0.0:
                self.gate.brake()
            else:
                # a send that fails leaves `_moving` set: the robot may still be moving on
                # its previous command, so the dead-man must still brake it
                self.gate.send(v, w)
        if revoked is not None:
            self._tell(revoked, {"type": "revoked", "holder": client_id,
                                 "reason": f"idle; taken over by {client_id}"})
        return v, w

    def clamp(self, v_mps: float, omega_radps: float) -> tuple[float, float]:
        """Clamp to the teleop limits and the console's speed limit (m/s, rad/s)."""
        v_max = min(self.limits.v_mps, self._speed_limit())
        w_max = self.limits.w_radps
        return max(-v_max, min(v_max, v_mps)), max(-w_max, min(w_max, omega_radps))

    def takeover(self, client_id: str) -> str | None:
        """Take teleop from whoever holds it (the robot is braked first); returns the
        previous holder. Logged. Refused (`EstopLatched`, `Conflict`) while the E-STOP is
        latched or teleop is not allowed (an autonomous run)."""
        refusal = self._refusal()
        if refusal is not None:
            raise Conflict(refusal)
        with self.gate.lock:
            if self.gate.latched:
                raise EstopLatched("the E-STOP is latched: release it before taking over")
            with self._lock:
                previous = self._holder
                self._holder = client_id
                self._last_s = time.monotonic()
                self._last_clock_s = self._clock_now()
                self._moving = False
            self.gate.brake()
        log.warning("teleop taken over by %s (from %s)", client_id, previous)
        if previous is not None and previous != client_id:
            self._tell(previous, {"type": "revoked", "holder": client_id,
                                  "reason": f"taken over by {client_id}"})
        return previous

    def release(self, client_id: str) -> bool:
        """`client_id` stops driving (its socket closed): brake if it held teleop."""
        with self.gate.lock:
            with self._lock:
                if self._holder != client_id:
                    return False
                was_moving, self._holder, self._moving = self._moving, None, False
            if self._refusal() is None:
                self.gate.brake()
        if was_moving:
            self._on_stop(f"teleop: {client_id} disconnected while driving")
        return True

    def drop(self, reason: str, *, brake: bool = True) -> str | None:
        """Take the role from whoever holds it (told `reason`); returns who held it."""
        with self.gate.lock:
            with self._lock:
                previous, self._holder, self._moving = self._holder, None, False
            if brake:
                self.gate.brake()
        if previous is not None:
            self._tell(previous, {"type": "revoked", "holder": None, "reason": reason})
        return previous

    def broadcast(self, event: dict[str, Any]) -> None:
        """Send an event to every subscribed client (E-STOP latched / released)."""
        with self._lock:
            listeners = list(self._listeners.values())
        for listener in listeners:
            _deliver(listener, event)

    # ------------------------------------------------------------------ watchdog
    def check_deadman(self, now_s: float | None = None) -> bool:
        """Brake a moving robot whose holder has been silent for `deadman_s`, and drop a
        holder silent for `holder_idle_s`; returns True when it braked."""
        now = time.monotonic() if now_s is None else now_s
        tripped = False
        idle_holder: str | None = None
        with self.gate.lock:
            with self._lock:
                silent = now - self._last_s
                if self._clock is not None:  # silent on both clocks (the module docstring)
                    silent = min(silent, self._clock() - self._last_clock_s)
                if self._holder is not None and self._moving and silent > self.limits.deadman_s:
                    self._moving = False
                    tripped = True
                if self._holder is not None and silent > self.limits.holder_idle_s:
                    idle_holder, self._holder = self._holder, None
            if tripped and self._refusal() is None:
                self.gate.brake()
                self.last_trip_s = now
        if tripped:
            log.info("teleop dead-man: no command for %.2f s; braked", silent)
            self._on_stop(f"teleop dead-man: no command for {self.limits.deadman_s:g} s")
        if idle_holder is not None:
            self._tell(idle_holder, {"type": "revoked", "holder": None,
                                     "reason": f"no command for {self.limits.holder_idle_s:g} s"})
        return tripped

    def _watch(self) -> None:
        while not self._stop_event.wait(0.01):
            try:
                self.check_deadman()
            except Exception:  # the watchdog must never die
                log.exception("teleop watchdog error")

    # ------------------------------------------------------------------ helpers
    def _idle_s(self) -> float:
        return time.monotonic() - self._last_s

    def _clock_now(self) -> float:
        return time.monotonic() if self._clock is None else self._clock()

    def _tell(self, client_id: str, event: dict[str, Any]) -> None:
        with self._lock:
            listener = self._listeners.get(client_id)
        if listener is not None:
            _deliver(listener, event)


def _deliver(listener: TeleopListener, event: dict[str, Any]) -> None:
    try:
        listener(event)
    except Exception:
        log.debug("teleop listener failed", exc_info=True)
