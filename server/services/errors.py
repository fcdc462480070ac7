"""Domain errors of the services layer (never HTTP: the API maps them to status codes).

`NotFound` -> 404, `Conflict` -> 409, `InvalidRequest` -> 422, `HardwareUnavailable` -> 503.
"""

from __future__ import annotations


class ServiceError(Exception):
    """Base of every services error."""


class NotFound(ServiceError):
    """No route, run or reference set with that id."""


class Conflict(ServiceError):
    """The request clashes with what the runtime is doing (e.g. already teaching)."""


class InvalidRequest(ServiceError):
    """The request is malformed or meaningless (bad parameter, unknown condition...)."""


class HardwareUnavailable(ServiceError):
    """The robot or camera is missing, not open, or the request needs the simulator."""


class NotAtStart(Conflict):
    """A run was asked for where the robot is not at the route's start; `hint` says what to
    do about it."""

    def __init__(self, detail: str, hint: str) -> None:
        super().__init__(detail, hint)  # both in `args`: it pickles (evaluation workers)
        self.hint = hint

    def __str__(self) -> str:
        return str(self.args[0])
