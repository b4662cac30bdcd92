"""The `Backend` interface every simulator implements, and `make_backend`."""

from __future__ import annotations

import abc
import difflib
import math
from collections.abc import Iterable

import numpy as np
import pinocchio as pin

from robots import Robot, Side

from ._errors import SimError
from ._types import BackendKind, FootContact, Push


class Backend(abc.ABC):
    """A contact simulator of one `robots.Robot` on a flat ground (z = 0).

    Conventions (Pinocchio's, whatever the simulator):

    * ``q`` (nq,): base position = origin of the URDF root link frame in the world [m],
      base orientation as a unit quaternion (x, y, z, w), then the joint angles [rad]
      in ``robot.joint_names`` order.
    * ``v`` (nv,): base linear velocity of the root frame origin and base angular velocity,
      both expressed in the LOCAL root frame (Pinocchio's free-flyer twist) [m/s, rad/s],
      then the joint velocities [rad/s].
    * ``tau`` (nu,): joint torques [N m], clipped to ``robot.effort_limit``.

    Every actuated joint is torque-controlled (default motors off), joint damping and
    friction are zero, masses and inertias are the URDF's as Pinocchio reads them.
    Pushes scheduled with `set_pushes` are applied inside `step` whenever active at the
    current simulated time. Use as a context manager or call `close`.
    """

    kind: BackendKind

    def __init__(self, robot: Robot, *, dt: float = 1e-3) -> None:
        if not (isinstance(dt, int | float) and math.isfinite(dt) and 0 < dt <= 0.05):
            raise SimError(f"dt must be a time step in (0, 0.05] s, got {dt!r}")
        self.robot = robot
        self.dt = float(dt)
        self.time = 0.0
        self.friction = 1.0
        self._pushes: list[tuple[Push, int, object]] = []
        self._pin_data = robot.model.createData()
        self._tau = np.zeros(robot.nu)
        self._lo = -np.asarray(robot.effort_limit, dtype=float)
        self._hi = np.asarray(robot.effort_limit, dtype=float)
        self._closed = False

    # ----------------------------------------------------------------- public API
    def reset(self, q: np.ndarray, v: np.ndarray | None = None) -> None:
        """Put the robot in state (q, v) (Pinocchio convention) and the clock at 0.

        Args:
            q: configuration, shape (nq,); the quaternion is normalized.
            v: velocity, shape (nv,); zero if None.
        """
        q = self._check_vector(q, self.robot.nq, "q").copy()
        v = np.zeros(self.robot.nv) if v is None else self._check_vector(v, self.robot.nv, "v")
        norm = np.linalg.norm(q[3:7])
        if norm < 1e-9:
            raise SimError("q has a zero base quaternion")
        q[3:7] /= norm
        self._reset(q, np.asarray(v, dtype=float))
        self.time = 0.0

    def step(self, tau: np.ndarray) -> None:
        """Advance one time step ``dt`` with joint torques ``tau`` (nu,) [N m], clipped."""
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (self.robot.nu,):
            raise SimError(f"tau must have shape ({self.robot.nu},), got {tau.shape}")
        np.maximum(tau, self._lo, out=self._tau)  # np.clip without its Python wrapper
        np.minimum(self._tau, self._hi, out=self._tau)
        for push, frame_id, handle in self._pushes:
            if push.active(self.time):
                self._apply_force(handle, np.asarray(push.force), self._frame_origin(frame_id))
        self._step(self._tau)
        self.time += self.dt

    @abc.abstractmethod
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """The measured (q (nq,), v (nv,)) in Pinocchio's convention (fresh arrays)."""

    def set_friction(self, mu: float) -> None:
        """Set the Coulomb friction coefficient between the ground and every link."""
        if not (isinstance(mu, int | float) and math.isfinite(mu) and mu > 0):
            raise SimError(f"friction coefficient must be a positive number, got {mu!r}")
        self.friction = float(mu)
        self._set_friction(self.friction)

    def set_pushes(self, pushes: Iterable[Push]) -> None:
        """Replace the scheduled pushes (times refer to the clock `reset` sets to 0)."""
        resolved = []
        for push in pushes:
            if not isinstance(push, Push):
                raise SimError(f"expected a sim.Push, got {push!r}")
            resolved.append(self._resolve_push(push))
        self._pushes = resolved

    def add_push(self, push: Push) -> None:
        """Schedule one more push."""
        if not isinstance(push, Push):
            raise SimError(f"expected a sim.Push, got {push!r}")
        self._pushes.append(self._resolve_push(push))

    @property
    def pushes(self) -> tuple[Push, ...]:
        return tuple(p for p, _, _ in self._pushes)

    @abc.abstractmethod
    def contact_wrenches(self) -> dict[Side, FootContact]:
        """The ground's force on each foot after the last step."""

    @abc.abstractmethod
    def non_foot_contact(self) -> bool:
        """True if any link other than the two feet touches the ground."""

    @abc.abstractmethod
    def total_mass(self) -> float:
        """The simulated robot's total mass. [kg]"""

    def unstable(self) -> bool:
        """True if the simulator reported a numerical blow-up since the last `reset`."""
        return False

    def close(self) -> None:
        """Release the simulator (idempotent)."""
        if not self._closed:
            self._closed = True
            self._close()

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.robot.name!r}, dt={self.dt}, t={self.time:.3f})"

    # ------------------------------------------------------------ for subclasses
    @abc.abstractmethod
    def _reset(self, q: np.ndarray, v: np.ndarray) -> None: ...

    @abc.abstractmethod
    def _step(self, tau: np.ndarray) -> None: ...

    @abc.abstractmethod
    def _set_friction(self, mu: float) -> None: ...

    @abc.abstractmethod
    def _link_handle(self, link: str, frame_id: int) -> object:
        """The simulator's handle of URDF link ``link`` (Pinocchio frame ``frame_id``)."""

    @abc.abstractmethod
    def _apply_force(self, handle: object, force: np.ndarray, point: np.ndarray) -> None:
        """Apply world ``force`` [N] at world ``point`` [m] on a link for the next step."""

    @abc.abstractmethod
    def _close(self) -> None: ...

    # ---------------------------------------------------------------- helpers
    def _resolve_push(self, push: Push) -> tuple[Push, int, object]:
        model = self.robot.model
        link = push.link if push.link is not None else self.robot.torso_frame
        links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
        if link not in links:
            close = difflib.get_close_matches(link, links, n=5, cutoff=0.5)
            hint = f"; close matches: {', '.join(close)}" if close else ""
            raise SimError(f"push link {link!r} is not a link of {self.robot.name}{hint}")
        frame_id = model.getFrameId(link, pin.FrameType.BODY)
        return push, frame_id, self._link_handle(link, frame_id)

    def _foot_link_names(self) -> dict[Side, set[str]]:
        """Per foot, every URDF link rigidly attached to the foot's joint (sole links,
        the ankle link that carries the collision geometry...)."""
        model = self.robot.model
        return {
            foot.side: {f.name for f in model.frames
                        if f.type == pin.FrameType.BODY and f.parentJoint == foot.joint_id}
            for foot in self.robot.feet
        }

    def _frame_origin(self, frame_id: int) -> np.ndarray:
        q, _ = self.state()
        pin.forwardKinematics(self.robot.model, self._pin_data, q)
        placement = pin.updateFramePlacement(self.robot.model, self._pin_data, frame_id)
        return placement.translation.copy()

    @staticmethod
    def _check_vector(x: np.ndarray, n: int, name: str) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape != (n,):
            raise SimError(f"{name} must have shape ({n},), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise SimError(f"{name} has non-finite entries")
        return x
