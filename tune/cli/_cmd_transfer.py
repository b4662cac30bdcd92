"""``robustwalk transfer RUN_DIR``: a run's best and start weights on other targets."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ._args import format_weights
from ._cmd_evaluate import add_pool_arguments, format_summary, progress_bar


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "transfer",
        help="a run's best and start weights on held-out draws, the other simulator, "
        "another robot",
        description="Evaluate the best and the start weights of the tuning run in RUN_DIR "
        "on each target: a simulator (pybullet, mujoco), a built-in robot (g1, talos) or "
        "a robot TOML file, "
        "seed:N (the run's scenario with other draws), or a preset / scenario file (its "
        "disturbances with the run's weights). Default targets: seed:<run seed + 1>, the "
        "other simulator, the other robot.",
    )
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="a tuning run directory")
    p.add_argument(
        "--to",
        nargs="+",
        action="extend",
        default=[],
        metavar="TARGET",
        help="targets (simulator, robot, seed:N, preset or file)",
    )
    add_pool_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .._evaluate import default_targets, resolve_target, transfer
    from .._optimize import load_run

    loaded = load_run(args.run_dir)
    base = loaded.scenario.replace(seed=loaded.seed)
    targets = args.to or default_targets(base, loaded.seed)
    for t in targets:  # every target checked before anything runs
        resolve_target(base, t)
    bar, tick = progress_bar(2 * len(targets) * args.episodes, "transfer")
    try:
        rows = transfer(
            args.run_dir,
            targets,
            episodes=args.episodes,
            workers=args.workers,
            dask=args.dask,
            cvar_level=args.cvar,
            callback=tick,
        )
    finally:
        bar.close()
    if args.json:
        print(json.dumps({"rows": [r.to_dict() for r in rows]}, default=float))
        return 0
    print(f"{loaded.scenario.name} run {args.run_dir} (seed {loaded.seed}):")
    width = max(len(r.target) for r in rows)
    for r in rows:
        weights = format_weights(r.weights)
        print(f"{r.label:5s} on {r.target:{width}s} ({r.backend}, {r.robot}, seed {r.seed}; "
              f"{weights}): {format_summary(r)}")
    return 0
