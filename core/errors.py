"""Navigation errors raised by the core.

Bad input (wrong shapes, dtypes, NaN odometry, bad parameters) raises the builtin
`ValueError` / `TypeError` with a message that names the argument. Domain failures derive
from `NavigationError`.
"""

from __future__ import annotations


class NavigationError(Exception):
    """Base class of the navigation core's domain errors."""


class InvalidRoute(NavigationError, ValueError):
    """A route (or teaching log) cannot be navigated: e.g. fewer than 2 references."""


class LocalisationLost(NavigationError):
    """The along-route localisation no longer supports a reliable estimate."""


class FailedToMakeProgress(NavigationError):
    """The robot has not advanced along the route for too long."""
