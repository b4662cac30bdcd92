"""Disturbances as distributions: pushes, ground friction, model errors, sensor noise.

A scenario's ``[random]`` table describes what each episode draws (`DisturbanceSpec`);
one draw is a `Disturbance`. The draw depends on its seed only, and the k-th episode of
every evaluation of a run uses the seed `episode_seed`(run seed, k): common random
numbers, so two weight vectors of one run meet the very same K disturbances and their
difference is not noise.

TOML layout (every key optional)::

    episodes = 8                       # K episodes per evaluation (top level)

    [random]
    friction = [0.1, 0.8]              # uniform ground friction, replaces `friction`

    [random.pushes]                    # added to the fixed [[pushes]]
    count = 2                          # or [low, high]: uniform integer, both included
    force = [20.0, 75.0]               # [N] magnitude, uniform
    direction = "any"                  # or [low, high] [deg] in the ground plane, 0 = +x
    start = [3.0, 7.0]                 # [s] uniform start time
    duration = 0.2                     # [s], or [low, high]
    link = "torso_link"                # optional, default: the robot's torso

    [random.model]                     # errors the planner and the MPC do not know
    torso_mass = 0.2                   # ± fraction of the torso link's mass, uniform
    torso_com = 0.02                   # ± [m] per axis (or [x, y, z]), uniform

    [random.sensor_noise]              # Gaussian noise on the state the controller reads
    q = 0.001                          # [m, rad] standard deviation (base position, joints)
    v = 0.01                           # [m/s, rad/s] standard deviation
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ._errors import TuneError
from ._fields import _check_keys, _FieldError, push_to_dict

__all__ = [
    "Disturbance",
    "DisturbanceSpec",
    "ModelErrorSpec",
    "PushDistribution",
    "SensorNoiseSpec",
    "episode_seed",
]

#: A tag mixed into the episode seeds, so they never coincide with evaluation seeds.
_CRN_TAG = 0x0C12


def episode_seed(run_seed: int, k: int) -> int:
    """The seed of episode ``k`` of every evaluation of a run with seed ``run_seed``."""
    return int(np.random.SeedSequence([_CRN_TAG, int(run_seed), int(k)]).generate_state(1)[0])


def _err(path: str, message: str) -> TuneError:
    return _FieldError(path, message)


def _num(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise _err(path, f"expected a finite number, got {value!r}")
    return float(value)


def _range(value: Any, path: str, *, low: float | None = 0.0, positive: bool = False):
    """A (low, high) pair from a number (a fixed value) or a [low, high] list."""
    if isinstance(value, str) or isinstance(value, Mapping):
        raise _err(path, f"expected a number or [low, high], got {value!r}")
    if isinstance(value, Sequence):
        if len(value) != 2:
            raise _err(path, f"expected [low, high], got {list(value)!r}")
        lo, hi = _num(value[0], f"{path}[0]"), _num(value[1], f"{path}[1]")
    else:
        lo = hi = _num(value, path)
    if hi < lo:
        raise _err(path, f"high must be >= low, got [{lo:g}, {hi:g}]")
    if low is not None and lo < low:
        raise _err(path, f"must be >= {low:g}, got {lo:g}")
    if positive and not lo > 0:
        raise _err(path, f"must be > 0, got {lo:g}")
    return (lo, hi)


def _pair_out(r: tuple[float, float]) -> float | list[float]:
    return r[0] if r[0] == r[1] else [r[0], r[1]]


@dataclasses.dataclass(frozen=True, kw_only=True)
class PushDistribution:
    """Random pushes: how many, how strong, which way, when, how long.

    Attributes:
        count: (low, high) number of pushes, uniform integer, both included.
        force: (low, high) magnitude, uniform. [N]
        direction: (low, high) heading in the ground plane, uniform, 0 = +x, 90 = +y;
            None = any heading. [deg]
        start: (low, high) start time of each push, uniform. [s]
        duration: (low, high) duration of each push, uniform. [s]
        link: the link pushed; None = the robot's torso.
    """

    count: tuple[int, int] = (1, 1)
    force: tuple[float, float]  # [N]
    direction: tuple[float, float] | None = None  # [deg]
    start: tuple[float, float]  # [s]
    duration: tuple[float, float] = (0.2, 0.2)  # [s]
    link: str | None = None

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], path: str = "random.pushes") -> PushDistribution:
        if not isinstance(d, Mapping):
            raise _err(path, f"expected a table, got {d!r}")
        _check_keys(d, ("count", "force", "direction", "start", "duration", "link"), path)
        for key in ("force", "start"):
            if key not in d:
                raise _err(f"{path}.{key}", "missing")
        count = _range(d.get("count", 1), f"{path}.count")
        if any(c != int(c) for c in count):
            raise _err(f"{path}.count", f"expected integers, got {_pair_out(count)!r}")
        direction = d.get("direction", "any")
        if direction == "any":
            direction_r = None
        elif isinstance(direction, str):
            raise _err(
                f"{path}.direction", f"expected 'any' or [low, high] degrees, got {direction!r}"
            )
        else:
            direction_r = _range(direction, f"{path}.direction", low=None)
        link = d.get("link")
        if link is not None and not isinstance(link, str):
            raise _FieldError(f"{path}.link", f"expected a string, got {link!r}")
        return cls(
            count=(int(count[0]), int(count[1])),
            force=_range(d["force"], f"{path}.force"),
            direction=direction_r,
            start=_range(d["start"], f"{path}.start"),
            duration=_range(d.get("duration", 0.2), f"{path}.duration", positive=True),
            link=link,
        )

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "count": _pair_out(self.count),
            "force": _pair_out(self.force),
            "direction": "any" if self.direction is None else list(self.direction),
            "start": _pair_out(self.start),
            "duration": _pair_out(self.duration),
        }
        if self.link is not None:
            d["link"] = self.link
        return d


@dataclasses.dataclass(frozen=True, kw_only=True)
class ModelErrorSpec:
    """Errors of the simulated robot that the planner and the MPC do not know.

    Attributes:
        torso_mass: the torso link's mass is scaled by a uniform factor in
            [1 − torso_mass, 1 + torso_mass] (its inertia with it).
        torso_com: the torso link's CoM moves by a uniform offset in ± torso_com per
            axis, in the link frame, shape (3,). [m]
    """

    torso_mass: float = 0.0
    torso_com: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m]

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], path: str = "random.model") -> ModelErrorSpec:
        if not isinstance(d, Mapping):
            raise _err(path, f"expected a table, got {d!r}")
        _check_keys(d, ("torso_mass", "torso_com"), path)
        mass = _num(d.get("torso_mass", 0.0), f"{path}.torso_mass")
        if not 0.0 <= mass < 1.0:
            raise _err(f"{path}.torso_mass", f"must be in [0, 1) (a fraction), got {mass:g}")
        com = d.get("torso_com", 0.0)
        if isinstance(com, Sequence) and not isinstance(com, str):
            if len(com) != 3:
                raise _err(f"{path}.torso_com", f"expected a number or [x, y, z], got {com!r}")
            offs = tuple(_num(c, f"{path}.torso_com[{i}]") for i, c in enumerate(com))
        else:
            offs = (_num(com, f"{path}.torso_com"),) * 3
        if any(o < 0 for o in offs):
            raise _err(f"{path}.torso_com", f"half-ranges are >= 0, got {list(offs)!r}")
        return cls(torso_mass=mass, torso_com=offs)  # type: ignore[arg-type]

    @property
    def active(self) -> bool:
        return self.torso_mass > 0 or any(self.torso_com)

    def to_dict(self) -> dict[str, Any]:
        return {"torso_mass": self.torso_mass, "torso_com": list(self.torso_com)}


@dataclasses.dataclass(frozen=True, kw_only=True)
class SensorNoiseSpec:
    """Gaussian noise on the measured state the controller reads (not on the simulation).

    Attributes:
        q: standard deviation on the base position and the joint angles. [m, rad]
        v: standard deviation on every velocity. [m/s, rad/s]
    """

    q: float = 0.0
    v: float = 0.0

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], path: str = "random.sensor_noise") -> SensorNoiseSpec:
        if not isinstance(d, Mapping):
            raise _err(path, f"expected a table, got {d!r}")
        _check_keys(d, ("q", "v"), path)
        out = {}
        for k in ("q", "v"):
            x = _num(d.get(k, 0.0), f"{path}.{k}")
            if x < 0:
                raise _err(f"{path}.{k}", f"must be >= 0, got {x:g}")
            out[k] = x
        return cls(**out)

    @property
    def active(self) -> bool:
        return self.q > 0 or self.v > 0

    def to_dict(self) -> dict[str, Any]:
        return {"q": self.q, "v": self.v}


@dataclasses.dataclass(frozen=True, kw_only=True)
class Disturbance:
    """One draw of a `DisturbanceSpec`: what one episode meets.

    Attributes:
        seed: the seed it was drawn from (also the episode's simulator seed).
        pushes: the random pushes (`sim.Push`), in start order.
        friction: ground friction, or None to keep the scenario's fixed one.
        torso_mass_scale: factor on the torso link's mass (1 = none).
        torso_com_offset: offset of the torso link's CoM in its frame, (3,). [m]
        noise_q, noise_v: sensor noise standard deviations. [m, rad], [m/s, rad/s]
    """

    seed: int
    pushes: tuple[Any, ...] = ()
    friction: float | None = None
    torso_mass_scale: float = 1.0
    torso_com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m]
    noise_q: float = 0.0
    noise_v: float = 0.0

    @property
    def model_error(self) -> bool:
        return self.torso_mass_scale != 1.0 or any(self.torso_com_offset)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"seed": self.seed, "pushes": [push_to_dict(p) for p in self.pushes]}
        if self.friction is not None:
            d["friction"] = self.friction
        if self.model_error:
            d["torso_mass_scale"] = self.torso_mass_scale
            d["torso_com_offset"] = list(self.torso_com_offset)
        if self.noise_q or self.noise_v:
            d["noise"] = {"q": self.noise_q, "v": self.noise_v}
        return d


@dataclasses.dataclass(frozen=True, kw_only=True)
class DisturbanceSpec:
    """The ``[random]`` table of a scenario: what each episode draws.

    Attributes:
        pushes: random pushes (added to the scenario's fixed ones), or None.
        friction: (low, high) uniform ground friction replacing the fixed one, or None.
        model: torso mass / CoM errors, or None.
        sensor_noise: noise on the measured state, or None.
    """

    pushes: PushDistribution | None = None
    friction: tuple[float, float] | None = None
    model: ModelErrorSpec | None = None
    sensor_noise: SensorNoiseSpec | None = None

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], path: str = "random") -> DisturbanceSpec:
        if not isinstance(d, Mapping):
            raise _err(path, f"expected a table, got {d!r}")
        _check_keys(d, ("pushes", "friction", "model", "sensor_noise"), path)
        return cls(
            pushes=PushDistribution.from_dict(d["pushes"], f"{path}.pushes")
            if "pushes" in d
            else None,
            friction=_range(d["friction"], f"{path}.friction", positive=True)
            if "friction" in d
            else None,
            model=ModelErrorSpec.from_dict(d["model"], f"{path}.model") if "model" in d else None,
            sensor_noise=SensorNoiseSpec.from_dict(d["sensor_noise"], f"{path}.sensor_noise")
            if "sensor_noise" in d
            else None,
        )

    def check(self, duration: float) -> None:
        """Raise if a push window does not fit an episode of ``duration`` seconds."""
        if self.pushes is not None and self.pushes.start[1] >= duration:
            raise _err(
                "random.pushes.start",
                f"{self.pushes.start[1]:g} s is not within the episode (duration {duration:g} s)",
            )

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {}
        if self.pushes is not None:
            d["pushes"] = self.pushes.to_dict()
        if self.friction is not None:
            d["friction"] = _pair_out(self.friction)
        if self.model is not None:
            d["model"] = self.model.to_dict()
        if self.sensor_noise is not None:
            d["sensor_noise"] = self.sensor_noise.to_dict()
        return d

    def draw(self, seed: int) -> Disturbance:
        """The disturbance of the episode with seed ``seed`` (the same seed, the same draw).

        Every part is drawn from its own stream of the seed, so switching one part on or
        off does not change what the others draw.
        """
        import sim

        streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4)]
        pushes: list[sim.Push] = []
        if self.pushes is not None:
            p, rng = self.pushes, streams[0]
            n = int(rng.integers(p.count[0], p.count[1] + 1))
            for _ in range(n):
                magnitude = rng.uniform(*p.force)
                heading = (
                    rng.uniform(0.0, 2 * math.pi)
                    if p.direction is None
                    else math.radians(rng.uniform(*p.direction))
                )
                start = rng.uniform(*p.start)
                duration = rng.uniform(*p.duration)
                pushes.append(
                    sim.Push(
                        force=(magnitude * math.cos(heading), magnitude * math.sin(heading), 0.0),
                        start=start,
                        duration=duration,
                        link=p.link,
                    )
                )
            pushes.sort(key=lambda x: x.start)
        friction = None
        if self.friction is not None:
            friction = float(streams[1].uniform(*self.friction))
        scale, offset = 1.0, (0.0, 0.0, 0.0)
        if self.model is not None and self.model.active:
            rng = streams[2]
            scale = float(1.0 + rng.uniform(-1.0, 1.0) * self.model.torso_mass)
            offset = tuple(float(rng.uniform(-1.0, 1.0) * h) for h in self.model.torso_com)
        nq = nv = 0.0
        if self.sensor_noise is not None:
            nq, nv = self.sensor_noise.q, self.sensor_noise.v
        return Disturbance(
            seed=int(seed),
            pushes=tuple(pushes),
            friction=friction,
            torso_mass_scale=scale,
            torso_com_offset=offset,  # type: ignore[arg-type]
            noise_q=nq,
            noise_v=nv,
        )
