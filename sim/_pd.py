"""Baseline controller: joint PD plus gravity compensation around the standing pose."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pinocchio as pin

from robots import Robot

from ._errors import SimError

#: Mass of the robot the default gains were tuned on (Unitree G1). [kg]
REFERENCE_MASS = 33.3  # [kg]

#: Default (Kp [N m/rad], Kd [N m s/rad]) by joint-name pattern, first match wins.
#: Tuned on G1 in PyBullet (STACK.md): the ankle pitch stiffness must exceed
#: m g h ~ 220 N m/rad; light arm links with no armature blow up with high gains.
DEFAULT_GAIN_PATTERNS: tuple[tuple[str, float, float], ...] = (
    (r"ankle_pitch|leg_(left|right)_5", 300.0, 3.0),
    (r"ankle_roll|leg_(left|right)_6", 100.0, 0.5),
    (r"hip|knee|waist|torso|leg_", 250.0, 5.0),
    (r".*", 40.0, 1.0),
)


@dataclasses.dataclass(frozen=True, kw_only=True)
class PDGains:
    """Per-joint PD gains, in ``robot.joint_names`` order.

    Attributes:
        kp: stiffness, shape (nu,). [N m/rad]
        kd: damping, shape (nu,). [N m s/rad]
    """

    kp: np.ndarray  # [N m/rad]
    kd: np.ndarray  # [N m s/rad]

    def __post_init__(self) -> None:
        kp = np.array(self.kp, dtype=float)
        kd = np.array(self.kd, dtype=float)
        if kp.ndim != 1 or kp.shape != kd.shape:
            raise SimError(
                f"PD gains kp and kd must be 1-D of equal length, got {kp.shape}, {kd.shape}"
            )
        if np.any(~np.isfinite(kp)) or np.any(kp < 0) or np.any(~np.isfinite(kd)) or np.any(kd < 0):
            raise SimError("PD gains must be finite and >= 0")
        kp.setflags(write=False)
        kd.setflags(write=False)
        object.__setattr__(self, "kp", kp)
        object.__setattr__(self, "kd", kd)

    @classmethod
    def default(cls, robot: Robot, *, dt: float = 1e-3) -> PDGains:
        """Gains by joint-name pattern (`DEFAULT_GAIN_PATTERNS`), scaled by mass / 33.3 kg.

        The damping is then capped at ``I_i / dt`` and the stiffness at ``I_i / (4 dt^2)``,
        with ``I_i = 1 / (M^-1)_ii`` the smallest inertia joint i moves (free-floating
        mass matrix at the standing pose): a sampled PD with more damping than that
        chatters at the Nyquist rate on G1's light wrist links (35 rad/s at 1 kHz).

        Args:
            robot: the robot.
            dt: the control period the gains will run at. [s]
        """
        if not (isinstance(dt, int | float) and dt > 0):
            raise SimError(f"dt must be positive, got {dt!r}")
        scale = robot.mass / REFERENCE_MASS
        kp = np.empty(robot.nu)
        kd = np.empty(robot.nu)
        for i, name in enumerate(robot.joint_names):
            for pattern, p, d in DEFAULT_GAIN_PATTERNS:
                if re.search(pattern, name):
                    kp[i], kd[i] = p * scale, d * scale
                    break
        data = robot.model.createData()
        mass_matrix = pin.crba(robot.model, data, robot.q_standing)
        mass_matrix = np.triu(mass_matrix) + np.triu(mass_matrix, 1).T
        inertia = 1.0 / np.diag(np.linalg.inv(mass_matrix))[6:]
        np.minimum(kd, inertia / dt, out=kd)
        np.minimum(kp, inertia / (4.0 * dt * dt), out=kp)
        return cls(kp=kp, kd=kd)


class PDController:
    """tau = Kp (q_ref - q) - Kd qdot + rnea(q, v, 0)[6:], clipped to the effort limits.

    A `sim.Controller` for tests and demos: it holds ``q_ref`` (default
    ``robot.q_standing``) with joint PD and compensates gravity (and Coriolis terms) of
    the joints as if the base were fixed.

    Args:
        robot: the robot.
        gains: per-joint gains; `PDGains.default` (for the control period) if None.
        q_ref: reference configuration (nq,); ``robot.q_standing`` if None.
        dt: control period [s]; `run_episode` sets it to the simulator's through `set_dt`.
    """

    def __init__(self, robot: Robot, gains: PDGains | None = None,
                 q_ref: np.ndarray | None = None, *, dt: float = 1e-3) -> None:
        self.robot = robot
        self._default_gains = gains is None
        self.gains = gains if gains is not None else PDGains.default(robot, dt=dt)
        if self.gains.kp.shape != (robot.nu,):
            raise SimError(f"PD gains have {self.gains.kp.size} entries; {robot.name} has "
                           f"{robot.nu} actuated joints")
        q_ref = robot.q_standing if q_ref is None else np.asarray(q_ref, dtype=float)
        if q_ref.shape != (robot.nq,):
            raise SimError(f"q_ref must have shape ({robot.nq},), got {q_ref.shape}")
        self._joint_ref = q_ref[7:].copy()
        self._data = robot.model.createData()
        self._zero = np.zeros(robot.nv)
        self._lim = np.asarray(robot.effort_limit, dtype=float)

    def set_dt(self, dt: float) -> None:
        """Told the control period [s] by the episode runner: re-derive default gains."""
        if self._default_gains:
            self.gains = PDGains.default(self.robot, dt=dt)

    def reset(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        """Nothing to reset: the PD law is memoryless."""

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Joint torques (nu,) [N m] for the measured state."""
        g = pin.rnea(self.robot.model, self._data, q, v, self._zero)[6:]
        tau = self.gains.kp * (self._joint_ref - q[7:]) - self.gains.kd * v[6:] + g
        return np.clip(tau, -self._lim, self._lim)
