"""Planner settings: the gait to walk and the cost weights of eq. (1)."""

from __future__ import annotations

import dataclasses
import math

from robots import Side

from ._errors import PlannerError

#: Relative tolerance when checking that durations are whole multiples of ``dt``.
_GRID_TOLERANCE = 1e-6


def _finite(name: str, value: float, *, low: float | None = None, strict: bool = False) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise PlannerError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value):
        raise PlannerError(f"{name} must be finite, got {value}")
    if low is not None and (value <= low if strict else value < low):
        raise PlannerError(f"{name} must be {'>' if strict else '>='} {low}, got {value}")
    return value


def _multiple(name: str, value: float, dt: float) -> int:
    """``value / dt`` as an integer, or a PlannerError naming the field."""
    ratio = value / dt
    k = round(ratio)
    if abs(ratio - k) > _GRID_TOLERANCE * max(1.0, ratio):
        raise PlannerError(
            f"{name}={value} s is not a whole multiple of the planner sample time dt={dt} s"
        )
    return k


@dataclasses.dataclass(frozen=True, kw_only=True)
class Gait:
    """What walk to plan: timing, foot placement limits and the velocity profile.

    The walk is: an initial double support (both feet on the initial footholds), then
    steps (single support of ``step_duration`` followed by ``double_support``), and a
    final double support of at least ``final_double_support`` that lasts until
    ``duration``, ending at rest. The reference CoM velocity is the paper's profile:
    zero (stepping in place) before ``t_start_walk``, ``velocity`` along x until
    ``t_stop_walk``, zero again after (stepping in place).

    Every duration must be a whole multiple of ``dt``: phase switches fall on the
    planner knots, which is what makes the knot constraints hold at every instant.

    Attributes:
        step_duration: single-support time of one step. [s]
        double_support: double-support time between two steps. [s]
        initial_double_support: double support before the first step. [s]
        final_double_support: shortest double support after the last step. [s]
        step_width: nominal lateral distance between the feet centres; None: the
            robot's standing width. [m]
        step_width_min: smallest lateral distance between the feet (no leg crossing);
            None: 0.75 * step_width. [m]
        step_width_max: largest lateral distance between the feet; None:
            step_width + 0.1 m. [m]
        step_length_max: largest forward displacement of the landing foot relative to
            the stance foot. [m]
        step_length_min: smallest (most backward) displacement of the landing foot
            relative to the stance foot, usually negative. [m]
        lift_height: swing-foot apex height above the ground. [m]
        velocity: v_des, the desired forward CoM velocity while walking. [m/s]
        t_start_walk: when the reference velocity steps from 0 to ``velocity``. [s]
        t_stop_walk: when it steps back to 0. [s]
        velocity_ramp: the reference rises linearly from 0 at ``t_start_walk`` to
            ``velocity`` at ``t_start_walk + velocity_ramp`` and falls back linearly
            from ``t_stop_walk`` to 0 at ``t_stop_walk + velocity_ramp`` (0: steps, as in
            the paper). A ramp spares the walk a velocity step from standstill. [s]
        duration: total duration of the walk. [s]
        dt: planner sample time (knot spacing of the QP). [s]
        first_swing: the foot that makes the first step.
    """

    step_duration: float = 0.4  # [s]
    double_support: float = 0.1  # [s]
    initial_double_support: float = 0.3  # [s]
    final_double_support: float = 0.5  # [s]
    step_width: float | None = None  # [m]
    step_width_min: float | None = None  # [m]
    step_width_max: float | None = None  # [m]
    step_length_max: float = 0.6  # [m]
    step_length_min: float = -0.3  # [m]
    lift_height: float = 0.05  # [m]
    velocity: float = 1.0  # [m/s]
    t_start_walk: float = 2.0  # [s]
    t_stop_walk: float = 8.0  # [s]
    velocity_ramp: float = 0.0  # [s]
    duration: float = 10.0  # [s]
    dt: float = 0.1  # [s]
    first_swing: Side = Side.RIGHT

    def __post_init__(self) -> None:
        dt = _finite("dt", self.dt, low=0.0, strict=True)
        step = _finite("step_duration", self.step_duration, low=0.0, strict=True)
        ds = _finite("double_support", self.double_support, low=0.0, strict=True)
        ids = _finite("initial_double_support", self.initial_double_support, low=0.0, strict=True)
        fds = _finite("final_double_support", self.final_double_support, low=0.0, strict=True)
        duration = _finite("duration", self.duration, low=0.0, strict=True)
        if ds >= step:
            raise PlannerError(f"double_support={ds} s must be shorter than step_duration={step} s")
        for name, value in (
            ("step_duration", step),
            ("double_support", ds),
            ("initial_double_support", ids),
            ("final_double_support", fds),
            ("duration", duration),
        ):
            _multiple(name, value, dt)
        if ids + step + fds > duration + 1e-9:
            raise PlannerError(
                f"duration={duration} s is too short for one step: it needs at least "
                f"initial_double_support + step_duration + final_double_support = "
                f"{ids + step + fds:g} s"
            )
        if self.step_width is not None:
            _finite("step_width", self.step_width, low=0.0, strict=True)
        for name in ("step_width_min", "step_width_max"):
            value = getattr(self, name)
            if value is not None:
                _finite(name, value, low=0.0, strict=True)
        if (
            self.step_width_min is not None
            and self.step_width_max is not None
            and self.step_width_min > self.step_width_max
        ):
            raise PlannerError(
                f"step_width_min={self.step_width_min} m exceeds "
                f"step_width_max={self.step_width_max} m"
            )
        lmax = _finite("step_length_max", self.step_length_max)
        lmin = _finite("step_length_min", self.step_length_min)
        if lmin > lmax:
            raise PlannerError(f"step_length_min={lmin} m exceeds step_length_max={lmax} m")
        _finite("lift_height", self.lift_height, low=0.0, strict=True)
        _finite("velocity", self.velocity)
        t0 = _finite("t_start_walk", self.t_start_walk, low=0.0)
        t1 = _finite("t_stop_walk", self.t_stop_walk, low=0.0)
        if not t0 <= t1 <= duration:
            raise PlannerError(
                f"need 0 <= t_start_walk <= t_stop_walk <= duration, got t_start_walk={t0} s, "
                f"t_stop_walk={t1} s, duration={duration} s"
            )
        ramp = _finite("velocity_ramp", self.velocity_ramp, low=0.0)
        if t1 + ramp > duration + 1e-9:
            raise PlannerError(
                f"velocity_ramp={ramp} s after t_stop_walk={t1} s runs past duration={duration} s"
            )
        if not isinstance(self.first_swing, Side):
            raise PlannerError(
                f"first_swing must be a robots.Side (Side.LEFT or Side.RIGHT), "
                f"got {self.first_swing!r}"
            )

    @property
    def knots(self) -> int:
        """Number of planner intervals N (the QP has N + 1 knots)."""
        return round(self.duration / self.dt)

    def velocity_reference(self, t: float) -> float:
        """The reference forward CoM velocity at time ``t`` [s]. [m/s]"""
        t0, t1, ramp = self.t_start_walk, self.t_stop_walk, self.velocity_ramp
        if t < t0:
            return 0.0
        if ramp > 0:
            up = min(1.0, (t - t0) / ramp)
            down = 1.0 if t < t1 else max(0.0, 1.0 - (t - t1) / ramp)
            return self.velocity * min(up, down)
        return self.velocity if t < t1 else 0.0


def _pair(name: str, value, *, positive: bool) -> tuple[float, float]:
    if isinstance(value, int | float):
        value = (value, value)
    try:
        x, y = value
    except (TypeError, ValueError):
        raise PlannerError(
            f"weight {name} must be a number or an (x, y) pair, got {value!r}"
        ) from None
    out = []
    for axis, v in (("x", x), ("y", y)):
        v = _finite(f"weight {name}_{axis}", v, low=0.0, strict=positive)
        out.append(v)
    return (out[0], out[1])


@dataclasses.dataclass(frozen=True, kw_only=True)
class Weights:
    """The cost weights of eq. (1), one per horizontal axis (x forward, y lateral).

    The cost summed over the knots i = 1..N is, per axis a,
    ``alpha_a (ċ_a − ċ_ref_a)² + beta_a (z_a − z_ref_a)² + gamma_a μ_a²`` with
    μ_a = c̈_a / g the required coefficient of friction along that axis.

    Attributes:
        alpha: velocity-tracking weight (x, y), each > 0. [1/(m/s)²]
        beta: ZMP-centring weight (x, y), each >= 0. [1/m²]
        gamma: RCoF weight (x, y), each >= 0. [1]
    """

    alpha: tuple[float, float] = (1.0, 1.0)
    beta: tuple[float, float] = (0.0, 0.0)
    gamma: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "alpha", _pair("alpha", self.alpha, positive=True))
        object.__setattr__(self, "beta", _pair("beta", self.beta, positive=False))
        object.__setattr__(self, "gamma", _pair("gamma", self.gamma, positive=False))

    @classmethod
    def uniform(cls, alpha: float = 1.0, beta: float = 0.0, gamma: float = 0.0) -> Weights:
        """The same weight on both axes (the paper's scenarios 1 and 2)."""
        return cls(alpha=(alpha, alpha), beta=(beta, beta), gamma=(gamma, gamma))

    def as_dict(self) -> dict[str, list[float]]:
        return {"alpha": list(self.alpha), "beta": list(self.beta), "gamma": list(self.gamma)}
