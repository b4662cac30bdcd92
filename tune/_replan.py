"""Online re-planning in the closed loop: the receding LIPM QP re-solved from the measured CoM.

`Replanning` wraps the walking controller (`wbc.MPC`): at the re-plan knots of a
`planner.RecedingPlanner` (every ``period`` from the first lift-off to the last landing)
it measures the CoM position and velocity of the simulated robot (Pinocchio on the
measured state), re-plans, and hands the controller the blended reference
(`planner.ReplannedPlan`, continuous with the previous one) before the controller's own
re-solve at that instant. A failed re-plan keeps the previous reference (counted).
Off by default: the paper plans once.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

__all__ = ["Replanning", "make_replanning"]


class Replanning:
    """A `sim.Controller` that re-plans the walk and drives an inner tracking controller.

    Args:
        robot: the full `robots.Robot` the simulator runs (its model measures the CoM).
        controller: the tracking controller; it must read its reference from a ``plan``
            attribute (as `wbc.MPC` does) and accept a new one there.
        receding: the `planner.RecedingPlanner` of the walk.
    """

    def __init__(self, robot: Any, controller: Any, receding: Any) -> None:
        self.inner = controller
        self.receding = receding
        self._model = robot.model
        self._data = robot.model.createData()
        self._dt_plan = receding.dt
        self._sim_dt = 1e-3
        self._done = -1
        self._offline = np.array(receding.plan.footholds_xy)
        self.results: list[Any] = []

    @property
    def stats(self) -> Any:
        """The inner controller's statistics (`wbc.MPCStats`)."""
        return self.inner.stats

    @property
    def settings(self) -> Any:
        return self.inner.settings

    def set_dt(self, dt: float) -> None:
        self._sim_dt = float(dt)
        set_dt = getattr(self.inner, "set_dt", None)
        if callable(set_dt):
            set_dt(dt)

    def reset(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        self._done = -1
        self.inner.reset(t, q, v)

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        k = round(t / self._dt_plan)
        if (
            k != self._done
            and abs(t - k * self._dt_plan) < 0.5 * self._sim_dt
            and self.receding.is_replan_knot(k)
        ):
            self._done = k
            pin.centerOfMass(self._model, self._data, q, v)
            result = self.receding.replan(
                k, self._data.com[0][:2], self._data.vcom[0][:2], t=t
            )
            self.results.append(result)
            if result.solved:
                self.inner.plan = result.plan
        return self.inner(t, q, v)

    def summary(self) -> dict:
        """Re-plan counts and timings (JSON-able)."""
        out = self.receding.stats.summary()
        # How far the re-plans moved the footholds from the offline plan. [m]
        out["max_foothold_change"] = float(
            np.abs(self.receding.plan.footholds_xy - self._offline).max()
        )
        # The settings the walk re-planned with. [s], [m]
        s = self.receding.settings
        out.update(period=s.period, swing_freeze=s.swing_freeze, dcm_deadband=s.dcm_deadband)
        return out


def make_replanning(
    robot: Any, gait: Any, weights: Any, plan: Any, controller: Any, settings: Any, *,
    mu_max: float,
) -> Replanning:
    """`Replanning` around ``controller`` for the offline ``plan`` of ``gait``, ``weights``.

    ``settings`` is a `planner.RecedingSettings` (or None for its defaults).
    """
    import planner

    problem = planner.build_problem(robot, gait, weights, mu_max=mu_max)
    return Replanning(robot, controller, planner.RecedingPlanner(problem, plan, settings))
