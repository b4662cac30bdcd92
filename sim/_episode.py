"""The episode runner: close the loop between a simulator and a controller, and log it."""

from __future__ import annotations

import dataclasses
import enum
import json
import logging
import math
import time as _time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
import pinocchio as pin

from robots import GRAVITY, Side

from ._backend import Backend
from ._errors import SimError
from ._types import Push

_log = logging.getLogger(__name__)

#: Feet order of every per-foot array of an `Episode`.
FEET: tuple[Side, Side] = (Side.LEFT, Side.RIGHT)

#: Default fall threshold: the base falls this fraction of the standing CoM height.
FALL_DROP_FRACTION = 0.4
#: Any |v| entry above this means the simulation blew up. [m/s, rad/s]
BLOW_UP_SPEED = 100.0
#: A foot is in stance when its normal force exceeds this fraction of the weight.
STANCE_FRACTION = 0.02


@runtime_checkable
class Controller(Protocol):
    """What `run_episode` drives: measured state and time in, joint torques out.

    ``q`` (nq,) and ``v`` (nv,) are in Pinocchio's convention (see `Backend`), ``t`` in
    seconds since the episode start; ``__call__`` returns torques (nu,) [N m]. A
    controller may also define ``set_dt(dt)``: the runner calls it once, before
    ``reset``, with the simulator time step [s] (the rate ``__call__`` runs at).
    """

    def reset(self, t: float, q: np.ndarray, v: np.ndarray) -> None: ...

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray: ...


class FallReason(enum.Enum):
    """Why an episode counted as a fall."""

    NONE = "none"
    BASE_HEIGHT = "base_height"  # root frame below the fall height
    NON_FOOT_CONTACT = "non_foot_contact"  # a link other than the feet touched the ground
    BLOW_UP = "blow_up"  # NaN/inf state, huge velocity, simulator instability
    BAD_TORQUE = "bad_torque"  # the controller returned NaN/inf torques


_ARRAYS = ("t", "q", "v", "tau", "com", "com_vel", "base_height", "foot_normal",
           "foot_tangential", "foot_cop", "foot_contact", "foot_position", "zmp", "rcof",
           "foot_slip")


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class Episode:
    """The log of one closed-loop run (``n`` logged samples; feet in `FEET` order).

    Attributes:
        t: sample times, (n,). [s]
        q, v: measured state (Pinocchio convention), (n, nq), (n, nv).
        tau: torques sent after the sample (clipped by the simulator), (n, nu); NaN on the
            last sample. [N m]
        com, com_vel: CoM position and velocity (Pinocchio on the measured state),
            world, (n, 3). [m, m/s]
        base_height: root frame height, (n,). [m]
        foot_normal: ground normal force per foot, (n, 2). [N]
        foot_tangential: ground tangential force per foot, world (fx, fy), (n, 2, 2). [N]
        foot_cop: centre of pressure per foot, world, (n, 2, 3); NaN without contact. [m]
        foot_contact: foot in stance (normal force above `STANCE_FRACTION` of the weight),
            (n, 2).
        foot_position: sole frame origin per foot, world, (n, 2, 3). [m]
        zmp: measured ZMP = normal-force-weighted mean of the stance CoPs, world (x, y),
            (n, 2); NaN without stance. [m]
        rcof: required coefficient of friction ‖Σ f_t‖ / Σ f_n over the stance feet, (n,);
            NaN without stance.
        foot_slip: cumulative horizontal distance each sole moved while in stance on two
            consecutive steps, (n, 2). [m]
        fell, fall_time, fall_reason: the fall, if any (time in s, NaN if none).
        backend, robot, dt, friction, seed, pushes, duration_requested, fall_height,
        wall_s, steps: the episode's settings and cost (steps = simulator steps taken).
        sim_wall_s: the part of ``wall_s`` spent inside ``Backend.step`` (the simulator
            alone, pushes included); NaN in logs written before it was recorded. [s]
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    com: np.ndarray
    com_vel: np.ndarray
    base_height: np.ndarray
    foot_normal: np.ndarray
    foot_tangential: np.ndarray
    foot_cop: np.ndarray
    foot_contact: np.ndarray
    foot_position: np.ndarray
    zmp: np.ndarray
    rcof: np.ndarray
    foot_slip: np.ndarray
    fell: bool
    fall_time: float  # [s], NaN if no fall
    fall_reason: FallReason
    backend: str
    robot: str
    dt: float  # [s]
    friction: float
    seed: int
    pushes: tuple[Push, ...]
    duration_requested: float  # [s]
    fall_height: float  # [m]
    wall_s: float  # [s]
    steps: int
    sim_wall_s: float = math.nan  # [s]

    @property
    def duration(self) -> float:
        """Simulated time. [s]"""
        return self.steps * self.dt

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall second (> 1: faster than real time); NaN if none ran."""
        return self.duration / self.wall_s if self.wall_s > 0 and self.steps else math.nan

    @property
    def wall_per_sim_s(self) -> float:
        """Wall seconds per simulated second, the inverse of `realtime_factor`. [s/s]"""
        return self.wall_s / self.duration if self.steps else math.nan

    def summary(self) -> dict:
        """The episode in a few JSON-able numbers."""
        sim = self.duration
        rcof = self.rcof[np.isfinite(self.rcof)]
        return {
            "backend": self.backend,
            "robot": self.robot,
            "fell": bool(self.fell),
            "fall_time": None if not self.fell else float(self.fall_time),
            "fall_reason": self.fall_reason.value,
            "duration": float(sim),
            "duration_requested": float(self.duration_requested),
            "steps": int(self.steps),
            "dt": float(self.dt),
            "friction": float(self.friction),
            "seed": int(self.seed),
            "pushes": [p.to_json() for p in self.pushes],
            "final_com_height": float(self.com[-1, 2]) if len(self.t) else None,
            "min_base_height": float(self.base_height.min()) if len(self.t) else None,
            "max_rcof": float(rcof.max()) if rcof.size else None,
            "max_foot_slip": float(self.foot_slip[-1].max()) if len(self.t) else 0.0,
            "wall_s": float(self.wall_s),
            "sim_wall_s": float(self.sim_wall_s) if math.isfinite(self.sim_wall_s) else None,
            "realtime_factor": float(sim / self.wall_s) if sim > 0 and self.wall_s > 0 else None,
            "wall_per_sim_s": float(self.wall_s / sim) if sim > 0 else None,
            # Deprecated: the same as wall_per_sim_s (the inverse of a real-time factor),
            # kept for readers of older summaries.
            "rtf": float(self.wall_s / sim) if sim > 0 else None,
        }

    def save(self, path: str | Path) -> Path:
        """Write the log as ``.npz`` (arrays plus the metadata as JSON); returns the path."""
        path = Path(path)
        meta = self.summary()
        meta["fall_height"] = self.fall_height
        meta["fall_time"] = float(self.fall_time)
        np.savez(path, meta=np.array(json.dumps(meta)),
                 **{name: getattr(self, name) for name in _ARRAYS})
        return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")

    @classmethod
    def load(cls, path: str | Path) -> Episode:
        """Read an episode written by `save`."""
        path = Path(path)
        if not path.is_file():
            raise SimError(f"episode log not found: {path}")
        with np.load(path, allow_pickle=False) as z:
            try:
                meta = json.loads(str(z["meta"]))
                arrays = {name: z[name] for name in _ARRAYS}
            except KeyError as e:
                raise SimError(f"{path} is not an episode log: missing {e}") from None
        return cls(
            **arrays,
            fell=meta["fell"], fall_time=meta["fall_time"],
            fall_reason=FallReason(meta["fall_reason"]), backend=meta["backend"],
            robot=meta["robot"], dt=meta["dt"], friction=meta["friction"], seed=meta["seed"],
            pushes=tuple(Push(force=tuple(p["force"]), start=p["start"],
                              duration=p["duration"], link=p["link"]) for p in meta["pushes"]),
            duration_requested=meta["duration_requested"], fall_height=meta["fall_height"],
            wall_s=meta["wall_s"], steps=meta["steps"],
            sim_wall_s=math.nan if meta.get("sim_wall_s") is None else meta["sim_wall_s"],
        )


def default_fall_height(robot) -> float:
    """Root-frame height below which the robot has fallen: standing height − 40 % CoM height. [m]"""
    return float(robot.q_standing[2] - FALL_DROP_FRACTION * robot.com_height)


def run_episode(
    backend: Backend,
    controller: Controller,
    *,
    duration: float,
    pushes: Iterable[Push] = (),
    friction: float = 1.0,
    seed: int = 0,
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    fall_height: float | None = None,
    stop_on_fall: bool = True,
    log_every: int = 1,
    progress: Callable[[float, float], None] | None = None,
) -> Episode:
    """Run ``controller`` on ``backend`` for ``duration`` seconds at the simulator rate.

    Every step: read the state (Pinocchio convention) and the foot wrenches, check for a
    fall, log (every ``log_every`` steps), ask the controller for torques at the current
    time, step the simulator (pushes act inside the step).

    A fall is: the root frame below ``fall_height``, any non-foot link touching the
    ground, a non-finite or huge (> `BLOW_UP_SPEED`) state or a simulator instability,
    or non-finite torques from the controller. The episode stops at the first fall
    (unless ``stop_on_fall`` is False) and records its time and reason. A controller
    that raises propagates its exception.

    Args:
        backend: the simulator; its robot is the episode's robot.
        controller: a `Controller`.
        duration: simulated time. [s]
        pushes: scheduled pushes (times from the episode start).
        friction: ground friction coefficient for this episode.
        seed: recorded in the log; reserved for randomized options (no randomness yet).
        q0, v0: initial state; ``robot.q_standing`` and zero by default.
        fall_height: root height that counts as fallen [m]; `default_fall_height` if None.
        stop_on_fall: end the episode at the first fall.
        log_every: log one sample every this many steps (the final sample always).
        progress: called as ``progress(t, duration)`` about a hundred times.

    Raises:
        SimError: bad duration, log_every, state shapes or pushes.
    """
    robot = backend.robot
    if not (isinstance(duration, int | float) and math.isfinite(duration) and duration >= 0):
        raise SimError(f"duration must be a finite number >= 0 s, got {duration!r}")
    if not (isinstance(log_every, int) and log_every >= 1):
        raise SimError(f"log_every must be a positive integer, got {log_every!r}")
    model = robot.model
    data = model.createData()
    dt = backend.dt
    n_steps = round(duration / dt)
    fall_height = default_fall_height(robot) if fall_height is None else float(fall_height)
    pushes = tuple(pushes)

    backend.set_friction(friction)
    backend.set_pushes(pushes)
    q0 = robot.q_standing if q0 is None else q0
    backend.reset(q0, v0)
    set_dt = getattr(controller, "set_dt", None)
    if callable(set_dt):
        set_dt(dt)
    q, v = backend.state()
    controller.reset(0.0, q, v)

    n_log = n_steps // log_every + 2
    nq, nv, nu = robot.nq, robot.nv, robot.nu
    buf = {
        "t": np.full(n_log, np.nan), "q": np.full((n_log, nq), np.nan),
        "v": np.full((n_log, nv), np.nan), "tau": np.full((n_log, nu), np.nan),
        "com": np.full((n_log, 3), np.nan), "com_vel": np.full((n_log, 3), np.nan),
        "base_height": np.full(n_log, np.nan), "foot_normal": np.zeros((n_log, 2)),
        "foot_tangential": np.zeros((n_log, 2, 2)), "foot_cop": np.full((n_log, 2, 3), np.nan),
        "foot_contact": np.zeros((n_log, 2), dtype=bool),
        "foot_position": np.full((n_log, 2, 3), np.nan), "zmp": np.full((n_log, 2), np.nan),
        "rcof": np.full(n_log, np.nan), "foot_slip": np.zeros((n_log, 2)),
    }
    sole_ids = [robot.foot(side).frame_id for side in FEET]
    stance_force = STANCE_FRACTION * robot.mass * GRAVITY
    slip = np.zeros(2)
    prev_pos = np.full((2, 3), np.nan)
    prev_contact = [False, False]
    feet_pos = np.empty((2, 3))
    fell, fall_time, reason = False, math.nan, FallReason.NONE
    i_log = 0
    progress_every = max(1, n_steps // 100)
    clock = _time.perf_counter
    sim_wall = 0.0
    wall0 = clock()
    k = 0
    # Once per simulator step: scalar arithmetic for the two feet (NumPy's per-call
    # overhead on 2-vectors would cost more than the simulator's own step).
    while True:
        t = k * dt
        # A sum overflows only for states that are blown up anyway.
        finite = math.isfinite(q.sum()) and math.isfinite(v.sum())
        if not finite or max(v.max(), -v.min()) > BLOW_UP_SPEED or backend.unstable():
            fell, fall_time, reason = True, t, FallReason.BLOW_UP
        wrenches = backend.contact_wrenches()
        w_feet = (wrenches[FEET[0]], wrenches[FEET[1]])
        if finite:
            pin.centerOfMass(model, data, q, v)
            for j, fid in enumerate(sole_ids):
                feet_pos[j] = pin.updateFramePlacement(model, data, fid).translation
        else:
            feet_pos[:] = np.nan
        fn = (w_feet[0].normal_force, w_feet[1].normal_force)
        contact = [fn[0] > stance_force, fn[1] > stance_force]
        for j in (0, 1):
            if contact[j] and prev_contact[j]:
                dx = float(feet_pos[j, 0] - prev_pos[j, 0])
                dy = float(feet_pos[j, 1] - prev_pos[j, 1])
                slip[j] += math.sqrt(dx * dx + dy * dy)
        prev_pos[:] = feet_pos
        prev_contact = contact
        if not fell:
            if q[2] < fall_height:
                fell, fall_time, reason = True, t, FallReason.BASE_HEIGHT
            elif backend.non_foot_contact():
                fell, fall_time, reason = True, t, FallReason.NON_FOOT_CONTACT
        last = k >= n_steps or (fell and stop_on_fall)
        tau = None
        if not last:
            tau = np.asarray(controller(t, q, v), dtype=float)
            if tau.shape == (nu,) and not math.isfinite(tau.sum()):
                if not fell:
                    fell, fall_time, reason = True, t, FallReason.BAD_TORQUE
                last = stop_on_fall
                tau = None if last else np.nan_to_num(tau)
        if k % log_every == 0 or last:
            buf["t"][i_log] = t
            buf["q"][i_log] = q
            buf["v"][i_log] = v
            if tau is not None:
                buf["tau"][i_log] = tau
            if finite:
                buf["com"][i_log] = data.com[0]
                buf["com_vel"][i_log] = data.vcom[0]
            buf["base_height"][i_log] = q[2]
            buf["foot_position"][i_log] = feet_pos
            buf["foot_slip"][i_log] = slip
            buf["foot_contact"][i_log] = contact
            fx = fy = fn_sum = zx = zy = 0.0
            for j in (0, 1):
                w = w_feet[j]
                buf["foot_normal"][i_log, j] = w.normal_force
                buf["foot_tangential"][i_log, j] = w.tangential_force
                buf["foot_cop"][i_log, j] = w.cop
                if contact[j]:
                    f = w.normal_force
                    fx += w.tangential_force[0]
                    fy += w.tangential_force[1]
                    fn_sum += f
                    zx += f * w.cop[0]
                    zy += f * w.cop[1]
            if fn_sum > 0:
                buf["zmp"][i_log] = (zx / fn_sum, zy / fn_sum)
                buf["rcof"][i_log] = math.sqrt(fx * fx + fy * fy) / fn_sum
            i_log += 1
        if last:
            break
        t_step = clock()
        backend.step(tau)
        sim_wall += clock() - t_step
        k += 1
        q, v = backend.state()
        if progress is not None and k % progress_every == 0:
            progress(k * dt, duration)
    wall = clock() - wall0
    if fell:
        _log.info("%s: fell at %.3f s (%s)", backend.kind.value, fall_time, reason.value)
    return Episode(
        **{name: arr[:i_log] for name, arr in buf.items()},
        fell=fell, fall_time=fall_time, fall_reason=reason, backend=backend.kind.value,
        robot=robot.name, dt=dt, friction=float(friction), seed=int(seed), pushes=pushes,
        duration_requested=float(duration), fall_height=fall_height, wall_s=wall, steps=k,
        sim_wall_s=sim_wall,
    )
