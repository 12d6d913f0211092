"""Command line: ``python -m atid_jax SUBCOMMAND ...``.

Each subcommand lives in its own module exposing ``register(subparsers)``, which adds a parser
whose ``func(args) -> int`` runs it. Errors derived from `AtidError` are printed as one line on
stderr with exit code 2 (``--debug`` shows the traceback). With the ATID_JAX_COORDINATOR,
ATID_JAX_NUM_PROCESSES and ATID_JAX_PROCESS_ID variables set, each command runs as one process of
a multi-process job (`atid_jax.distributed`, docs/sharding.md).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from . import distributed
from .commands._common import one_line_errors
from .errors import AtidError

# subcommand modules, in the order they appear in --help; a missing optional one is skipped
_SUBCOMMANDS = (
    "atid_jax.commands.simulate",
    "atid_jax.commands.sweep",
    "atid_jax.commands.sensitivity",
    "atid_jax.commands.report",
    "atid_jax.identify.command",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m atid_jax",
        description="Differentiable simulator of an ATID suspension with a ball-screw inerter actuator.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    one_line_errors(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in _SUBCOMMANDS:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name is not None and name.startswith(exc.name):
                continue
            raise
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    try:
        args = parser.parse_args(argv)
        # one process of a multi-process job when ATID_JAX_COORDINATOR etc. are set
        # (docs/sharding.md); before the subcommand first asks JAX for devices
        distributed.initialize()
        return int(args.func(args) or 0)
    except AtidError as exc:
        if debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
