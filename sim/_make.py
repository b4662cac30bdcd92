"""`make_backend`: a simulator of a robot by name; the backends are imported on demand."""

from __future__ import annotations

from robots import Robot

from ._backend import Backend
from ._errors import SimError
from ._types import BackendKind


def make_backend(
    name: BackendKind | str, robot: Robot, *, dt: float = 1e-3, gui: bool = False
) -> Backend:
    """Create a simulator of ``robot``.

    Args:
        name: ``"pybullet"`` or ``"mujoco"`` (or a `BackendKind`).
        robot: the robot to load (its URDF).
        dt: simulator time step. [s]
        gui: open the simulator's viewer (PyBullet GUI; MuJoCo passive viewer).

    Raises:
        SimError: unknown backend name (the message lists the valid ones), bad dt.
    """
    kind = BackendKind.parse(name)
    if not isinstance(robot, Robot):
        raise SimError(f"make_backend needs a robots.Robot, got {type(robot).__name__}")
    if kind is BackendKind.PYBULLET:
        from ._pybullet import PyBulletBackend

        return PyBulletBackend(robot, dt=dt, gui=gui)
    from ._mujoco import MuJoCoBackend

    return MuJoCoBackend(robot, dt=dt, gui=gui)
