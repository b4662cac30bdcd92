"""``robustwalk scenarios``: the presets, one line each (or one preset as TOML)."""

from __future__ import annotations

import argparse

from .._presets import PRESETS, load_scenario
from .._scenario import scenario_to_toml


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "scenarios",
        help="list the scenario presets",
        description="List the paper's scenarios; --toml NAME prints one as a TOML file to edit.",
    )
    p.add_argument(
        "--toml",
        metavar="SCENARIO",
        help="print this preset (or TOML file) as TOML, a starting point for your own",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.toml:
        print(scenario_to_toml(load_scenario(args.toml)), end="")
        return 0
    width = max(len(n) for n in PRESETS)
    for name, s in PRESETS.items():
        print(f"{name:{width}s}  {s.description}")
    return 0
