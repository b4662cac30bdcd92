"""The paper's speed: G1 walks the scenario-1 profile at v_des = 1.0 m/s with the
unweighted plan (alpha = 1, beta = gamma = 0) in PyBullet and MuJoCo, Talos in PyBullet
(issue 14's acceptance 1), G1 under sensor noise in both simulators, and on the paper's
slippery floor.

What it takes, each measured to be needed (docs/DESIGN.md, "Issue 14, fifth session"):
the crouched G1 (knees at 1.2 rad: 0.4 m steps within the legs' reach), two
multiple-shooting iterations on a 0.6 s horizon whose appended knots are held (five on
0.8 s before the held tail: "Issue 14, twelfth session"), the contact wrench cone with its
yaw-torque rows as augmented Lagrangians, the joint limits, arm joints held as stiffly
as the rigid arms the prediction assumes (the default PD left G1's shoulders at about
6 N m/rad; at 500, 10 the PD is computed implicitly, or it diverges at the 1 ms steps:
"Issue 14, eleventh session"), the 0.35 + 0.05 s cadence with a 3 cm swing apex and a 1 s ramp, knot
times that mean the same instant in every re-solve ("Issue 14, seventh session"), and a
price on the roll component of the centroidal angular momentum, without which the
prediction rolls the torso at every step and puts the CoP on the sole's outer edge
("Issue 14, eighth session").
"""

from pathlib import Path

import pytest

import wbc

CROUCHED_G1 = Path(__file__).resolve().parents[1] / "robots" / "examples" / "g1_crouched.toml"

#: The controller of the 1.0 m/s walk (also the README's command).
FAST_WALK = wbc.MPCSettings(
    horizon=0.6,
    iterations=2,
    multiple_shooting=True,
    hold_tail=True,
    contact_constraints="augmented_lagrangian",
    weight_overrides={
        "joint_limits": 1e4,
        "torsion_friction": 0.5,
        "angular_momentum_x": 10.0,
        "foot_vertical": 100.0,
        "foot_vertical_velocity": 90.0,
    },
    locked_kp=500.0,
    locked_kd=10.0,
)


#: Talos's (tune.TALOS_PAPER_SPEED_MPC): five iterations on 0.8 s (two or three fell it),
#: without the roll weight of the angular momentum (it fell at 5.14 s with it), with the
#: default foot weights and its heavier arms held stiffer (at 500, 10 its shoulders got
#: 80-228 N m/rad).
TALOS_WALK = wbc.MPCSettings(
    horizon=0.8,
    iterations=5,
    multiple_shooting=True,
    hold_tail=True,
    contact_constraints="augmented_lagrangian",
    weight_overrides={"joint_limits": 1e4, "torsion_friction": 0.5},
    locked_kp=2000.0,
    locked_kd=30.0,
)


#: (robot, simulator, gait options, MPC): G1 crouched on the 0.35 + 0.05 s cadence with a
#: 3 cm apex; Talos on the default cadence with a 9 cm apex (the README's command). Talos's
#: walk is the one closest to its edge: after the two G1 walks in the same process it fell
#: at 5.03 s; in a fresh process it walks (0.997 m/s), and its margin is measured with
#: noise (docs/DESIGN.md, "Issue 14, tenth session"). G1's walk in MuJoCo fell at 7.17 s
#: in CI's fresh clone and in every local process with the BLAS threads unset: not a
#: fall but MuJoCo's instability flag, raised by the arms, whose explicit PD at
#: 500, 10 diverged at the 1 ms steps and buzzed against the torque limits; with the
#: PD computed implicitly where it must be (`wbc._mpc.locked_damping_filter`) it walks in
#: both (docs/DESIGN.md, "Issue 14, eleventh session").
GAIT = dict(step_duration=0.35, double_support=0.05, dt=0.05, lift_height=0.03)
CASES = {
    "g1-pybullet": (CROUCHED_G1, "pybullet", GAIT, FAST_WALK),
    "g1-mujoco": (CROUCHED_G1, "mujoco", GAIT, FAST_WALK),
    "talos-pybullet": ("talos", "pybullet", {"lift_height": 0.09}, TALOS_WALK),
}


#: One walk of a case, in a fresh Python process: the 1.0 m/s walks sit on a knife edge
#: where the process's memory layout (what ran before in it) can decide (docs/DESIGN.md,
#: "Reproducibility"). Their margin is measured with noise too (the next test and
#: `robustwalk evaluate --scenario s1-noise`: G1 8 of 8 in PyBullet and in MuJoCo).
_ONE_WALK = """
import json, sys
sys.path.insert(0, {tests!r})
import numpy as np
import planner, robots, sim, wbc
import test_mpc_fast_walk as T
name, backend, cadence, settings = T.CASES[{case!r}]
robot = robots.load(name)
gait = planner.Gait(velocity=1.0, duration=10.0, t_start_walk=2.0, t_stop_walk=8.0,
                    velocity_ramp=1.0, **cadence)
plan = planner.plan(robot, gait, planner.Weights.uniform(alpha=1.0, beta=0.0, gamma=0.0))
mpc = wbc.MPC(robot, plan, settings)
with sim.make_backend(backend, robot) as simulator:
    episode = sim.run_episode(simulator, mpc, duration=10.0, seed=0)
walking = (episode.t >= 3.0) & (episode.t <= 8.0)
print(json.dumps({{"fell": bool(episode.fell), "fall_time": episode.fall_time,
                  "velocity": float(np.mean(episode.com_vel[walking, 0])),
                  "longest_failure_run": mpc.stats.longest_failure_run}}))
"""


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_the_papers_speed_walks_with_the_unweighted_plan(case):
    import json
    import subprocess
    import sys

    code = _ONE_WALK.format(tests=str(Path(__file__).resolve().parent), case=case)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=3600, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    walk = json.loads(done.stdout.strip().splitlines()[-1])
    assert not walk["fell"], walk
    assert walk["velocity"] >= 0.95, walk
    assert walk["longest_failure_run"] <= 5, walk


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["pybullet", "mujoco"])
def test_the_walk_stays_up_under_sensor_noise_far_below_a_real_sensors(backend):
    """The margin of S1(a): the ``s1-noise`` preset (noise of 1e-5 m, rad and 1e-4 m/s,
    rad/s on the state the MPC reads, a different closed loop per episode), four of its
    episodes, in each simulator (two workers). Measured on these settings: 8 of 8 noisy
    walks stayed up in PyBullet and 8 of 8 in MuJoCo (so did the five-iteration MPC
    before them; two iterations on 0.6 s without the held tail: 2 of 8 in PyBullet);
    7 of 8 in MuJoCo while the arms' PD buzzed; before the roll weight of the angular
    momentum 13 of 14 in PyBullet and 1 of 4 in MuJoCo; before the knot-time fix 4 of 8
    in PyBullet."""
    import dataclasses

    import tune

    scenario = tune.PRESETS["s1-noise"]
    assert scenario.gait.velocity == 1.0 and scenario.random.sensor_noise.q == 1e-5
    scenario = dataclasses.replace(scenario, backend=tune.Simulator(backend))
    result = tune.evaluate_weights(scenario, {"beta": 0.0, "gamma": 0.0}, episodes=4, workers=2)
    falls = [row["fall_time"] for row in result.rows if row["fell"]]
    print(f"noisy 1.0 m/s walks in {backend}: {len(result.rows) - len(falls)} of 4 stayed up, "
          f"falls {falls}")
    assert len(result.rows) == 4
    assert all(row["status"] == tune.EvalStatus.OK.value for row in result.rows), result.rows
    assert len(falls) <= 1, result.rows


@pytest.mark.slow
def test_on_the_papers_slippery_floor_gamma_30_walks_where_gamma_0_falls():
    """S1(c) at the paper's speed, through the ``s1-slip`` preset: μ = 0.15 with the
    planner at μ_max = 0.4, the MPC's friction pyramid and yaw-torque rows at the floor's
    μ. β = 70, γ = 0 plans a walk that needs more friction than the floor has and falls
    stepping in place before the walk (measured 1.89 s; 2.81 s with the five-iteration
    MPC); γ = 30 asks less and walks the 10 s, as in the paper (measured: J 0.857; with
    the five-iteration MPC without noise and in 3 of 3 noise draws, at 0.651 m/s).
    Before the roll weight of the angular momentum (docs/DESIGN.md, "Issue 14, eighth
    session") γ = 30 fell in every draw, at 4.52-7.35 s."""
    import tune

    scenario = tune.PRESETS["s1-slip"]
    assert scenario.friction == 0.15 and scenario.mu_max == 0.4
    assert scenario.gait.velocity == 1.0
    fall = {}
    for gamma in (0.0, 30.0):
        result = tune.WalkObjective(scenario)({"beta": 70.0, "gamma": gamma}, 0)
        assert result.status is tune.EvalStatus.OK, result.message
        fall[gamma] = result.info["fall_time"] if result.fell else None
    print(f"s1-slip, beta = 70: falls at {fall}")
    assert fall[0.0] is not None and fall[0.0] < 3.5, fall
    assert fall[30.0] is None, fall
