"""Subcommands of `retrace`; see `server.cli`."""
