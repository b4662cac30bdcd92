"""The `Scenario`: what one tuning run simulates, which weights it tunes, how it scores.

A scenario is built in Python or loaded from a TOML file (`load_scenario`), and every
value is validated where it enters: unknown keys, wrong types, negative durations and
bounds that exclude the start point raise `TuneError` with the path of the bad field
(``pushes[1].duration: must be > 0, got -0.2``).

The file format, with a complete example and every key, is in ``docs/scenario.md``.
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import json
import math
import re
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import planner
import robots
import sim

from ._disturbance import DisturbanceSpec
from ._errors import TuneError
from ._fields import (
    _boolean,
    _check_keys,
    _enum,
    _FieldError,
    _integer,
    _nonnegative,
    _number,
    _positive,
    _string,
    _table,
    push_from_dict,
    push_to_dict,
)

__all__ = [
    "AXES",
    "WEIGHT_NAMES",
    "ControllerKind",
    "ObjectiveKind",
    "ObjectiveSpec",
    "Scenario",
    "Simulator",
    "WeightSpace",
    "scenario_from_dict",
    "scenario_to_toml",
]

#: The planner's three weights (paper eq. 1) and its two horizontal axes.
WEIGHT_NAMES: tuple[str, ...] = ("alpha", "beta", "gamma")
AXES: tuple[str, ...] = ("x", "y")
#: Bounds and start of the paper (section IV): 1 ≤ α ≤ 100, 0 ≤ β, γ ≤ 1000, start β = γ = 1000.
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "alpha": (1.0, 100.0),
    "beta": (0.0, 1000.0),
    "gamma": (0.0, 1000.0),
}
DEFAULT_START: dict[str, float] = {"alpha": 1.0, "beta": 1000.0, "gamma": 1000.0}
#: Value of a weight neither tuned nor fixed: the velocity-tracking-only plan.
DEFAULT_FIXED: dict[str, float] = {"alpha": 1.0, "beta": 0.0, "gamma": 0.0}
#: λ of J (eq. 2), the fall penalty weight [(m/s)² s / m], and the height error it
#: tolerates [m]: a scenario's defaults, and ``robustwalk walk``'s.
DEFAULT_LAMBDA = 1000.0
DEFAULT_FALL_THRESHOLD = 0.1  # [m]
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


#: Which `sim` backend runs the episodes: `sim.BackendKind` itself, under tune's old name.
Simulator = sim.BackendKind


class ControllerKind(enum.Enum):
    """The closed loop's controller: the walking MPC, or joint PD standing still."""

    MPC = "mpc"
    PD = "pd"


class ObjectiveKind(enum.Enum):
    """What an evaluation computes: J(δ) of a simulated walk, or a cheap known function."""

    WALK = "walk"
    QUADRATIC = "quadratic"


def _check_controller_settings(kind: ControllerKind, settings: Mapping[str, Any]) -> None:
    """Fail at load, not in every evaluation, on a controller setting the controller
    would reject: unknown keys (close matches and the valid ones named) and bad values.

    A ``weights`` table is checked as `wbc.WholeBodyWeights` fields (it overrides the
    robot's default weights).
    """
    if not settings:
        return
    if kind is ControllerKind.PD:
        raise _FieldError(
            "controller_settings", f"{', '.join(sorted(settings))}: the PD controller takes none"
        )
    import wbc

    valid = [f.name for f in dataclasses.fields(wbc.MPCSettings)]
    _check_keys(settings, valid, "controller_settings")
    plain = {k: v for k, v in settings.items() if k != "weights"}
    try:
        wbc.MPCSettings(**plain)
    except (TypeError, ValueError) as e:  # WBCError is a ValueError
        raise _FieldError("controller_settings", str(e)) from None
    weights = settings.get("weights")
    if isinstance(weights, Mapping):
        fields = [f.name for f in dataclasses.fields(wbc.WholeBodyWeights)]
        _check_keys(weights, fields, "controller_settings.weights")
        try:
            wbc.WholeBodyWeights(**weights)
        except (TypeError, ValueError) as e:
            raise _FieldError("controller_settings.weights", str(e)) from None
    elif weights is not None and not isinstance(weights, wbc.WholeBodyWeights):
        raise _FieldError(
            "controller_settings.weights",
            f"expected a table of whole-body weights, got {weights!r}",
        )


def mpc_settings_from_table(
    kind: ControllerKind, settings: Any, path: str = "controller_settings"
) -> Any:
    """The scenario's ``controller_settings`` as the controller's own type: a
    `wbc.MPCSettings` for the MPC (its ``weights`` table becomes ``weight_overrides``,
    overrides of the walked robot's default weights), None for the PD controller.

    Accepts a `wbc.MPCSettings` as it is, or a table (checked as by
    `_check_controller_settings`: a bad key or value fails with its field path).
    """
    import wbc

    if isinstance(settings, wbc.MPCSettings):
        if kind is ControllerKind.PD:
            raise _FieldError(path, "the PD controller takes no settings")
        return settings
    table = dict(_table(settings if settings is not None else {}, path))
    _check_controller_settings(kind, table)
    if kind is ControllerKind.PD:
        return None
    weights = table.pop("weights", None)
    if isinstance(weights, Mapping):
        table["weight_overrides"] = {k: float(v) for k, v in weights.items()}
    elif weights is not None:
        table["weights"] = weights
    for name in ("locked_joints", "posture_weights"):
        if isinstance(table.get(name), list):
            table[name] = tuple(table[name])
    if isinstance(table.get("dynamics"), Mapping):
        try:
            table["dynamics"] = wbc.DynamicsSettings(**table["dynamics"])
        except (TypeError, ValueError) as e:
            raise _FieldError(f"{path}.dynamics", str(e)) from None
    try:
        return wbc.MPCSettings(**table)
    except (TypeError, ValueError) as e:
        raise _FieldError(path, str(e)) from None


def mpc_settings_to_table(settings: Any) -> dict[str, Any]:
    """The TOML table of `mpc_settings_from_table`: the fields that differ from
    `wbc.MPCSettings()` (so an all-default controller writes an empty table), the
    weights as one ``weights`` table of overrides."""
    if settings is None:
        return {}
    import wbc

    default = wbc.MPCSettings()
    out: dict[str, Any] = {}
    for f in dataclasses.fields(settings):
        value = getattr(settings, f.name)
        if f.name in ("weights", "weight_overrides") or value == getattr(default, f.name):
            continue
        if dataclasses.is_dataclass(value):
            value = dataclasses.asdict(value)
        elif isinstance(value, tuple):
            value = list(value)
        out[f.name] = value
    weights: dict[str, float] = {}
    if settings.weights is not None:
        weights.update(dataclasses.asdict(settings.weights))
    weights.update(settings.weight_overrides or {})
    if weights:
        out["weights"] = weights
    return out


def _weight_names() -> tuple[str, ...]:
    return WEIGHT_NAMES + tuple(f"{w}_{a}" for w in WEIGHT_NAMES for a in AXES)


def _base(name: str) -> str:
    return name.split("_")[0]


def _name_error(name: str) -> str | None:
    """Why ``name`` is not a weight of any space, with the valid choices; or None."""
    from . import _controller_space as ctl

    if ctl.is_controller_name(name):
        return ctl.name_error(name)
    if name in _weight_names():
        return None
    close = difflib.get_close_matches(name, _weight_names(), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return (
        f"unknown weight {name!r}{hint}; valid: {', '.join(_weight_names())}, "
        "wbc.<field> (a weight of wbc.WholeBodyWeights) or mpc.<field> (a number of "
        "wbc.MPCSettings)"
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class WeightSpace:
    """The weights δ: which are tuned (bounds, start point, scale) and the fixed rest.

    A planner weight is named ``alpha``, ``beta``, ``gamma`` (the same value on both axes)
    or per axis ``alpha_x``, ``alpha_y``, ... (paper scenario 3). Each of the three
    weights must be given either whole or per axis, not both; a weight neither tuned nor
    fixed takes `DEFAULT_FIXED` (α = 1, β = γ = 0). Bounds default to the paper's
    (`DEFAULT_BOUNDS`), the start point to β = γ = 1000, α = 1.

    The whole-body MPC's weights and settings are named ``wbc.<field>`` (a field of
    `wbc.WholeBodyWeights`: ``wbc.com``, ``wbc.wrench``, ``wbc.torque``, ...) and
    ``mpc.<field>`` (a numeric field of `wbc.MPCSettings`: ``mpc.iterations``, an
    integer, ...); see `tune._controller_space`. They need bounds; their start defaults to
    the MPC's default (G1's) within those bounds; one neither tuned nor fixed keeps the
    MPC's default.

    Attributes:
        tuned: names of the tuned weights, in the order of the optimizer's dimensions.
        bounds: (low, high) per tuned weight; defaults filled in.
        start: start value per tuned weight; defaults filled in.
        fixed: values of weights that are not tuned.
        log: tuned weights the optimizer explores on a log scale (low must be > 0).
    """

    tuned: tuple[str, ...]
    bounds: dict[str, tuple[float, float]] = dataclasses.field(default_factory=dict)
    start: dict[str, float] = dataclasses.field(default_factory=dict)
    fixed: dict[str, float] = dataclasses.field(default_factory=dict)
    log: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        from . import _controller_space as ctl

        if isinstance(self.tuned, str) or not isinstance(self.tuned, Sequence):
            raise _FieldError("weights.tuned", f"expected a list of names, got {self.tuned!r}")
        tuned = tuple(_string(n, f"weights.tuned[{i}]") for i, n in enumerate(self.tuned))
        if not tuned:
            raise _FieldError("weights.tuned", "must name at least one weight")
        for i, name in enumerate(tuned):
            error = _name_error(name)
            if error is not None:
                raise _FieldError(f"weights.tuned[{i}]", error)
            if tuned.index(name) != i:
                raise _FieldError(f"weights.tuned[{i}]", f"{name!r} is listed twice")
        for what, table in (("bounds", self.bounds), ("start", self.start)):
            _table(table, f"weights.{what}")
            for key in table:
                if key not in tuned:
                    raise _FieldError(
                        f"weights.{what}.{key}",
                        f"not a tuned weight; tuned: {', '.join(tuned)}",
                    )
        _table(self.fixed, "weights.fixed")
        for key in self.fixed:
            error = _name_error(str(key))
            if error is not None:
                raise _FieldError(f"weights.fixed.{key}", error)
            if key in tuned:
                raise _FieldError(f"weights.fixed.{key}", "is also tuned; give it one role")
        if isinstance(self.log, str) or not isinstance(self.log, Sequence):
            raise _FieldError("weights.log", f"expected a list of tuned names, got {self.log!r}")
        log = tuple(_string(n, f"weights.log[{i}]") for i, n in enumerate(self.log))
        for i, name in enumerate(log):
            if name not in tuned:
                raise _FieldError(
                    f"weights.log[{i}]",
                    f"{name!r} is not a tuned weight; tuned: {', '.join(tuned)}",
                )
            if log.index(name) != i:
                raise _FieldError(f"weights.log[{i}]", f"{name!r} is listed twice")
        given = list(tuned) + list(self.fixed)
        for w in WEIGHT_NAMES:
            whole = w in given
            per_axis = [n for n in given if n.startswith(w + "_")]
            if whole and per_axis:
                raise _FieldError(
                    "weights",
                    f"{w!r} is given both whole and per axis ({', '.join(per_axis)}); use one form",
                )
        bounds: dict[str, tuple[float, float]] = {}
        start: dict[str, float] = {}
        for name in tuned:
            path = f"weights.bounds.{name}"
            controller = ctl.is_controller_name(name)
            integer = controller and ctl.field_kind(name) is int
            if controller and name not in self.bounds:
                raise _FieldError(
                    path,
                    "missing: whole-body and MPC names have no default bounds; give [low, high]",
                )
            if controller:
                b = self.bounds[name]
            else:
                b = self.bounds.get(name, DEFAULT_BOUNDS[_base(name)])
            if isinstance(b, str) or not isinstance(b, Sequence) or len(b) != 2:
                raise _FieldError(path, f"expected [low, high], got {b!r}")
            lo, hi = _number(b[0], f"{path}[0]"), _number(b[1], f"{path}[1]")
            if lo < 0:
                raise _FieldError(path, f"weights are >= 0, got low = {lo:g}")
            if not hi > lo:
                raise _FieldError(path, f"high must exceed low, got [{lo:g}, {hi:g}]")
            if integer and not (lo.is_integer() and hi.is_integer()):
                raise _FieldError(path, f"{name} is an integer; got [{lo:g}, {hi:g}]")
            if name in log and not lo > 0:
                raise _FieldError(path, f"a log-scale weight needs low > 0, got {lo:g}")
            bounds[name] = (lo, hi)
            if controller:
                default = ctl.default_value(name)
                if not math.isfinite(default):
                    default = lo
            else:
                default = DEFAULT_START[_base(name)]
            s = _number(self.start.get(name, min(max(default, lo), hi)), f"weights.start.{name}")
            if not lo <= s <= hi:
                raise _FieldError(
                    f"weights.start.{name}",
                    f"start {s:g} is outside the bounds [{lo:g}, {hi:g}]",
                )
            if integer and not s.is_integer():
                raise _FieldError(f"weights.start.{name}", f"{name} is an integer; got {s:g}")
            start[name] = float(round(s)) if integer else s
            if controller:
                for where, v in ((f"{path}[0]", lo), (f"{path}[1]", hi)):
                    error = ctl.check_value(name, v)
                    if error is not None:
                        raise _FieldError(where, f"the MPC rejects {name} = {v:g}: {error}")
        fixed = {}
        for k, v in self.fixed.items():
            path = f"weights.fixed.{k}"
            value = _nonnegative(_number(v, path), path)
            if ctl.is_controller_name(k):
                if ctl.field_kind(k) is int and not value.is_integer():
                    raise _FieldError(path, f"{k} is an integer; got {value:g}")
                error = ctl.check_value(k, value)
                if error is not None:
                    raise _FieldError(path, f"the MPC rejects {k} = {value:g}: {error}")
            fixed[k] = value
        object.__setattr__(self, "tuned", tuned)
        object.__setattr__(self, "bounds", bounds)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "fixed", fixed)
        object.__setattr__(self, "log", log)

    @property
    def dimension(self) -> int:
        return len(self.tuned)

    @property
    def integer(self) -> tuple[str, ...]:
        """The tuned names that take integer values (``mpc.iterations``, ...)."""
        from . import _controller_space as ctl

        return tuple(
            n for n in self.tuned if ctl.is_controller_name(n) and ctl.field_kind(n) is int
        )

    @property
    def controller_names(self) -> tuple[str, ...]:
        """The ``wbc.*`` and ``mpc.*`` names, tuned or fixed."""
        from . import _controller_space as ctl

        return tuple(n for n in (*self.tuned, *self.fixed) if ctl.is_controller_name(n))

    def start_point(self) -> dict[str, float]:
        """The start weights, {tuned name: value} (integer names as int)."""
        integer = self.integer
        return {n: round(v) if n in integer else v for n, v in self.start.items()}

    def _values(self, point: Mapping[str, float]) -> dict[str, float]:
        values = dict(self.fixed)
        for name in self.tuned:
            if name not in point:
                raise TuneError(f"weight point {dict(point)} misses {name!r}")
            lo, hi = self.bounds[name]
            v = float(point[name])
            if not lo - 1e-9 * max(1.0, abs(hi)) <= v <= hi + 1e-9 * max(1.0, abs(hi)):
                raise TuneError(f"weight {name} = {v:g} is outside its bounds [{lo:g}, {hi:g}]")
            values[name] = v
        return values

    def per_axis(self, point: Mapping[str, float]) -> dict[str, tuple[float, float]]:
        """All three planner weights as (x, y) pairs, for a point {tuned name: value}.

        Raises:
            TuneError: the point misses a tuned weight or lies outside the bounds.
        """
        values = self._values(point)
        out: dict[str, tuple[float, float]] = {}
        for w in WEIGHT_NAMES:
            if w in values:
                out[w] = (values[w], values[w])
            else:
                out[w] = tuple(values.get(f"{w}_{a}", DEFAULT_FIXED[w]) for a in AXES)  # type: ignore[assignment]
        return out

    def to_planner(self, point: Mapping[str, float]) -> Any:
        """The `planner.Weights` of a point {tuned name: value}."""
        import planner

        return planner.Weights(**self.per_axis(point))

    def controller_values(self, point: Mapping[str, float]) -> dict[str, float]:
        """The point's ``wbc.*`` and ``mpc.*`` values, fixed ones included (integers rounded).

        Raises:
            TuneError: the point misses a tuned weight or lies outside the bounds.
        """
        values = self._values(point)
        return {
            n: float(round(values[n])) if _is_int(n) else values[n] for n in self.controller_names
        }

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "tuned": list(self.tuned),
            "bounds": {k: list(v) for k, v in self.bounds.items()},
            "start": dict(self.start),
            "fixed": dict(self.fixed),
        }
        if self.log:  # written only when used: planner-only scenarios are unchanged
            d["log"] = list(self.log)
        return d


def _is_int(name: str) -> bool:
    from . import _controller_space as ctl

    return ctl.field_kind(name) is int


def gait_from_dict(table: Any, path: str) -> planner.Gait:
    """A `planner.Gait` from a ``[gait]`` table of its fields (``first_swing`` as
    ``"left"`` / ``"right"``); a missing field keeps the planner's default.

    Raises:
        _FieldError: under ``path``: an unknown key (with the close match and the valid
            ones) or a value the planner rejects.
    """
    kwargs = dict(_table(table, path))
    _check_keys(kwargs, [f.name for f in dataclasses.fields(planner.Gait)], path)
    side = kwargs.get("first_swing")
    if side is not None and not isinstance(side, robots.Side):
        valid = ", ".join(repr(s.value) for s in robots.Side)
        try:
            kwargs["first_swing"] = robots.Side(side)
        except ValueError:
            raise _FieldError(
                f"{path}.first_swing", f"unknown side {side!r}; valid: {valid}"
            ) from None
    try:
        return planner.Gait(**kwargs)
    except (TypeError, ValueError) as e:  # PlannerError is a ValueError
        raise _FieldError(path, str(e)) from None


def gait_to_dict(gait: planner.Gait) -> dict[str, Any]:
    """Every field of a gait as `gait_from_dict` reads it (None, the planner's "derive it
    from the robot", is left out: TOML has no null)."""
    d = {f.name: getattr(gait, f.name) for f in dataclasses.fields(gait)}
    d["first_swing"] = gait.first_swing.value
    return {k: v for k, v in d.items() if v is not None}


@dataclasses.dataclass(frozen=True, kw_only=True)
class ObjectiveSpec:
    """What one evaluation computes. ``QUADRATIC`` is a hook for tests and benchmarks.

    Attributes:
        kind: `ObjectiveKind.WALK` (J(δ) of a simulated walk) or ``QUADRATIC``
            (Σ ((w − minimum_w) / (high_w − low_w))², known minimum 0).
        minimum: where the quadratic's minimum is (tuned name → value); default: 30 % of
            each range above its low bound.
        crash_calls: calls whose evaluation kills its worker process (``os._exit``),
            to exercise the worker-death path.
        crash_once: a crashing call crashes only its first attempt (marker file in the
            run directory), so its retry succeeds.
        sleep: wall time each quadratic evaluation sleeps, to stand for an episode. [s]
        aggregate: the value of an evaluation of K episodes: ``"mean"``, ``"cvar:A"``
            (mean of the worst A fraction) or ``"worst"`` (see `tune._risk`).
    """

    kind: ObjectiveKind = ObjectiveKind.WALK
    minimum: dict[str, float] = dataclasses.field(default_factory=dict)
    crash_calls: tuple[int, ...] = ()
    crash_once: bool = False
    sleep: float = 0.0  # [s]
    aggregate: str = "mean"

    def __post_init__(self) -> None:
        from ._risk import Aggregate

        object.__setattr__(self, "kind", _enum(ObjectiveKind, self.kind, "objective.kind"))
        try:
            agg = Aggregate.parse(_string(self.aggregate, "objective.aggregate"))
        except _FieldError:
            raise
        except TuneError as e:
            raise _FieldError("objective.aggregate", str(e)) from None
        object.__setattr__(self, "aggregate", str(agg))
        _table(self.minimum, "objective.minimum")
        object.__setattr__(
            self,
            "minimum",
            {k: _number(v, f"objective.minimum.{k}") for k, v in self.minimum.items()},
        )
        if isinstance(self.crash_calls, str) or not isinstance(self.crash_calls, Sequence):
            raise _FieldError("objective.crash_calls", f"expected a list, got {self.crash_calls!r}")
        object.__setattr__(
            self,
            "crash_calls",
            tuple(
                _integer(c, f"objective.crash_calls[{i}]") for i, c in enumerate(self.crash_calls)
            ),
        )
        _boolean(self.crash_once, "objective.crash_once")
        object.__setattr__(
            self,
            "sleep",
            _nonnegative(_number(self.sleep, "objective.sleep"), "objective.sleep"),
        )

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"kind": self.kind.value}
        if self.minimum:
            d["minimum"] = dict(self.minimum)
        if self.crash_calls:
            d["crash_calls"] = list(self.crash_calls)
        if self.crash_once:
            d["crash_once"] = True
        if self.sleep:
            d["sleep"] = self.sleep
        if self.aggregate != "mean":  # written only when set: older runs stay equal
            d["aggregate"] = self.aggregate
        return d


@dataclasses.dataclass(frozen=True, kw_only=True)
class Scenario:
    """One tuning problem: the closed loop to simulate, its disturbances, the weights to tune.

    Attributes:
        name: short name (presets: ``s2-push``, ...).
        description: one line.
        robot: a `robots.load` name or robot TOML file (in a scenario file, relative to it).
        gait: the `planner.Gait` (step timing, velocity profile, ...); a mapping of its
            fields is converted (and checked) on construction, as a TOML ``[gait]`` table.
        duration: simulated time of one episode. [s]
        pushes: the external pushes.
        friction: ground friction coefficient in the simulator.
        backend: the simulator.
        controller: the walking MPC, or PD standing still (baseline, tests).
        controller_settings: the MPC's `wbc.MPCSettings` (given as one, or as the TOML
            table / keyword mapping it is made from at load; its ``weights`` table
            overrides the walked robot's default weights); None for the PD controller.
        mu_max: the friction coefficient the planner's friction cone assumes.
        weights: the weight space.
        lambda_: λ of J (eq. 2): weight of the fall penalty φ. [(m/s)² s / m]
        fall_threshold: |h_N − h_des| above which φ > 0. [m]
        seed: the run seed (optimizer and evaluations).
        calls: default number of evaluations of a run.
        initial_points: default number of evaluations before the GP model is used
            (the start point counts as one).
        timeout: wall time one evaluation may take before it is scored as a fall. [s]
        objective: what an evaluation computes (see `ObjectiveSpec`).
        replan: re-plan the LIPM QP online from the measured CoM during each walk
            (`planner.RecedingPlanner` with its default settings); False, the paper's
            plan-once mode, by default.
        random: disturbances drawn per episode (pushes, friction, model errors, sensor
            noise; `DisturbanceSpec`), or None: the fixed ones only.
        episodes: K, the episodes of one evaluation; episode k of every evaluation of a
            run meets the same draw (common random numbers, `episode_seed`).
        safe: safe exploration: the optimizer proposes only points whose modelled
            probability of falling is below this (None: plain gp_hedge).
    """

    name: str
    description: str = ""
    robot: str = "g1"
    gait: planner.Gait = dataclasses.field(default_factory=planner.Gait)
    duration: float  # [s]
    pushes: tuple[Any, ...] = ()  # sim.Push
    friction: float = 1.0
    backend: Simulator = Simulator.PYBULLET
    controller: ControllerKind = ControllerKind.MPC
    controller_settings: Any = None
    mu_max: float = 0.4
    weights: WeightSpace = dataclasses.field(
        default_factory=lambda: WeightSpace(tuned=("beta", "gamma"), fixed={"alpha": 1.0})
    )
    lambda_: float = DEFAULT_LAMBDA
    fall_threshold: float = DEFAULT_FALL_THRESHOLD  # [m]
    seed: int = 0
    calls: int = 30
    initial_points: int = 10
    timeout: float = 1800.0  # [s]
    objective: ObjectiveSpec = dataclasses.field(default_factory=ObjectiveSpec)
    replan: bool = False
    random: DisturbanceSpec | None = None
    episodes: int = 1
    safe: float | None = None

    def __post_init__(self) -> None:
        if not _string(self.name, "name"):
            raise _FieldError("name", "must not be empty")
        _string(self.description, "description")
        _string(self.robot, "robot")
        if not isinstance(self.gait, planner.Gait):
            object.__setattr__(self, "gait", gait_from_dict(self.gait, "gait"))
        object.__setattr__(
            self, "duration", _positive(_number(self.duration, "duration"), "duration")
        )
        pushes = self.pushes
        if isinstance(pushes, str | Mapping) or not isinstance(pushes, Sequence):
            raise _FieldError("pushes", f"expected a list of pushes, got {pushes!r}")
        for i, p in enumerate(pushes):
            if not isinstance(p, sim.Push):
                raise _FieldError(f"pushes[{i}]", f"expected a sim.Push, got {p!r}")
            if p.start >= self.duration:
                raise _FieldError(
                    f"pushes[{i}].start",
                    f"{p.start:g} s is not within the episode (duration {self.duration:g} s)",
                )
        object.__setattr__(self, "pushes", tuple(pushes))
        object.__setattr__(
            self, "friction", _positive(_number(self.friction, "friction"), "friction")
        )
        object.__setattr__(self, "backend", _enum(Simulator, self.backend, "backend"))
        object.__setattr__(self, "controller", _enum(ControllerKind, self.controller, "controller"))
        object.__setattr__(
            self,
            "controller_settings",
            mpc_settings_from_table(self.controller, self.controller_settings),
        )
        object.__setattr__(self, "mu_max", _positive(_number(self.mu_max, "mu_max"), "mu_max"))
        if not isinstance(self.weights, WeightSpace):
            raise _FieldError("weights", f"expected a WeightSpace, got {self.weights!r}")
        object.__setattr__(self, "lambda_", _nonnegative(_number(self.lambda_, "lambda"), "lambda"))
        object.__setattr__(
            self,
            "fall_threshold",
            _nonnegative(_number(self.fall_threshold, "fall_threshold"), "fall_threshold"),
        )
        seed = _integer(self.seed, "seed")
        if seed < 0:
            raise _FieldError("seed", f"must be >= 0, got {seed}")
        calls = _integer(self.calls, "calls")
        if calls < 1:
            raise _FieldError("calls", f"must be >= 1, got {calls}")
        initial = _integer(self.initial_points, "initial_points")
        if initial < 1:
            raise _FieldError("initial_points", f"must be >= 1, got {initial}")
        object.__setattr__(self, "timeout", _positive(_number(self.timeout, "timeout"), "timeout"))
        _boolean(self.replan, "replan")
        if self.replan and self.controller is not ControllerKind.MPC:
            raise _FieldError("replan", "needs controller = 'mpc' (the PD controller has no plan)")
        controller_names = self.weights.controller_names
        if controller_names and self.controller is not ControllerKind.MPC:
            raise _FieldError(
                "weights",
                f"{', '.join(controller_names)} need controller = 'mpc' "
                "(the PD controller has no whole-body weights)",
            )
        table = mpc_settings_to_table(self.controller_settings)
        for name in controller_names:
            group, _, field = name.partition(".")
            given = table.get("weights", {}) if group == "wbc" else table
            if field in given:
                where = f"weights.{field}" if group == "wbc" else field
                raise _FieldError(
                    f"controller_settings.{where}",
                    f"also set by the weight space ({name}); give it one role",
                )
        if self.random is not None:
            if not isinstance(self.random, DisturbanceSpec):
                raise _FieldError("random", f"expected a DisturbanceSpec, got {self.random!r}")
            self.random.check(self.duration)
        episodes = _integer(self.episodes, "episodes")
        if episodes < 1:
            raise _FieldError("episodes", f"must be >= 1, got {episodes}")
        if self.safe is not None:
            safe = _number(self.safe, "safe")
            if not 0.0 < safe < 1.0:
                raise _FieldError("safe", f"a fall probability in (0, 1), got {safe:g}")
            object.__setattr__(self, "safe", safe)
        if not isinstance(self.objective, ObjectiveSpec):
            raise _FieldError("objective", f"expected an ObjectiveSpec, got {self.objective!r}")
        for key in self.objective.minimum:
            if key not in self.weights.tuned:
                raise _FieldError(
                    f"objective.minimum.{key}",
                    f"not a tuned weight; tuned: {', '.join(self.weights.tuned)}",
                )

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def make_gait(self) -> planner.Gait:
        """The `planner.Gait` of this scenario (``gait``; kept for older callers)."""
        return self.gait

    def to_dict(self) -> dict[str, Any]:
        """A TOML/JSON-able dict that `scenario_from_dict` turns back into this scenario."""
        d: dict[str, Any] = {
            "name": self.name,
            "description": self.description,
            "robot": self.robot,
            "duration": self.duration,
            "friction": self.friction,
            "backend": self.backend.value,
            "controller": self.controller.value,
            "mu_max": self.mu_max,
            "lambda": self.lambda_,
            "fall_threshold": self.fall_threshold,
            "seed": self.seed,
            "calls": self.calls,
            "initial_points": self.initial_points,
            "timeout": self.timeout,
            "gait": gait_to_dict(self.gait),
            "controller_settings": mpc_settings_to_table(self.controller_settings),
            "pushes": [push_to_dict(p) for p in self.pushes],
            "weights": self.weights.to_dict(),
            "objective": self.objective.to_dict(),
        }
        if self.replan:  # written only when on: scenarios of the paper's mode are unchanged
            d["replan"] = True
        # The same for the distributions, K and safe exploration (issue 16).
        if self.episodes != 1:
            d["episodes"] = self.episodes
        if self.safe is not None:
            d["safe"] = self.safe
        if self.random is not None:
            d["random"] = self.random.to_dict()
        return d


_SCALARS: dict[str, Callable[[Any, str], Any]] = {
    "name": _string,
    "description": _string,
    "robot": _string,
    "duration": _number,
    "friction": _number,
    "backend": _string,
    "controller": _string,
    "mu_max": _number,
    "lambda": _number,
    "fall_threshold": _number,
    "seed": _integer,
    "calls": _integer,
    "initial_points": _integer,
    "timeout": _number,
    "replan": _boolean,
    "episodes": _integer,
    "safe": _number,
}
_TABLES = ("gait", "controller_settings", "pushes", "weights", "objective", "random")


def scenario_from_dict(data: Mapping[str, Any], *, source: str = "scenario") -> Scenario:
    """Build and validate a `Scenario` from a TOML-shaped dict (see the module docstring).

    Raises:
        TuneError: naming ``source`` and the path of the first bad field.
    """
    try:
        return _from_dict(data)
    except _FieldError as e:
        raise TuneError(f"{source}: {e}") from None


def _from_dict(data: Mapping[str, Any]) -> Scenario:
    data = _table(data, "scenario")
    _check_keys(data, (*_SCALARS, *_TABLES), "")
    if "name" not in data:
        raise _FieldError("name", "missing (every scenario needs a name)")
    if "duration" not in data:
        raise _FieldError("duration", "missing (episode length in seconds)")
    kwargs: dict[str, Any] = {}
    for key, check in _SCALARS.items():
        if key in data:
            kwargs["lambda_" if key == "lambda" else key] = check(data[key], key)
    if "gait" in data:
        kwargs["gait"] = gait_from_dict(data["gait"], "gait")
    if "controller_settings" in data:
        kwargs["controller_settings"] = dict(
            _table(data["controller_settings"], "controller_settings")
        )
    if "pushes" in data:
        raw = data["pushes"]
        if isinstance(raw, str | Mapping) or not isinstance(raw, Sequence):
            raise _FieldError("pushes", f"expected an array of tables [[pushes]], got {raw!r}")
        kwargs["pushes"] = tuple(push_from_dict(p, f"pushes[{i}]") for i, p in enumerate(raw))
    if "weights" in data:
        w = _table(data["weights"], "weights")
        _check_keys(w, ("tuned", "bounds", "start", "fixed", "log"), "weights")
        if "tuned" not in w:
            raise _FieldError("weights.tuned", "missing (the list of weights to tune)")
        kwargs["weights"] = WeightSpace(
            tuned=w["tuned"],
            bounds=_dotted(w.get("bounds", {}), "weights.bounds"),
            start=_dotted(w.get("start", {}), "weights.start"),
            fixed=_dotted(w.get("fixed", {}), "weights.fixed"),
            log=w.get("log", ()),
        )
    if "random" in data:
        kwargs["random"] = DisturbanceSpec.from_dict(data["random"])
    if isinstance(data.get("objective"), str):  # objective = "cvar:0.2": the aggregate alone
        kwargs["objective"] = ObjectiveSpec(aggregate=data["objective"])
    elif "objective" in data:
        o = _table(data["objective"], "objective")
        _check_keys(
            o, ("kind", "minimum", "crash_calls", "crash_once", "sleep", "aggregate"), "objective"
        )
        if "kind" in o:
            _string(o["kind"], "objective.kind")
        kwargs["objective"] = ObjectiveSpec(**o)
    return Scenario(**kwargs)


def _dotted(value: Any, path: str) -> dict[str, Any]:
    """A weights table with TOML's dotted keys flattened back: an unquoted ``wbc.com = 1``
    (or a ``[weights.bounds.wbc]`` table) reads as ``{"wbc": {"com": 1}}``."""
    from ._controller_space import PREFIXES

    out: dict[str, Any] = {}
    for key, v in _table(value, path).items():
        if key in PREFIXES and isinstance(v, Mapping):
            out.update({f"{key}.{k}": x for k, x in v.items()})
        else:
            out[key] = v
    return out


def _toml_key(key: str) -> str:
    """A bare TOML key, or a quoted one (``"wbc.com"``: unquoted, a dot nests tables)."""
    return key if _BARE_KEY.fullmatch(key) else json.dumps(key)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        items = (f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items())
        return "{ " + ", ".join(items) + " }"
    raise TypeError(f"cannot write {value!r} as TOML")


def scenario_to_toml(scenario: Scenario) -> str:
    """The scenario as a TOML file that `load_scenario` reads back to an equal scenario."""
    d = scenario.to_dict()
    lines = [f"{k} = {_toml_value(v)}" for k, v in d.items() if k not in _TABLES]
    for key in ("gait", "controller_settings", "weights", "objective"):
        lines += ["", f"[{key}]"] + [f"{k} = {_toml_value(v)}" for k, v in d[key].items()]
    random = d.get("random", {})
    scalars = {k: v for k, v in random.items() if not isinstance(v, Mapping)}
    if scalars:
        lines += ["", "[random]"] + [f"{k} = {_toml_value(v)}" for k, v in scalars.items()]
    for key, table in random.items():
        if isinstance(table, Mapping):
            lines += ["", f"[random.{key}]"] + [f"{k} = {_toml_value(v)}" for k, v in table.items()]
    for p in d["pushes"]:
        lines += ["", "[[pushes]]"] + [f"{k} = {_toml_value(v)}" for k, v in p.items()]
    return "\n".join(lines) + "\n"
