"""The `Plan`: the solved walk, sampled at any time by exact LIPM interpolation."""

from __future__ import annotations

import bisect
import copy
import dataclasses
import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from robots import Side

from ._errors import PlannerError
from ._lipm import GRAVITY, interpolate
from ._schedule import Schedule, build_schedule
from ._settings import Gait, Weights

#: Version of the JSON layout written by `Plan.to_json`.
JSON_VERSION = 1


@dataclasses.dataclass(frozen=True, kw_only=True)
class FootState:
    """A foot's sole-centre motion in the world frame.

    Attributes:
        position: sole centre, shape (3,). [m]
        velocity: shape (3,). [m/s]
        acceleration: shape (3,). [m/s²]
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


@dataclasses.dataclass(frozen=True, kw_only=True)
class Footstep:
    """One contact of a foot: where it stands and when (a contact interval).

    Attributes:
        side: which foot.
        position: sole centre on the ground, world frame, shape (3,). [m]
        t_start: touch-down time (0 for the initial footholds). [s]
        t_end: lift-off time (the plan's duration for the last contact of a foot). [s]
    """

    side: Side
    position: np.ndarray
    t_start: float
    t_end: float


@dataclasses.dataclass(frozen=True, kw_only=True)
class PlanSample:
    """The plan at one instant (world frame, x forward, z up).

    Attributes:
        t: the time sampled, clamped to [0, duration]. [s]
        com_position: CoM, shape (3,), z constant at the LIPM height. [m]
        com_velocity: shape (3,), z component 0. [m/s]
        com_acceleration: shape (3,), z component 0. [m/s²]
        zmp: ZMP on the ground, shape (2,). [m]
        rcof: required coefficient of friction ‖c̈_xy‖ / g (LIPM: vertical force m g);
            the per-axis values are ``com_acceleration[:2] / g``.
        contacts: the feet on the ground.
        stance: the single stance foot, None in double support.
        feet: each foot's planned sole-centre motion.
        velocity_reference: the reference CoM velocity (x, y). [m/s]
    """

    t: float
    com_position: np.ndarray
    com_velocity: np.ndarray
    com_acceleration: np.ndarray
    zmp: np.ndarray
    rcof: float
    contacts: frozenset[Side]
    stance: Side | None
    feet: Mapping[Side, FootState]
    velocity_reference: np.ndarray


@dataclasses.dataclass(frozen=True)
class _Swing:
    t_lift: float
    t_land: float
    start: np.ndarray  # (3,)
    end: np.ndarray  # (3,)


def _swing_state(sw: _Swing, t: float, lift_height: float) -> FootState:
    """Minimum-jerk (quintic) horizontal motion, sextic ``64 h s³(1 − s)³`` lift.

    Both have zero velocity and acceleration at lift-off and touch-down; the lift
    peaks at ``lift_height`` at mid-swing.
    """
    duration = sw.t_land - sw.t_lift
    s = min(1.0, max(0.0, (t - sw.t_lift) / duration))
    q = 10 * s**3 - 15 * s**4 + 6 * s**5
    dq = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
    ddq = (60 * s - 180 * s**2 + 120 * s**3) / duration**2
    delta = sw.end - sw.start
    pos = sw.start + q * delta
    vel = dq * delta
    acc = ddq * delta
    r = 1.0 - s
    pos[2] += 64 * lift_height * s**3 * r**3
    vel[2] = 64 * lift_height * (3 * s**2 * r**3 - 3 * s**3 * r**2) / duration
    acc[2] = 64 * lift_height * (6 * s * r**3 - 18 * s**2 * r**2 + 6 * s**3 * r) / duration**2
    return FootState(position=pos, velocity=vel, acceleration=acc)


class Plan:
    """The planned walk: CoM, ZMP, footsteps and swing feet, sampled at any time.

    Between knots the CoM follows the exact LIPM solution for the piecewise-linear ZMP
    the QP chose, so sampling costs a few hyperbolic functions and no solve. Times
    outside [0, duration] clamp to the nearest end.

    Attributes:
        gait, weights, mu_max, zmp_margin: what was planned.
        robot_name: the robot it was planned for.
        com_height: the LIPM height (CoM height above the ground). [m]
        ground_height: z of the ground the feet stand on. [m]
        sole_size: (length, width) of the soles. [m]
        info: solver facts (status, iterations, timings, variables, constraints).
    """

    def __init__(
        self,
        *,
        gait: Gait,
        weights: Weights,
        mu_max: float,
        zmp_margin: float,
        robot_name: str,
        com_height: float,
        ground_height: float,
        sole_size: tuple[float, float],
        com: np.ndarray,
        com_velocity: np.ndarray,
        zmp: np.ndarray,
        zmp_velocity: np.ndarray,
        footholds: np.ndarray,
        info: Mapping[str, Any] | None = None,
    ) -> None:
        self.gait = gait
        self.weights = weights
        self.mu_max = float(mu_max)
        self.zmp_margin = float(zmp_margin)
        self.robot_name = robot_name
        self.com_height = float(com_height)
        self.ground_height = float(ground_height)
        self.sole_size = (float(sole_size[0]), float(sole_size[1]))
        self.omega = math.sqrt(GRAVITY / self.com_height)
        self.info = dict(info or {})
        n = gait.knots
        self._c = _frozen(com, (n + 1, 2))
        self._cd = _frozen(com_velocity, (n + 1, 2))
        self._z = _frozen(zmp, (n + 1, 2))
        self._u = _frozen(zmp_velocity, (n, 2))
        self._footholds = _frozen(footholds, None)
        self._times = _frozen(np.round(np.arange(n + 1) * gait.dt, 9), None)
        self.schedule: Schedule = build_schedule(gait)
        if self._footholds.shape != (self.schedule.footholds, 2):
            raise PlannerError(
                f"plan data: expected {self.schedule.footholds} footholds, "
                f"got shape {self._footholds.shape}"
            )
        self._build_contacts()

    # ------------------------------------------------------------------ structure
    def _build_contacts(self) -> None:
        sch, dt, gz = self.schedule, self.gait.dt, self.ground_height
        n = self.gait.knots
        steps = []
        for i, (k0, k1) in enumerate(sch.contact_knots(n)):
            pos = np.array([*self._footholds[i], gz])
            pos.setflags(write=False)
            steps.append(
                Footstep(
                    side=sch.sides[i],
                    position=pos,
                    t_start=round(k0 * dt, 9),
                    t_end=round(k1 * dt, 9),
                )
            )
        self.footsteps: tuple[Footstep, ...] = tuple(steps)
        self._swings: dict[Side, list[_Swing]] = {Side.LEFT: [], Side.RIGHT: []}
        for j in range(1, sch.steps + 1):
            side = sch.sides[j + 1]
            self._swings[side].append(
                _Swing(
                    t_lift=round(sch.lift_knot[j - 1] * dt, 9),
                    t_land=round(sch.land_knot[j - 1] * dt, 9),
                    start=np.array([*self._footholds[j - 1], gz]),
                    end=np.array([*self._footholds[j + 1], gz]),
                )
            )
        self._swing_lift = {s: [w.t_lift for w in v] for s, v in self._swings.items()}
        # Per side: its contacts in time order, to find where a standing foot is.
        self._contacts = {s: [f for f in steps if f.side is s] for s in Side}
        self._contact_start = {s: [f.t_start for f in v] for s, v in self._contacts.items()}

    @property
    def duration(self) -> float:
        return self.gait.duration

    @property
    def times(self) -> np.ndarray:
        """Knot times, shape (N + 1,). [s]"""
        return self._times

    @property
    def com(self) -> np.ndarray:
        """Horizontal CoM at the knots, shape (N + 1, 2). [m]"""
        return self._c

    @property
    def com_velocity(self) -> np.ndarray:
        """Horizontal CoM velocity at the knots, shape (N + 1, 2). [m/s]"""
        return self._cd

    @property
    def com_acceleration(self) -> np.ndarray:
        """Horizontal CoM acceleration at the knots, ω² (c − z), shape (N + 1, 2). [m/s²]"""
        return self.omega**2 * (self._c - self._z)

    @property
    def zmp(self) -> np.ndarray:
        """ZMP at the knots, shape (N + 1, 2). [m]"""
        return self._z

    @property
    def zmp_velocity(self) -> np.ndarray:
        """The QP's control: ZMP velocity on each interval, shape (N, 2). [m/s]"""
        return self._u

    @property
    def rcof(self) -> np.ndarray:
        """‖c̈_xy‖ / g at the knots, shape (N + 1,)."""
        return np.linalg.norm(self.com_acceleration, axis=1) / GRAVITY

    @property
    def velocity_reference(self) -> np.ndarray:
        """Reference CoM velocity at the knots, shape (N + 1, 2). [m/s]"""
        ref = np.zeros((self.gait.knots + 1, 2))
        ref[:, 0] = [self.gait.velocity_reference(t) for t in self._times]
        return ref

    @property
    def zmp_reference(self) -> np.ndarray:
        """z_ref (centre of the support box) at the knots, shape (N + 1, 2). [m]"""
        from ._qp import foothold_weights

        w = foothold_weights(self.schedule, self.gait.knots)
        ref = np.empty((self.gait.knots + 1, 2))
        ref[1:] = w @ self._footholds
        ref[0] = 0.5 * (self._footholds[0] + self._footholds[1])
        return ref

    @property
    def zmp_half_extents(self) -> np.ndarray:
        """Half size of the ZMP box the QP enforced (sole minus margin), shape (2,). [m]"""
        return 0.5 * np.asarray(self.sole_size) - self.zmp_margin

    @property
    def footholds_xy(self) -> np.ndarray:
        """Every foothold F[0..M+1] (the two initial feet, then the landings), shape
        (M + 2, 2). [m]"""
        return self._footholds

    def landing_time(self, side: Side, t: float) -> float:
        """When ``side``'s swing in progress at ``t`` lands (``t`` if it is standing). [s]"""
        swings = self._swings[side]
        i = bisect.bisect_right(self._swing_lift[side], t) - 1
        if i >= 0 and t < swings[i].t_land:
            return swings[i].t_land
        return float(t)

    def _replaced(self, **arrays: np.ndarray) -> Plan:
        """A copy with new knot arrays (``com``, ``com_velocity``, ``zmp``,
        ``zmp_velocity``) and ``footholds``, same gait and schedule (for re-planning)."""
        out = copy.copy(self)
        n = self.gait.knots
        shapes = {"com": (n + 1, 2), "com_velocity": (n + 1, 2), "zmp": (n + 1, 2),
                  "zmp_velocity": (n, 2), "footholds": self._footholds.shape}
        for name, value in arrays.items():
            setattr(out, "_" + {"com": "c", "com_velocity": "cd", "zmp": "z",
                                "zmp_velocity": "u"}.get(name, name),
                    _frozen(value, shapes[name]))
        out.info = dict(self.info, replanned=True)
        out._build_contacts()
        return out

    def step_lengths(self) -> np.ndarray:
        """Forward displacement of each step from its stance foot, shape (M,). [m]"""
        f = self._footholds
        return f[2:, 0] - f[1:-1, 0]

    # ------------------------------------------------------------------ sampling
    def sample(self, t: float) -> PlanSample:
        """The plan at time ``t`` [s] (clamped to [0, duration])."""
        t = min(max(float(t), 0.0), self.duration)
        dt = self.gait.dt
        n = self.gait.knots
        k = min(int(t / dt), n - 1)
        tau = t - k * dt
        c, cd, cdd, z = interpolate(
            self.omega, self._c[k], self._cd[k], self._z[k], self._u[k], tau
        )
        h = self.ground_height + self.com_height
        feet = {}
        contacts = set()
        for side in Side:
            state, down = self._foot(side, t)
            feet[side] = state
            if down:
                contacts.add(side)
        stance = next(iter(contacts)) if len(contacts) == 1 else None
        return PlanSample(
            t=t,
            com_position=np.array([c[0], c[1], h]),
            com_velocity=np.array([cd[0], cd[1], 0.0]),
            com_acceleration=np.array([cdd[0], cdd[1], 0.0]),
            zmp=z,
            rcof=float(math.hypot(cdd[0], cdd[1]) / GRAVITY),
            contacts=frozenset(contacts),
            stance=stance,
            feet=feet,
            velocity_reference=np.array([self.gait.velocity_reference(t), 0.0]),
        )

    def _foot(self, side: Side, t: float) -> tuple[FootState, bool]:
        swings = self._swings[side]
        i = bisect.bisect_right(self._swing_lift[side], t) - 1
        if i >= 0 and t < swings[i].t_land:
            return _swing_state(swings[i], t, self.gait.lift_height), False
        j = max(0, bisect.bisect_right(self._contact_start[side], t) - 1)
        pos = self._contacts[side][j].position.copy()
        return FootState(position=pos, velocity=np.zeros(3), acceleration=np.zeros(3)), True

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict[str, Any]:
        gait = dataclasses.asdict(self.gait)
        gait["first_swing"] = self.gait.first_swing.value
        return {
            "version": JSON_VERSION,
            "robot": self.robot_name,
            "gait": gait,
            "weights": self.weights.as_dict(),
            "mu_max": self.mu_max,
            "zmp_margin": self.zmp_margin,
            "com_height": self.com_height,
            "ground_height": self.ground_height,
            "sole_size": list(self.sole_size),
            "info": self.info,
            "knots": {
                "t": self._times.tolist(),
                "com": self._c.tolist(),
                "com_velocity": self._cd.tolist(),
                "zmp": self._z.tolist(),
                "zmp_velocity": self._u.tolist(),
                "rcof": self.rcof.tolist(),
            },
            "footsteps": [
                {
                    "side": f.side.value,
                    "position": f.position.tolist(),
                    "t_start": f.t_start,
                    "t_end": f.t_end,
                }
                for f in self.footsteps
            ],
            "footholds": self._footholds.tolist(),
        }

    def to_json(self, **kwargs: Any) -> str:
        """The plan as JSON text (`from_json` rebuilds it exactly)."""
        return json.dumps(self.to_dict(), **kwargs)

    @classmethod
    def from_json(cls, text: str | bytes) -> Plan:
        try:
            d = json.loads(text)
            if d.get("version") != JSON_VERSION:
                raise PlannerError(
                    f"plan JSON version {d.get('version')!r} is not supported "
                    f"(this planner reads version {JSON_VERSION})"
                )
            gait = dict(d["gait"])
            gait["first_swing"] = Side(gait["first_swing"])
            w = d["weights"]
            knots = d["knots"]
            return cls(
                gait=Gait(**gait),
                weights=Weights(
                    alpha=tuple(w["alpha"]), beta=tuple(w["beta"]), gamma=tuple(w["gamma"])
                ),
                mu_max=d["mu_max"],
                zmp_margin=d["zmp_margin"],
                robot_name=d["robot"],
                com_height=d["com_height"],
                ground_height=d["ground_height"],
                sole_size=tuple(d["sole_size"]),
                com=np.array(knots["com"], float),
                com_velocity=np.array(knots["com_velocity"], float),
                zmp=np.array(knots["zmp"], float),
                zmp_velocity=np.array(knots["zmp_velocity"], float),
                footholds=np.array(d["footholds"], float),
                info=d.get("info", {}),
            )
        except (KeyError, TypeError, ValueError) as e:
            if isinstance(e, PlannerError):
                raise
            raise PlannerError(f"not a valid plan JSON: {e!r}") from e

    def __repr__(self) -> str:
        return (
            f"Plan({self.robot_name!r}, {self.duration:g} s, {self.schedule.steps} steps, "
            f"v_des={self.gait.velocity:g} m/s)"
        )


def _frozen(a: np.ndarray, shape: tuple[int, ...] | None) -> np.ndarray:
    a = np.array(a, dtype=float)
    if shape is not None and a.shape != shape:
        raise PlannerError(f"plan data: expected shape {shape}, got {a.shape}")
    a.setflags(write=False)
    return a
