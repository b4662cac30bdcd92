"""Study script (not part of the package): a sustained sideways push told to the walk.

The measurement of docs/DESIGN.md, "Online re-planning", eleventh session: what
re-planning could do against a push if the walk knew the force, before building an
estimator of it. An oracle hands the scenario's push, from its onset, to

- the receding LIPM window (``--plan``), as the ZMP shift d = f / (m ω²) of its
  dynamics (`planner.RecedingPlanner.replan`'s ``disturbance``): ``known`` over the push's
  true remaining duration, ``held`` as if the force lasted to the window's end (what an
  estimator that reads only the present force could assume); ``replan`` re-plans
  without it, ``none`` plans once;
- the MPC's prediction (``--mpc``), as the force on its floating base
  (`wbc.MultibodyDynamics.external_force`), through a first-order lag of ``--lag``
  seconds at onset and release (an observer's; 0: a step).

It runs `robustwalk walk` (G1, 0.5 m/s, β = 70, γ = 30, default MPC, PyBullet) with the
push ``0,F,0@START:DURATION`` and prints one JSON line. ``--sweep`` runs the table of the
design notes (plan once, ``known`` and ``held``, each with the MPC told, a 0.1 s lag and
the whole swing frozen, over 10-17 N x 1 s at 4.8, 4.9 and 5.0 s; about 10 minutes).

    python experiments/oracle_push.py --force 15 --start 4.9 --duration 1 \\
        --plan known --mpc --lag 0.1 --swing-freeze 0.4
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import math
import sys
import tempfile

import numpy as np


def _install(args: argparse.Namespace, mass: float) -> None:
    import planner
    import tune._replan as replan_module
    import wbc

    fy, t0, t1 = args.force, args.start, args.start + args.duration
    replan = planner.RecedingPlanner.replan

    def told_replan(self, k0, com, com_velocity, *, t=None, disturbance=None):
        now = k0 * self.dt if t is None else t
        if args.plan in ("known", "held") and t0 - 1e-9 <= now < t1:
            times = np.arange(self.n + 1) * self.dt
            acting = times >= now - 1e-9
            if args.plan == "known":
                acting &= times < t1
            disturbance = np.zeros((self.n + 1, 2))
            disturbance[acting, 1] = fy / (mass * self.problem.omega**2)
        return replan(self, k0, com, com_velocity, t=t, disturbance=disturbance)

    planner.RecedingPlanner.replan = told_replan
    mpc_call = wbc.MPC.__call__

    def told_mpc(self, t, q, v):
        lag, s = args.lag, t - t0
        if not args.mpc or s < 0:
            w = 0.0
        elif lag <= 0:
            w = 1.0 if t < t1 else 0.0
        elif t < t1:
            w = 1.0 - math.exp(-s / lag)
        else:
            w = (1.0 - math.exp(-args.duration / lag)) * math.exp(-(t - t1) / lag)
        self.dynamics.external_force[:] = (0.0, w * fy, 0.0)
        return mpc_call(self, t, q, v)

    wbc.MPC.__call__ = told_mpc
    make = replan_module.make_replanning

    def make_frozen(robot, gait, weights, plan, controller, settings, *, mu_max):
        settings = settings or planner.RecedingSettings()
        if args.swing_freeze is not None:
            settings = dataclasses.replace(settings, swing_freeze=args.swing_freeze)
        return make(robot, gait, weights, plan, controller, settings, mu_max=mu_max)

    replan_module.make_replanning = make_frozen


def one(args: argparse.Namespace) -> dict:
    import robots
    from tune.cli import main

    _install(args, robots.load("g1").mass)
    with tempfile.TemporaryDirectory() as out:
        argv = ["walk", "--push", f"0,{args.force},0@{args.start}:{args.duration}",
                "--out", out, "--no-figures", "--json"]
        if args.plan != "none":
            argv.append("--replan")
        printed = io.StringIO()
        with contextlib.redirect_stdout(printed):
            if main(argv) != 0:
                raise SystemExit(f"walk failed: {printed.getvalue()[-500:]}")
    summary = json.loads(printed.getvalue().strip().splitlines()[-1])
    return {
        "force": args.force, "start": args.start, "duration": args.duration,
        "plan": args.plan, "mpc": args.mpc, "lag": args.lag,
        "swing_freeze": args.swing_freeze, "fell": summary["fell"],
        "fall_time": summary["fall_time"], "mpc_failures": summary["mpc"].get("failures"),
        "max_foothold_change": summary.get("replan", {}).get("max_foothold_change"),
    }


def sweep() -> None:
    import subprocess

    modes = {"plan once": ["--plan", "none"],
             "known": ["--plan", "known", "--mpc", "--lag", "0.1", "--swing-freeze", "0.4"],
             "held": ["--plan", "held", "--mpc", "--lag", "0.1", "--swing-freeze", "0.4"]}
    survived = {m: [] for m in modes}
    for start in (4.8, 4.9, 5.0):
        for force in (10, 12, 13, 14, 15, 16, 17):
            cells = []
            for mode, extra in modes.items():
                done = subprocess.run(
                    [sys.executable, __file__, "--force", str(force), "--start", str(start),
                     "--duration", "1.0", *extra], capture_output=True, text=True, check=True)
                row = json.loads(done.stdout.strip().splitlines()[-1])
                cells.append("walks" if not row["fell"] else f"{row['fall_time']:.2f}")
                if not row["fell"]:
                    survived[mode].append((force, start))
            print(f"{force:>3} N x 1 s at {start} s: " + " | ".join(
                f"{m} {c}" for m, c in zip(modes, cells, strict=True)), flush=True)
    for mode, cases in survived.items():
        print(f"{mode}: {len(cases)} of 21 walk")


def parse(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--force", type=float, default=15.0, help="sideways force [N]")
    p.add_argument("--start", type=float, default=4.9, help="push start [s]")
    p.add_argument("--duration", type=float, default=1.0, help="push duration [s]")
    p.add_argument("--plan", choices=("none", "replan", "known", "held"), default="known")
    p.add_argument("--mpc", action="store_true", help="tell the MPC's prediction the force")
    p.add_argument("--lag", type=float, default=0.1, help="the MPC's first-order lag [s]")
    p.add_argument("--swing-freeze", type=float, default=None,
                   help="RecedingSettings.swing_freeze [s] (default: its own)")
    p.add_argument("--sweep", action="store_true", help="run the design notes' table")
    return p.parse_args(argv)


if __name__ == "__main__":
    a = parse()
    if a.sweep:
        sweep()
    else:
        print(json.dumps(one(a)))
