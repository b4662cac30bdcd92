"""The G1 reference problem of ``shared/bench/crocoddyl_reference.py``, built with our models.

Unitree G1 standing on both soles (rigid 6D contacts, Baumgarte K_d = 50 /s), 40 knots
of 10 ms; cost = CoM 5 cm forward (1e2 running, 1e3 terminal) + state regularization
towards the standing state with per-coordinate weights w² (1e-1 running, 1e1 terminal)
+ control regularization (1e-3); running costs multiplied by dt; torque bounds = URDF
effort limits; initial guess = quasi-static torques.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._activations import Quadratic
from ._costs import CostModel, CostTerm
from ._multibody import ContactSet, ContactStage, DynamicsSettings, MultibodyDynamics
from ._residuals import CoMPositionResidual, ControlResidual, StateResidual
from ._solver import Problem

HORIZON = 40
DT = 0.01  # [s]
COM_SHIFT = (0.05, 0.0, 0.0)  # [m]


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class ReferenceProblem:
    """The built problem with its initial guess (``xs_init``: x0 repeated, ``us_init``:
    quasi-static torques) and the CoM target."""

    problem: Problem
    xs_init: np.ndarray
    us_init: np.ndarray
    com_target: np.ndarray


def reference_problem(robot=None, *, horizon: int = HORIZON, dt: float = DT) -> ReferenceProblem:
    """Build the Crocoddyl reference problem on ``robot`` (default: ``robots.load("g1")``)."""
    if robot is None:
        import robots

        robot = robots.load("g1")
    dyn = MultibodyDynamics(robot, DynamicsSettings(baumgarte_kp=0.0, baumgarte_kd=50.0))
    q0 = np.array(robot.q_standing)
    x0 = np.concatenate([q0, np.zeros(robot.nv)])
    com_target = robot.com(q0) + np.array(COM_SHIFT)
    nj = robot.nv - 6
    w = np.concatenate([[0.0] * 3, [500.0] * 3, [0.01] * nj, [10.0] * 6, [1.0] * nj])
    contacts = ContactSet.at(robot, q0, [f.side for f in robot.feet])

    def costs(terminal: bool) -> CostModel:
        terms = [
            CostTerm("com", CoMPositionResidual(com_target), 1e3 if terminal else 1e2),
            CostTerm(
                "state", StateResidual(dyn.state, x0), 1e1 if terminal else 1e-1, Quadratic(w**2)
            ),
        ]
        if not terminal:
            terms.append(CostTerm("control", ControlResidual(dyn.nu), 1e-3))
        return CostModel(terms)

    running = [ContactStage(dyn, costs(False), contacts, dt=dt) for _ in range(horizon)]
    terminal = ContactStage(dyn, costs(True), contacts, terminal=True)
    problem = Problem(x0, running, terminal)
    u0 = dyn.quasi_static(x0, contacts)
    return ReferenceProblem(
        problem=problem,
        xs_init=np.tile(x0, (horizon + 1, 1)),
        us_init=np.tile(u0, (horizon, 1)),
        com_target=com_target,
    )
