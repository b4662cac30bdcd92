"""`run_walk`: the one place that composes plan → controller → simulated episode."""

from __future__ import annotations

import contextlib
import json
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ._errors import TuneError
from ._scenario import ControllerKind, Simulator

__all__ = ["EvaluationTimeout", "WalkResult", "episode_arrays", "run_walk"]

_log = logging.getLogger(__name__)


class EvaluationTimeout(TuneError):
    """An episode ran past its wall-time budget (scored as a fall by the objective)."""


class WalkResult(NamedTuple):
    """What `run_walk` returns: the plan, the controller that tracked it and the episode.

    Attributes:
        plan: the `planner.Plan` the controller tracked (the offline plan with ``replan``).
        episode: the `sim.Episode` log (its ``sim_wall_s`` is the simulator's wall time).
        controller: the tracking controller itself (`wbc.MPC`, or `sim.PDController`),
            without the wrappers `run_walk` put around it (time-out, sensor noise).
        replanning: the `tune._replan.Replanning` of a walk that re-planned online, else None.
    """

    plan: Any
    episode: Any
    controller: Any = None
    replanning: Any = None

    @property
    def stats(self) -> Any:
        """The MPC's `wbc.MPCStats` (re-solves, failures, solver time); None for PD."""
        return getattr(self.controller, "stats", None)


class _Deadline:
    """A controller wrapper raising `EvaluationTimeout` once the wall clock passes a deadline."""

    _CHECK_EVERY = 50

    def __init__(self, inner: Any, timeout: float) -> None:
        self.inner = inner
        self.timeout = timeout
        self._deadline = time.perf_counter() + timeout
        self._calls = 0

    def set_dt(self, dt: float) -> None:
        set_dt = getattr(self.inner, "set_dt", None)
        if callable(set_dt):
            set_dt(dt)

    def reset(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        self.inner.reset(t, q, v)

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        self._calls += 1
        if self._calls % self._CHECK_EVERY == 0 and time.perf_counter() > self._deadline:
            raise EvaluationTimeout(
                f"episode exceeded its wall-time budget of {self.timeout:g} s at t = {t:.3f} s"
            )
        return self.inner(t, q, v)


def robot_mpc_settings(robot: Any, settings: Any) -> Any:
    """``settings`` (a `wbc.MPCSettings`) with the robot file's ``locked_joints`` filled in
    where the settings leave them to the controller's default (built-in robots: as given)."""
    locked = getattr(robot, "mpc_locked_joints", None)
    if locked is None or settings.locked_joints is not None:
        return settings
    import dataclasses

    return dataclasses.replace(settings, locked_joints=locked)


def _controller(kind: ControllerKind, robot: Any, plan: Any, settings: Any) -> Any:
    """The controller of ``kind`` on ``plan``; ``settings`` is a `wbc.MPCSettings` or the
    keyword arguments of one (a ``weights`` table overrides the robot's default weights);
    a robot file's locked joints fill in what the settings leave open."""
    if kind is ControllerKind.PD:
        import sim

        if settings is not None and not (isinstance(settings, Mapping) and not settings):
            given = sorted(settings) if isinstance(settings, Mapping) else type(settings).__name__
            raise TuneError(
                f"controller_settings {given} given, but the PD controller takes none"
            )
        return sim.PDController(robot)
    import wbc

    if not isinstance(settings, wbc.MPCSettings):
        # Keyword arguments or a TOML table, converted as a scenario's are (a ``weights``
        # table overrides the robot's defaults).
        from ._scenario import mpc_settings_from_table

        settings = mpc_settings_from_table(kind, settings)
    return wbc.MPC(robot, plan, robot_mpc_settings(robot, settings))


def run_walk(
    robot: Any,
    gait: Any,
    weights: Any,
    *,
    duration: float | None = None,
    pushes: Sequence[Any] = (),
    friction: float = 1.0,
    backend: Simulator | str = Simulator.PYBULLET,
    mu_max: float = 0.4,
    seed: int = 0,
    controller: ControllerKind | str = ControllerKind.MPC,
    controller_settings: Any = None,
    timeout: float | None = None,
    out: str | Path | None = None,
    replan: Any = None,
    disturbance: Any = None,
    progress: Callable[[float, float], None] | None = None,
    plan: Any = None,
) -> WalkResult:
    """Plan a walk with ``weights``, close the loop with the controller, simulate it.

    The one composition of the closed loop: the objective, ``robustwalk walk``, ``bench
    mpc`` and ``reproduce`` all run their episodes through it.

    Args:
        robot: a `robots.Robot` or a `robots.load` name.
        gait: the `planner.Gait`.
        weights: the `planner.Weights` (α, β, γ per axis).
        duration: simulated time [s]; the gait's duration if None.
        pushes: `sim.Push` items.
        friction: ground friction coefficient in the simulator.
        backend: the simulator.
        mu_max: the friction coefficient the planner assumes.
        seed: the episode seed.
        controller: the walking MPC (`wbc.MPC`) or PD standing still.
        controller_settings: the MPC's `wbc.MPCSettings`, or keyword arguments of one;
            None: the defaults.
        timeout: wall-time budget of the episode; past it `EvaluationTimeout` is raised. [s]
        out: if given, a directory to write ``plan.json``, ``episode.npz`` and
            ``summary.json`` into.
        replan: a `planner.RecedingSettings` to re-plan the LIPM QP online from the
            measured CoM (MPC only); None (default, the paper's mode) plans once.
        disturbance: a `tune._disturbance.Disturbance` whose model error (torso mass and
            CoM, unknown to the planner and the controller) the simulator gets and whose
            sensor noise the controller reads through; its pushes and friction are not
            used here (pass them as ``pushes`` and ``friction``). None: no such error.
        progress: ``progress(t, duration)``, called about a hundred times.
        plan: the `planner.Plan` of ``robot``, ``gait``, ``weights`` and ``mu_max`` if
            already solved (``compare`` gives every simulator the same one); None: plan.

    Returns:
        The plan, the controller and the episode (`WalkResult`).

    Raises:
        planner.PlannerError: the weights give an infeasible plan.
        EvaluationTimeout: the episode ran out of wall time.
        TuneError: the controller's settings are wrong.
    """
    import planner
    import robots
    import sim

    if isinstance(robot, str):
        robot = robots.load(robot)
    kind = ControllerKind(controller) if isinstance(controller, str) else controller
    simulator = Simulator(backend) if isinstance(backend, str) else backend
    if plan is None:
        plan = planner.plan(robot, gait, weights, mu_max=mu_max)
    tracker = _controller(kind, robot, plan, controller_settings)
    ctrl = replanning = None
    if replan is not None:
        if kind is not ControllerKind.MPC:
            raise TuneError("replan needs the walking MPC (controller = 'mpc')")
        from ._replan import make_replanning

        ctrl = replanning = make_replanning(
            robot, gait, weights, plan, tracker, replan, mu_max=mu_max
        )
    else:
        ctrl = tracker
    sim_robot = contextlib.nullcontext(robot)
    if disturbance is not None:
        from ._model_error import NoisySensor, perturbed_robot

        if disturbance.noise_q > 0 or disturbance.noise_v > 0:
            ctrl = NoisySensor(
                ctrl,
                robot.model,
                std_q=disturbance.noise_q,
                std_v=disturbance.noise_v,
                seed=disturbance.seed,
            )
        sim_robot = perturbed_robot(
            robot,
            mass_scale=disturbance.torso_mass_scale,
            com_offset=disturbance.torso_com_offset,
        )
    if timeout is not None:
        ctrl = _Deadline(ctrl, timeout)
    with sim_robot as simulated:
        backend_ = sim.make_backend(simulator.value, simulated)
    with backend_ as b:
        episode = sim.run_episode(
            b,
            ctrl,
            duration=float(gait.duration if duration is None else duration),
            pushes=tuple(pushes),
            friction=friction,
            seed=seed,
            progress=progress,
        )
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "plan.json").write_text(plan.to_json())
        episode.save(out / "episode.npz")
        (out / "summary.json").write_text(json.dumps(episode.summary(), indent=2))
    return WalkResult(plan, episode, tracker, replanning)


def episode_arrays(episode: Any) -> dict[str, np.ndarray]:
    """The arrays of a `sim.Episode` the objective and the reports use.

    Returns:
        ``t`` (n,) [s], ``com`` (n, 3) [m], ``com_vel`` (n, 3) [m/s], ``q`` (n, nq),
        ``rcof`` (n,) the measured required friction (NaN without contact force);
        rows with a non-finite CoM (a blown-up state) are dropped.
    """
    t = np.asarray(episode.t, dtype=float)
    com = np.asarray(episode.com, dtype=float).reshape(-1, 3)
    com_vel = np.asarray(episode.com_vel, dtype=float).reshape(-1, 3)
    q = np.asarray(episode.q, dtype=float)
    rcof = np.asarray(getattr(episode, "rcof", np.full(t.shape, np.nan)), dtype=float)
    ok = np.all(np.isfinite(com), axis=1) & np.all(np.isfinite(com_vel), axis=1)
    return {"t": t[ok], "com": com[ok], "com_vel": com_vel[ok], "q": q[ok], "rcof": rcof[ok]}
