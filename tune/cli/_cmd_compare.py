"""``robustwalk compare``: the same plan and controller in several simulators, side by side."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ._args import add_walk_arguments, walk_setup_from_args


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "compare",
        help="walk the same plan and controller in several simulators and compare",
        description="Plan the walk `robustwalk walk` plans (the same options), walk it under "
        "the whole-body MPC in each simulator of --sims, and report side by side: fall, "
        "tracking J, mean velocity, CoM trajectory difference (RMS, max) from the first "
        "simulator, foot slip, peak RCoF, contact-force difference, realtime factor. Writes "
        "DIR/comparison.json, DIR/plan.json, DIR/<sim>/episode.npz and the overlay figures "
        "compare_com.png, compare_velocity.png, compare_contact_forces.png.",
    )
    p.add_argument("--sims", default="pybullet,mujoco", metavar="SIM,SIM",
                   help="simulators, comma-separated; the first is the reference of the "
                   "differences (default: pybullet,mujoco)")
    add_walk_arguments(p)
    p.add_argument("--out", type=Path, default=Path("runs/compare"), help="output directory")
    p.add_argument("--no-figures", action="store_true", help="write the logs only")
    p.add_argument("--json", action="store_true", help="print the comparison as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .._compare import compare_simulators, parse_sims, save_compare_figures

    # Validate everything before anything runs or is written.
    sims = parse_sims(args.sims)
    robot, gait, weights, pushes, settings, replan = walk_setup_from_args(args)

    total = round(len(sims) * args.duration, 3)
    with tqdm(total=total, unit="s", desc="compare", disable=None, file=sys.stderr,
              bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s [{elapsed}<{remaining}]") as bar:
        done: dict = {}

        def progress(kind, t: float, _duration: float) -> None:
            done[kind] = t
            bar.set_description(f"compare ({kind.value})")
            bar.update(sum(done.values()) - bar.n)

        result = compare_simulators(
            robot, gait, weights, sims=sims, duration=args.duration, pushes=pushes,
            friction=args.friction, mu_max=args.mu_max, seed=args.seed, settings=settings,
            replan=replan, progress=progress,
        )

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "plan.json"]
    files[0].write_text(result.plan.to_json())
    for w in result.walks:
        (out / w.simulator.value).mkdir(exist_ok=True)
        files.append(w.walk.episode.save(out / w.simulator.value / "episode.npz"))
    if not args.no_figures:
        files += save_compare_figures(result, out)
    summary = result.to_dict()
    summary.update(robot=robot.name, v_des=gait.velocity, duration=args.duration,
                   weights={"alpha": list(weights.alpha), "beta": list(weights.beta),
                            "gamma": list(weights.gamma)},
                   files=[str(f) for f in [*files, out / "comparison.json"]])
    (out / "comparison.json").write_text(json.dumps(summary, indent=2, default=float))
    if args.json:
        print(json.dumps(summary, default=float))
        return 0
    print(f"compare   {robot.name}, {args.duration:g} s at v_des {gait.velocity:g} m/s in "
          f"{', '.join(result.labels)} (differences from {result.labels[0]})")
    print(result.format_table())
    print("files     " + ", ".join(summary["files"]))
    return 0
