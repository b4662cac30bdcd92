"""The ``robustwalk`` command line and the benchmarks, on top of `tune`'s tuning method.

Each subcommand lives in its own module ``tune/cli/_cmd_<name>.py`` exposing
``register(subparsers)`` that adds its parser and sets ``func`` (called with the parsed
arguments, returning an exit code). Benchmarks are ``robustwalk bench NAME`` with
``tune/cli/_bench_<name>.py`` exposing ``run(args) -> dict`` and ``add_arguments(parser)``.
The options several commands share are parsed in ``tune/cli/_args.py``.

User errors (bad values, missing files, infeasible requests) print one line to stderr
and exit with code 2; nothing is written in that case.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import sys
from collections.abc import Sequence

#: Subcommands, in the order ``--help`` lists them.
COMMANDS: tuple[str, ...] = (
    "plan", "walk", "compare", "tune", "evaluate", "transfer", "report", "reproduce", "scenarios",
    "bench",
)
#: Benchmarks ``robustwalk bench NAME`` knows.
BENCHES: tuple[str, ...] = ("planner", "sim", "ilqg", "mpc", "tune")
#: Options whose value is a comma-separated vector that may start with a minus sign
#: (``--push -60,0,0@4.9:0.2``, a backward push): argparse would read such a value as an
#: option and stop with "expected one argument".
_SIGNED_VECTORS: frozenset[str] = frozenset({"--push", "--push-direction"})


class CLIError(Exception):
    """A user error found by the CLI layer: printed as one line, exit code 2."""


def _user_errors() -> tuple[type[BaseException], ...]:
    """Every package's exception root: these are the user's to fix, not tracebacks."""
    import planner
    import robots
    import sim
    import wbc

    from .._errors import TuneError

    return (CLIError, robots.RobotError, planner.PlannerError, wbc.WBCError, sim.SimError,
            TuneError)


def _bench_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark and print its figures")
    bench_sub = p.add_subparsers(dest="bench", metavar="NAME", required=True)
    for name in BENCHES:
        module = importlib.import_module(f"{__name__}._bench_{name}")
        bp = bench_sub.add_parser(name, help=(module.__doc__ or "").strip().splitlines()[0])
        bp.add_argument("--json", action="store_true", help="print one JSON object")
        module.add_arguments(bp)
        bp.set_defaults(func=_run_bench(module))


def _run_bench(module):
    def run(args: argparse.Namespace) -> int:
        result = module.run(args)
        if args.json:
            print(json.dumps(result, default=float))
        else:
            width = max(len(k) for k in result)
            for key, value in result.items():
                if isinstance(value, float):
                    value = f"{value:.4g}"
                print(f"{key:{width}s}  {value}")
        return 0

    return run


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="robustwalk",
        description="Robust humanoid locomotion: plan, walk, tune the planner weights.",
    )
    from robots import __version__

    parser.add_argument("--version", action="version", version=f"robustwalk {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        if name == "bench":
            _bench_command(sub)
            continue
        importlib.import_module(f"{__name__}._cmd_{name}").register(sub)
    return parser


def _join_signed_vectors(argv: Sequence[str]) -> list[str]:
    """``--push -60,0,0@4.9:0.2`` as ``--push=-60,0,0@4.9:0.2`` (see `_SIGNED_VECTORS`)."""
    out: list[str] = []
    items = list(argv)
    i = 0
    while i < len(items):
        item = items[i]
        value = items[i + 1] if i + 1 < len(items) else ""
        if item in _SIGNED_VECTORS and len(value) > 1 and value[0] == "-" and (
            value[1].isdigit() or value[1] == "."
        ):
            out.append(f"{item}={value}")
            i += 2
            continue
        out.append(item)
        i += 1
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(_join_signed_vectors(sys.argv[1:] if argv is None else argv))
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.func(args) or 0)
    except _user_errors() as e:
        print(f"robustwalk {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("robustwalk: interrupted", file=sys.stderr)
        return 130

