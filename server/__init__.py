"""Retrace server: configuration, drivers, simulator, services, API, live view and CLI."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("retrace")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+source"
