"""The `retrace` command line: one subcommand per module in `server.commands`.

Each module in `COMMAND_MODULES` exposes `add_parser(subparsers)`, which registers its
subcommand and sets `func(args) -> int` as the parser default. Modules import their heavy
dependencies inside `func`, so `retrace --help` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from server import __version__

COMMAND_MODULES: tuple[str, ...] = (
    "server.commands.serve",
    "server.commands.eval",
    "server.commands.replay",
    "server.commands.export",
    "server.commands.importing",
    "server.commands.robot",
    "server.commands.sim",
    "server.commands.match",
    "server.commands.unwarp",
    "server.commands.camera",
    "server.commands.bench",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="retrace",
        description="Visual teach-and-repeat route following (Zhang & Kleeman).",
    )
    parser.add_argument("--version", action="version", version=f"retrace {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module_name in COMMAND_MODULES:
        importlib.import_module(module_name).add_parser(subparsers)
    return parser


#: BLAS threads of the process unless the environment names them. Our matrix products are
#: small (the ICC's (K, 2F) @ (2F, L), the global localisation's batches); OpenBLAS threads
#: that wait for a core on a busy 2-core machine made them several times slower (issue 19:
#: warm global localisation 68-84 ms against 10-37 ms with one thread at load 8), and one
#: thread gives bit-identical navigation. Set before numpy loads (commands import it late).
BLAS_THREADS_DEFAULT = "1"


def main(argv: Sequence[str] | None = None) -> int:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", BLAS_THREADS_DEFAULT)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except (FileNotFoundError, ValueError) as error:
        print(f"retrace {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
