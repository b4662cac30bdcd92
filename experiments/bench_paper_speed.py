"""Study script (not part of the package): the paper-speed MPC timed against its
predecessor in one process.

Issue 14's sixth acceptance asks for ``robustwalk bench mpc`` at the new defaults and
1.0 m/s with a wall time of at most one second per simulated second on one core, and
for the ratio to the previous code in the same run. This script walks the ``s1-nominal``
preset (G1 crouched at 1.0 m/s, the unweighted plan, PyBullet, 10 s) alternately with
the presets' MPC and with the eleventh session's (five multiple-shooting iterations on
a 0.8 s horizon, the tail repeated), ``--repeat`` times each, through the same timing as
``bench mpc`` (`tune.cli._bench_mpc`), and prints one JSON line: each setting's medians
and the ratios. Run it on a quiet machine with ``OMP_NUM_THREADS=1``::

    OMP_NUM_THREADS=1 python experiments/bench_paper_speed.py --repeat 3
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys

#: The eleventh session's G1 paper-speed MPC over the presets' (what came before).
PREVIOUS = {"iterations": 5, "horizon": 0.8, "hold_tail": False}
KEYS = ("wall_per_sim_s", "solver_per_sim_s", "linearization_per_sim_s", "sim_per_sim_s",
        "ms_per_solve")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="walks per setting (default 3)")
    parser.add_argument("--sim", default="pybullet", help="pybullet or mujoco")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error(f"--repeat must be >= 1, got {args.repeat}")

    from tune._presets import load_scenario
    from tune._scenario import Simulator
    from tune.cli import _bench_mpc

    scenario = load_scenario("s1-nominal")
    current = scenario.controller_settings
    settings = {"current": current, "previous": dataclasses.replace(current, **PREVIOUS)}
    walk = _bench_mpc.walk_of(scenario, Simulator(args.sim))
    bench_args = argparse.Namespace(duration=scenario.duration, scenario="s1-nominal")
    runs: dict[str, list[dict]] = {name: [] for name in settings}
    for i in range(args.repeat):
        for name, s in settings.items():
            _, out = _bench_mpc._timed_walk({**walk, "settings": s}, bench_args)
            runs[name].append(out)
            print(f"[{i + 1}/{args.repeat}] {name}: {out['wall_per_sim_s']:.3f} wall s per "
                  f"simulated s, fell {out['fell']}", file=sys.stderr)
    result: dict = {"scenario": "s1-nominal", "sim": args.sim, "repeat": args.repeat}
    for name, outs in runs.items():
        result[name] = {k: statistics.median(o[k] for o in outs) for k in KEYS}
        result[name]["fell"] = any(o["fell"] for o in outs)
        s = settings[name]
        result[name]["mpc"] = {"iterations": s.iterations, "horizon": s.horizon,
                               "hold_tail": s.hold_tail}
    result["ratio"] = {k: result["current"][k] / result["previous"][k] for k in KEYS}
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
