"""The paper's scenarios (section IV) as named presets.

Scenario 1 shows how fixed weights trade robustness for performance; as tuning presets
its three cases start from the weights the paper shows failing (β = γ = 0, and
β = 70, γ = 0 on the slippery floor) so a run shows the way out. Scenarios 2 and 3
tune (β, γ) with α = 1, and the six per-axis weights, from β = γ = 1000. ``s2-nominal-wbc``
tunes (β, γ) together with the whole-body MPC's weights and iterations (the paper's
future work).
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import tomllib
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import sim

from ._disturbance import DisturbanceSpec, PushDistribution, SensorNoiseSpec
from ._errors import TuneError
from ._scenario import ObjectiveSpec, Scenario, WeightSpace, scenario_from_dict

__all__ = [
    "G1_PAPER_SPEED_MPC",
    "PAPER_SPEED_MPC",
    "PRESETS",
    "TALOS_PAPER_SPEED_MPC",
    "SpeedSetup",
    "load_scenario",
    "paper_speed",
    "with_robot",
]

#: The paper's walk: step in place, walk at its v_des = 1.0 m/s from 2 s to 8 s, step in
#: place; the reference velocity ramps over 1 s at each end (the paper steps it; the ramp
#: is part of the gait, issue 14). The cadence comes from the robot's `paper_speed` setup.
PAPER_GAIT: dict[str, float] = {
    "velocity": 1.0,
    "t_start_walk": 2.0,
    "t_stop_walk": 8.0,
    "duration": 10.0,
    "velocity_ramp": 1.0,
}


@dataclasses.dataclass(frozen=True)
class SpeedSetup:
    """What walks one robot at the paper's 1.0 m/s (issue 14; docs/DESIGN.md, "Issue 14,
    fifth session"), as a scenario holds it.

    Attributes:
        robot: the `robots.load` name or robot TOML file walked (G1: crouched).
        cadence: `planner.Gait` fields over `PAPER_GAIT` (step timing, swing apex).
        controller_settings: the MPC's settings as a scenario's ``controller_settings``
            table (``weights``: overrides of the robot's default MPC weights).
    """

    robot: str
    cadence: Mapping[str, float]
    controller_settings: Mapping[str, Any]


#: The MPC of the 1.0 m/s walks: a 0.8 s horizon, five multiple-shooting iterations per
#: re-solve, the knots each shift appends held (``hold_tail``), the sole's contact wrench
#: cone (with its yaw-torque rows) and the joint limits as augmented Lagrangians, the
#: arms held as stiffly as the prediction assumes.
PAPER_SPEED_MPC: dict[str, Any] = {
    "horizon": 0.8,
    "iterations": 5,
    "multiple_shooting": True,
    "hold_tail": True,
    "contact_constraints": "augmented_lagrangian",
    "locked_kp": 500.0,
    "locked_kd": 10.0,
    "weights": {"joint_limits": 1e4, "torsion_friction": 0.5},
}
#: G1's: with the roll component of the centroidal angular momentum priced, and the soles
#: kept flatter. Without the first the prediction rolled the torso +-15 deg at every
#: step, whose angular momentum rate put the CoP about 3 cm outside the ZMP of the CoM
#: motion, on the 5 cm sole's outer edge; without the second a swing sole pitched 20 deg
#: and struck the ground toe first in MuJoCo (docs/DESIGN.md, "Issue 14, eighth
#: session"). Talos's 11 cm soles walk without them, and fell with the first (5.14 s).
#: The swing feet's vertical velocity is tracked 10 times harder than by default (weight
#: 10 + 90): the swing foot lagged its descent by 6 mm and struck the ground at about
#: 0.3 m/s, 12 ms early, with normal forces of 4-6 body weights; with β = 70, γ = 0 the
#: stance foot bounced off and the walk fell at 5.69 s. The whole foot velocity at 100
#: walked that too, but fell MuJoCo's β = 0 walk at 7.99 s (docs/DESIGN.md, "Issue 14,
#: ninth session").
#: Since the shift holds the knots it appends (``hold_tail``; docs/DESIGN.md, "Issue 14,
#: twelfth session") two iterations on a 0.6 s horizon walk G1 as five on 0.8 s did
#: (`s1-noise` 8 of 8 in PyBullet and in MuJoCo, β = 70 undisturbed, S1(c) as before);
#: on 0.5 s the β = 70, γ = 0 walk fell at 3.64 s.
G1_PAPER_SPEED_MPC: dict[str, Any] = {
    **PAPER_SPEED_MPC,
    "horizon": 0.6,
    "iterations": 2,
    "weights": {**PAPER_SPEED_MPC["weights"], "angular_momentum_x": 10.0, "foot_vertical": 100.0,
                "foot_vertical_velocity": 90.0},
}


#: Talos's: its arms held stiffer. With 500, 10 the per-joint cap kp <= kd² / m_jj left
#: its heavy shoulders at 80 and 228 N m/rad (G1's keep 500), and once the arms' PD no
#: longer buzzed (`wbc._mpc.locked_damping_filter`) `s1-noise` walked 3 of 8 (falls at
#: 4.10-6.40 s); 2000, 30 (shoulders at 720-2000) walked 5 of 8, its falls after the
#: stop (7.83-9.73 s), with a third lower cost (J 0.016-0.018 against 0.026-0.030);
#: 5000, 60 walked 4 of 8 (docs/DESIGN.md, "Issue 14, eleventh session"). With the held
#: tail 7 of 8 (the fall at 8.55 s, after the stop); two or three iterations fell it
#: undisturbed (3.73 s, 6.09 s), so Talos keeps five on 0.8 s ("twelfth session").
TALOS_PAPER_SPEED_MPC: dict[str, Any] = {**PAPER_SPEED_MPC, "locked_kp": 2000.0, "locked_kd": 30.0}


def _paper_speed() -> dict[str, SpeedSetup]:
    import robots

    return {
        "g1": SpeedSetup(
            robot=str((robots.EXAMPLES_DIR / "g1_crouched.toml").resolve()),
            cadence={"step_duration": 0.35, "double_support": 0.05, "dt": 0.05,
                     "lift_height": 0.03},
            controller_settings=G1_PAPER_SPEED_MPC,
        ),
        # Talos walks 1.0 m/s on the default cadence with a 9 cm apex, on a knife edge
        # (8 or 10 cm fall; docs/DESIGN.md).
        "talos": SpeedSetup(
            robot="talos", cadence={"lift_height": 0.09},
            controller_settings=TALOS_PAPER_SPEED_MPC,
        ),
    }


def paper_speed(robot: str) -> SpeedSetup | None:
    """The `SpeedSetup` of a built-in robot name (``g1``, ``talos``), None for others."""
    return _paper_speed().get(robot)


def with_robot(scenario: Scenario, robot: str) -> Scenario:
    """``scenario`` walked by ``robot`` (a `robots.resolve_name` canonical name or path).

    A scenario on a `paper_speed` setup (the presets) moves to the target robot's own
    setup where it has one (``g1`` is then G1 crouched; the cadence and the MPC settings
    follow); any other scenario, or a robot without a setup, only changes its robot.
    """
    import planner

    setups = _paper_speed()
    source = next((s for s in setups.values() if s.robot == scenario.robot), None)
    target = setups.get(robot)
    if source is None or target is None:
        return scenario.replace(robot=robot)
    defaults = planner.Gait()
    cadence = {k: getattr(defaults, k) for k in source.cadence}
    gait = dataclasses.replace(scenario.gait, **{**cadence, **target.cadence})
    changes: dict[str, Any] = {"robot": target.robot, "gait": gait}
    if scenario.controller_settings == _settings(source):
        changes["controller_settings"] = _settings(target)
    return scenario.replace(**changes)


def _settings(
    setup: SpeedSetup, without: tuple[str, ...] = (), floor: float | None = None
) -> Any:
    """The setup's `wbc.MPCSettings`, less the fields ``without`` (tuned ones); on a
    slippery ``floor`` (its μ) the prediction's friction pyramid and yaw-torque rows take
    the floor's μ (the planner still assumes its μ_max)."""
    from ._scenario import ControllerKind, mpc_settings_from_table

    table = copy.deepcopy(dict(setup.controller_settings))
    for name in without:
        table.pop(name, None)
    if floor is not None:
        table["weights"] = {**table.get("weights", {}), "friction": floor,
                            "torsion_friction": floor}
    return mpc_settings_from_table(ControllerKind.MPC, table)


_DURATION = 10.0  # [s]

#: Scenario 1 case (b): a lateral 60 N push from 4.9 s to 5.1 s.
S1_PUSH = (sim.Push(force=(0.0, 60.0, 0.0), start=4.9, duration=0.2),)
#: Scenario 2: forward 50 N + sideways 75 N at 3.1 s, sideways 65 N + backward 75 N at 6.1 s.
S2_PUSHES = (
    sim.Push(force=(50.0, 75.0, 0.0), start=3.1, duration=0.2),
    sim.Push(force=(-75.0, -65.0, 0.0), start=6.1, duration=0.2),
)


#: Scenario 2 as a distribution (issue 16): two pushes of 20-75 N in any horizontal
#: direction, each starting anywhere in 3-7 s, 0.2 s long, on a ground of friction
#: 0.1-0.8 (the planner assumes 0.4); K = 8 episodes per evaluation, CVaR of the worst 20 %.
#: On G1's paper-speed setup (1.0 m/s, its MPC) since issue 16's second part: at β = 70,
#: γ = 30 it walks 5 of 16 held-out draws there, the former 0.5 m/s walk on the default
#: MPC 1 of 16 (0.5 m/s on the paper-speed MPC: 6 of 16; docs/DESIGN.md).
S2_RANDOM = DisturbanceSpec(
    pushes=PushDistribution(
        count=(2, 2), force=(20.0, 75.0), direction=None, start=(3.0, 7.0), duration=(0.2, 0.2)
    ),
    friction=(0.1, 0.8),
)
S2_RANDOM_EPISODES = 8

#: The margin of scenario 1(a): Gaussian noise of 1e-5 (m, rad) on the measured pose and
#: 1e-4 (m/s, rad/s) on the measured velocities, far below any sensor's, is enough to
#: draw a different closed loop per episode: how often the 1.0 m/s walk stands up to
#: perturbations too small to matter, i.e. whether one walk's "no fall" is luck.
S1_NOISE = DisturbanceSpec(sensor_noise=SensorNoiseSpec(q=1e-5, v=1e-4))
S1_NOISE_EPISODES = 8
#: Seed of the held-out twin of s2-random: other draws of the same distribution.
HELDOUT_SEED = 1


def _two(start_beta: float = 1000.0, start_gamma: float = 1000.0) -> WeightSpace:
    return WeightSpace(
        tuned=("beta", "gamma"),
        start={"beta": start_beta, "gamma": start_gamma},
        fixed={"alpha": 1.0},
    )


def _six() -> WeightSpace:
    names = tuple(f"{w}_{a}" for w in ("alpha", "beta", "gamma") for a in ("x", "y"))
    return WeightSpace(tuned=names)


def _scenario(name: str, description: str, weights: WeightSpace, **kwargs) -> Scenario:
    """A preset on G1's `SpeedSetup`: the paper's walk at its 1.0 m/s."""
    g1 = _paper_speed()["g1"]
    floor = kwargs.get("friction")
    kwargs.setdefault("controller_settings", _settings(g1, floor=floor))
    return Scenario(
        name=name,
        description=description,
        robot=g1.robot,
        gait={**PAPER_GAIT, **g1.cadence},
        duration=_DURATION,
        weights=weights,
        **kwargs,
    )


def _joint() -> WeightSpace:
    """β, γ with the MPC's CoM, contact-wrench and torque weights (log scale, a decade
    each way of G1's `wbc.MPC_WEIGHTS`) and its iterations per re-solve (around the
    G1 paper-speed MPC's two), from the paper's start and the MPC's defaults."""
    return WeightSpace(
        tuned=("beta", "gamma", "wbc.com", "wbc.wrench", "wbc.torque", "mpc.iterations"),
        bounds={
            "wbc.com": (1e2, 1e4),
            "wbc.wrench": (0.1, 10.0),
            "wbc.torque": (1e-3, 1e-1),
            "mpc.iterations": (1, 4),
        },
        start={"beta": 1000.0, "gamma": 1000.0, "mpc.iterations": 2},
        fixed={"alpha": 1.0},
        log=("wbc.com", "wbc.wrench", "wbc.torque"),
    )


def _build() -> dict[str, Scenario]:
    presets = [
        _scenario(
            "s1-nominal",
            "paper scenario 1(a): no disturbance, start at beta = gamma = 0 (tracks well)",
            _two(0.0, 0.0),
        ),
        _scenario(
            "s1-push",
            "paper scenario 1(b): lateral 60 N push at 4.9 s for 0.2 s, start at "
            "beta = gamma = 0 (falls; the paper walks with beta = 70)",
            _two(0.0, 0.0),
            pushes=S1_PUSH,
        ),
        _scenario(
            "s1-noise",
            "scenario 1(a) under sensor noise of 1e-5 m, rad and 1e-4 m/s, rad/s (a "
            f"different closed loop per episode, {S1_NOISE_EPISODES} episodes): how often the "
            "1.0 m/s walk stays up (robustwalk evaluate --scenario s1-noise)",
            _two(0.0, 0.0),
            random=S1_NOISE,
            episodes=S1_NOISE_EPISODES,
        ),
        _scenario(
            "s1-slip",
            "paper scenario 1(c): friction 0.15 with the planner at 0.4, start at "
            "beta = 70, gamma = 0 (slips; the paper walks with gamma = 30)",
            _two(70.0, 0.0),
            friction=0.15,
        ),
    ]
    cases = [
        ("nominal", "no disturbance", {}),
        (
            "push",
            "pushes forward 50 N + sideways 75 N at 3.1 s, sideways 65 N + backward 75 N "
            "at 6.1 s (0.2 s each)",
            {"pushes": S2_PUSHES},
        ),
        ("slip", "friction 0.1 with the planner at 0.4", {"friction": 0.1}),
        (
            "push-slip",
            "the two pushes of s2-push on friction 0.15 (planner at 0.4)",
            {"pushes": S2_PUSHES, "friction": 0.15},
        ),
    ]
    for case, text, kwargs in cases:
        presets.append(
            _scenario(
                f"s2-{case}",
                f"paper scenario 2: tune beta, gamma (alpha = 1) from 1000, 1000; {text}",
                _two(),
                **kwargs,
            )
        )
    for case, text, kwargs in cases:
        presets.append(
            _scenario(
                f"s3-{case}",
                "paper scenario 3: tune the six per-axis weights (1 <= alpha <= 100, "
                f"0 <= beta, gamma <= 1000); {text}",
                _six(),
                **kwargs,
            )
        )
    presets.append(
        _scenario(
            "s2-nominal-wbc",
            "the paper's future work: tune beta, gamma (alpha = 1) jointly with the MPC's "
            "CoM, wrench and torque weights (log scale) and its iterations (1-4), from "
            "1000, 1000 and the MPC's defaults; no disturbance",
            _joint(),
            controller_settings=_settings(_paper_speed()["g1"], without=("iterations",)),
        )
    )
    for name, seed, text in (
        ("s2-random", 0, "tune on"),
        ("s2-random-heldout", HELDOUT_SEED, "held-out draws (seed 1) of"),
    ):
        presets.append(
            _scenario(
                name,
                f"scenario 2 as a distribution: {text} two pushes 20-75 N, "
                "any direction, start 3-7 s, 0.2 s; friction 0.1-0.8 (planner at 0.4); "
                f"{S2_RANDOM_EPISODES} episodes per evaluation, objective cvar:0.2",
                _two(),
                random=S2_RANDOM,
                episodes=S2_RANDOM_EPISODES,
                objective=ObjectiveSpec(aggregate="cvar:0.2"),
                seed=seed,
            )
        )
    return {s.name: s for s in presets}


class _Presets(Mapping[str, Scenario]):
    """The presets, built on first use: the whole-body names of ``s2-nominal-wbc`` are
    checked against `wbc`, whose import (about 1 s) ``import tune`` should not pay."""

    def __init__(self) -> None:
        self._presets: dict[str, Scenario] | None = None

    def _get(self) -> dict[str, Scenario]:
        if self._presets is None:
            self._presets = _build()
        return self._presets

    def __getitem__(self, name: str) -> Scenario:
        return self._get()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._get())

    def __len__(self) -> int:
        return len(self._get())

    def __repr__(self) -> str:
        return f"PRESETS({', '.join(self)})"


#: Every preset by name, in the order `robustwalk scenarios` lists them.
PRESETS: Mapping[str, Scenario] = _Presets()


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A preset by name (see `tune.PRESETS`) or a scenario TOML file.

    Raises:
        TuneError: unknown preset and no such file (the message lists the presets), a file
            that is not valid TOML, or a bad field.
    """
    key = str(name_or_path)
    if key in PRESETS:
        return PRESETS[key]
    path = Path(name_or_path)
    if not path.is_file():
        close = difflib.get_close_matches(key, list(PRESETS), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise TuneError(
            f"unknown scenario {key!r}{hint}: neither a preset nor a file; "
            f"presets: {', '.join(PRESETS)}"
        )
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise TuneError(f"{path}: not valid TOML: {e}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise TuneError(f"{path}: cannot read: {e}") from None
    robot = data.get("robot")
    if isinstance(robot, str) and robot.lower().endswith(".toml"):
        # A robot file is relative to the scenario file; stored absolute, so that workers
        # and a resumed run (in any directory) load the same robot.
        import robots

        try:
            data = {**data, "robot": robots.resolve_name(path.parent / robot)}
        except robots.RobotError as e:
            raise TuneError(f"{path}: robot: {e}") from None
    return scenario_from_dict(data, source=str(path))
