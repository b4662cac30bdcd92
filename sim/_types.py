"""Value types shared by the backends and the episode runner."""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np

from ._errors import SimError


class BackendKind(enum.Enum):
    """The simulators `make_backend` knows."""

    PYBULLET = "pybullet"
    MUJOCO = "mujoco"

    @classmethod
    def parse(cls, name: BackendKind | str) -> BackendKind:
        """A `BackendKind` from itself or its name (case-insensitive)."""
        if isinstance(name, BackendKind):
            return name
        if isinstance(name, str):
            try:
                return cls(name.lower())
            except ValueError:
                pass
        valid = ", ".join(k.value for k in cls)
        raise SimError(f"unknown simulator backend {name!r}; valid: {valid}")


@dataclasses.dataclass(frozen=True, kw_only=True)
class Push:
    """A constant force applied to a link during a time window.

    The force acts at the origin of the link's URDF frame, is expressed in the world
    frame, and is applied on every simulator step with ``start <= t < start + duration``.

    Attributes:
        force: (fx, fy, fz) in the world frame. [N]
        start: time the push begins. [s]
        duration: how long it lasts. [s]
        link: URDF link it acts on; None means the robot's torso frame.
    """

    force: tuple[float, float, float]  # [N], world frame
    start: float  # [s]
    duration: float  # [s]
    link: str | None = None

    def __post_init__(self) -> None:
        try:
            force = tuple(float(f) for f in self.force)
        except (TypeError, ValueError):
            raise SimError(
                f"push force must be 3 numbers (fx, fy, fz) [N], got {self.force!r}"
            ) from None
        if len(force) != 3 or not all(math.isfinite(f) for f in force):
            raise SimError(
                f"push force must be 3 finite numbers (fx, fy, fz) [N], got {self.force!r}"
            )
        object.__setattr__(self, "force", force)
        for name in ("start", "duration"):
            value = getattr(self, name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise SimError(f"push {name} must be a number [s], got {value!r}") from None
            if not math.isfinite(value) or value < 0:
                raise SimError(f"push {name} must be finite and >= 0 [s], got {value!r}")
            object.__setattr__(self, name, value)
        if self.duration <= 0:
            raise SimError(f"push duration must be > 0 [s], got {self.duration}")
        if self.link is not None and not isinstance(self.link, str):
            raise SimError(f"push link must be a link name or None, got {self.link!r}")

    @property
    def end(self) -> float:
        """Time the push stops. [s]"""
        return self.start + self.duration

    def active(self, t: float) -> bool:
        """True if the push acts at time ``t`` [s]."""
        return self.start <= t < self.end

    def to_json(self) -> dict:
        return {"force": list(self.force), "start": self.start, "duration": self.duration,
                "link": self.link}


@dataclasses.dataclass(frozen=True, kw_only=True)
class FootContact:
    """The ground's contact wrench on one foot, read after a step.

    Attributes:
        normal_force: total force along the ground normal (world z), >= 0. [N]
        tangential_force: total force in the ground plane, world (fx, fy), shape (2,). [N]
        cop: centre of pressure on the ground, world frame, shape (3,); NaN if no contact. [m]
        in_contact: the foot touches the ground with a positive normal force.
        n_points: number of contact points.
    """

    normal_force: float  # [N]
    tangential_force: np.ndarray  # [N], (2,) world
    cop: np.ndarray  # [m], (3,) world
    in_contact: bool
    n_points: int = 0

    @staticmethod
    def from_points(points: np.ndarray, forces: np.ndarray) -> FootContact:
        """Sum point forces on a flat ground (z = 0, normal +z).

        Args:
            points: contact positions in the world, shape (k, 3). [m]
            forces: ground force on the foot at each point, world, shape (k, 3). [N]
        """
        k = len(points)
        if k == 0:
            return _NO_CONTACT
        fn = forces[:, 2]
        return FootContact.from_sums(
            k, float(fn.sum()), forces[:, :2].sum(axis=0), (points * fn[:, None]).sum(axis=0)
        )

    @staticmethod
    def from_sums(
        n_points: int, normal_force: float, tangential_force, moment_points
    ) -> FootContact:
        """The same from sums over ``n_points`` >= 1 points: the normal force Σ f_z, the
        tangential force Σ (f_x, f_y) and Σ p f_z (3,)."""
        ft = np.asarray(tangential_force, dtype=float)
        if normal_force > 0.0:
            # On a plane, tangential forces exert no moment about horizontal axes:
            # the CoP is the normal-force-weighted mean of the points.
            cop = np.asarray(moment_points, dtype=float) / normal_force
            return FootContact(normal_force=normal_force, tangential_force=ft, cop=cop,
                               in_contact=True, n_points=n_points)
        return FootContact(normal_force=max(normal_force, 0.0), tangential_force=ft,
                           cop=np.full(3, np.nan), in_contact=False, n_points=n_points)


_NO_CONTACT = FootContact(
    normal_force=0.0, tangential_force=np.zeros(2), cop=np.full(3, np.nan), in_contact=False
)
