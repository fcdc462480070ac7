"""Fail early, with a clear message, when the interpreter is older than Retrace needs."""

import sys

if sys.version_info < (3, 11):  # noqa: UP036 - runs under any python3
    sys.exit(
        f"Retrace needs Python >= 3.11; {sys.executable} is {sys.version.split()[0]}. "
        "Run `make PYTHON=python3.11 ...`."
    )
