"""The ``singularity-osc`` command line.

Each sub-command lives in its own module with ``add_parser(subparsers)`` and
``run(args) -> int``. A ``CliError`` becomes a one-line message and exit code 2.
"""

from __future__ import annotations

import os

# Before numpy loads: BLAS threads only add overhead on 6 x 7 matrices.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import sys

from singularity_osc import __version__
from singularity_osc.cli import (
    bench,
    campaign,
    compare,
    demo,
    inspect,
    simulate,
    survey,
    teleop,
)
from singularity_osc.cli.common import CliError

_COMMANDS = (inspect, demo, simulate, compare, campaign, bench, survey, teleop)


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line (``prog: error: message``), like ``CliError``;
    ``--help`` still prints the usage."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="singularity-osc",
        description="Operational space control through kinematic singularities.",
    )
    parser.add_argument("--version", action="version", version=__version__)
    subparsers = parser.add_subparsers(
        dest="command", metavar="COMMAND", parser_class=_Parser
    )
    subparsers.required = True
    for command in _COMMANDS:
        command.add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except CliError as e:
        print(f"singularity-osc {args.command}: error: {e}", file=sys.stderr)
        return 2
