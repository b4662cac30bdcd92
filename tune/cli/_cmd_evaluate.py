"""``robustwalk evaluate``: N episodes of one weight vector on a scenario, summarized."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from .._errors import TuneError
from ._args import format_weights, parse_robot, parse_simulator, positive_int


def cvar_level(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1], got {text!r}") from None
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"a CVaR level is in (0, 1], got {text!r}")
    return value


def _weight(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        if not sep or not name:
            raise ValueError
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}") from None


def add_pool_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--episodes", type=positive_int, required=True, help="episodes per weight vector"
    )
    p.add_argument(
        "--workers", type=positive_int, default=1, help="parallel episodes (default 1)"
    )
    p.add_argument(
        "--dask", metavar="ADDR", help="run episodes on a Dask scheduler, or 'local'"
    )
    p.add_argument(
        "--cvar",
        type=cvar_level,
        metavar="A",
        help="CVaR level reported (default: the scenario's cvar:A, else 0.2)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="success rate, mean and CVaR of J of one weight vector over N episodes",
        description="Run N episodes of one weight vector on SCENARIO (episode k draws its "
        "disturbances with the seed the k-th episode of a tuning run with that seed uses) "
        "and print the success rate with its 95 %% Wilson interval, mean and CVaR of J and "
        "a row per episode.",
    )
    p.add_argument("--scenario", required=True, help="a preset name or a scenario TOML file")
    for name in ("alpha", "beta", "gamma"):
        p.add_argument(f"--{name}", type=float, help=f"the tuned weight {name}")
    p.add_argument(
        "--weight",
        type=_weight,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="any tuned weight (per axis: beta_x=70); repeatable",
    )
    p.add_argument(
        "--weights-from", type=Path, metavar="RUN_DIR", help="the best weights of a tuning run"
    )
    p.add_argument(
        "--start", action="store_true", help="with --weights-from: the run's start weights"
    )
    p.add_argument("--sim", help="simulator: pybullet or mujoco (default: the scenario's)")
    p.add_argument("--robot", help="built-in robot or robot TOML file (default: the "
                   "scenario's)")
    p.add_argument("--seed", type=int, help="seed of the draws (default: the scenario's)")
    add_pool_arguments(p)
    p.set_defaults(func=run)


def weights_from_args(args: argparse.Namespace, scenario: Any) -> dict[str, float]:
    """The weight point {tuned name: value} the arguments give, checked against the space."""
    from .._optimize import load_run

    tuned = scenario.weights.tuned
    point: dict[str, float] = {}
    if args.weights_from is not None:
        run = load_run(args.weights_from)
        point = dict(run.scenario.weights.start_point() if args.start else run.best_weights)
    elif args.start:
        raise TuneError("--start needs --weights-from RUN_DIR")
    given = [
        (n, getattr(args, n)) for n in ("alpha", "beta", "gamma") if getattr(args, n) is not None
    ]
    for name, value in [*given, *args.weight]:
        if name not in tuned:
            raise TuneError(
                f"weight {name!r} is not tuned by scenario {scenario.name!r}; "
                f"tuned: {', '.join(tuned)}"
            )
        point[name] = float(value)
    missing = [n for n in tuned if n not in point]
    if missing:
        raise TuneError(
            f"no value for {', '.join(missing)} (scenario {scenario.name!r} tunes "
            f"{', '.join(tuned)}): give --{missing[0]} or --weight NAME=VALUE or --weights-from"
        )
    extra = [n for n in point if n not in tuned]
    if extra:
        raise TuneError(
            f"the weights of {args.weights_from} ({', '.join(extra)}) are not tuned by "
            f"scenario {scenario.name!r}; tuned: {', '.join(tuned)}"
        )
    scenario.weights.per_axis(point)  # bounds
    return point


def progress_bar(total: int, desc: str):
    from tqdm import tqdm

    bar = tqdm(total=total, unit="episode", disable=None, file=sys.stderr, desc=desc)
    return bar, (lambda: bar.update(1))


def format_rows(rows) -> list[str]:
    lines = [f"{'k':>3} {'seed':>10} {'J':>9} {'fell':>5} {'fall_t':>6} {'mu':>5}  pushes [N @ s]"]
    for r in rows:
        d = r.get("disturbance", {})
        mu = d.get("friction")
        pushes = ", ".join(
            f"{(p['force'][0] ** 2 + p['force'][1] ** 2) ** 0.5:.0f}@{p['start']:.2f}"
            for p in d.get("pushes", [])
        )
        ft = r.get("fall_time")
        lines.append(
            f"{r['k']:>3} {r['seed']:>10} {r['cost']:>9.4g} {'yes' if r['fell'] else 'no':>5} "
            f"{'' if ft is None else f'{ft:.2f}':>6} {'' if mu is None else f'{mu:.2f}':>5}  "
            f"{pushes}{'' if r['status'] == 'ok' else ' [' + r['status'] + ']'}"
        )
    return lines


def format_summary(e) -> str:
    n = len(e.rows)
    falls = sum(bool(r["fell"]) for r in e.rows)
    return (
        f"success {e.success_rate:.1%} ({n - falls} of {n}; 95 % CI {e.ci_low:.1%}-"
        f"{e.ci_high:.1%}), mean J {e.mean_cost:.4g}, CVaR{e.cvar_level:g} J {e.cvar_cost:.4g}"
    )


def run(args: argparse.Namespace) -> int:
    from .._evaluate import evaluate_weights
    from .._presets import load_scenario, with_robot
    from ._args import robot_argument

    scenario = load_scenario(args.scenario)
    if args.sim is not None:
        scenario = scenario.replace(backend=parse_simulator(args.sim))
    if args.robot is not None:
        parse_robot(args.robot)
        scenario = with_robot(scenario, robot_argument(args.robot))
    if args.seed is not None and args.seed < 0:
        raise TuneError(f"--seed must be >= 0, got {args.seed}")
    point = weights_from_args(args, scenario)
    bar, tick = progress_bar(args.episodes, scenario.name)
    try:
        result = evaluate_weights(
            scenario,
            point,
            episodes=args.episodes,
            seed=args.seed,
            workers=args.workers,
            dask=args.dask,
            cvar_level=args.cvar,
            callback=tick,
        )
    finally:
        bar.close()
    if args.json:
        print(json.dumps(result.to_dict(), default=float))
        return 0
    weights = format_weights(point)
    print(
        f"{scenario.name} ({result.backend}, {result.robot}, seed {result.seed}), {weights}:"
    )
    print("\n".join(format_rows(result.rows)))
    print(format_summary(result))
    return 0
