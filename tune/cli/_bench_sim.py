"""Simulator step time and real-time factor of a standing episode, per backend."""

from __future__ import annotations

import argparse
import statistics
import time

import sim

from ._args import ROBOT_HELP, parse_robot


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="g1", help=ROBOT_HELP + " (default: g1)")
    parser.add_argument("--duration", type=float, default=5.0,
                        help="simulated seconds of the standing episode (default: 5)")
    parser.add_argument("--steps", type=int, default=2000,
                        help="steps timed one by one for the step time (default: 2000)")
    parser.add_argument("--repeat", type=int, default=1,
                        help="standing episodes per backend; the median is reported (default: 1)")


def _check(args: argparse.Namespace) -> None:
    if not args.duration > 0:
        raise sim.SimError(f"--duration must be > 0 s, got {args.duration}")
    if args.steps < 1 or args.repeat < 1:
        raise sim.SimError(f"--steps and --repeat must be >= 1, got {args.steps}, {args.repeat}")


def run(args: argparse.Namespace) -> dict:
    """For each backend: median wall time of one ``step`` while standing under PD [µs],
    median state read-out [µs], and the wall seconds per simulated second
    (``*_wall_per_sim_s``) and real-time factor (``*_realtime_factor``, simulated s per
    wall s) of a standing PD episode with state read-out, contact wrenches and full
    logging; ``*_dt`` is the backend's time step [s]. ``*_rtf`` and
    ``rtf_ratio_pybullet_over_mujoco`` are deprecated names of the wall-per-simulated-second
    figures."""
    _check(args)
    robot = parse_robot(args.robot)
    out: dict = {"robot": robot.name, "episode_s": args.duration}
    for kind in sim.BackendKind:
        name = kind.value
        with sim.make_backend(kind, robot) as backend:
            ctrl = sim.PDController(robot, dt=backend.dt)
            backend.reset(robot.q_standing)
            step_s, state_s = [], []
            for _ in range(args.steps):
                t0 = time.perf_counter()
                q, v = backend.state()
                t1 = time.perf_counter()
                tau = ctrl(backend.time, q, v)
                t2 = time.perf_counter()
                backend.step(tau)
                t3 = time.perf_counter()
                state_s.append(t1 - t0)
                step_s.append(t3 - t2)
            rtfs, fell = [], False
            for _ in range(args.repeat):
                ep = sim.run_episode(backend, sim.PDController(robot), duration=args.duration)
                rtfs.append(ep.wall_s / ep.duration)
                fell = fell or ep.fell
        wall_per_sim = statistics.median(rtfs)
        out[f"{name}_dt"] = backend.dt
        out[f"{name}_step_us"] = 1e6 * statistics.median(step_s)
        out[f"{name}_state_us"] = 1e6 * statistics.median(state_s)
        out[f"{name}_wall_per_sim_s"] = wall_per_sim
        out[f"{name}_realtime_factor"] = 1.0 / wall_per_sim
        out[f"{name}_rtf"] = wall_per_sim  # deprecated: the same as *_wall_per_sim_s
        out[f"{name}_episode_loop_us"] = 1e6 * wall_per_sim * backend.dt
        out[f"{name}_fell"] = fell
    out["wall_ratio_pybullet_over_mujoco"] = (
        out["pybullet_wall_per_sim_s"] / out["mujoco_wall_per_sim_s"]
    )
    out["rtf_ratio_pybullet_over_mujoco"] = out["wall_ratio_pybullet_over_mujoco"]  # deprecated
    return out
