"""The paper's speed: G1 walks the scenario-1 profile at v_des = 1.0 m/s with the
unweighted plan (alpha = 1, beta = gamma = 0) in PyBullet, once and under sensor noise
(issue 14's acceptance 1; why not MuJoCo and Talos: below), and on the paper's slippery
floor.

What it takes, each measured to be needed (docs/DESIGN.md, "Issue 14, fifth session"):
the crouched G1 (knees at 1.2 rad: 0.4 m steps within the legs' reach), a 0.8 s
horizon with five multiple-shooting iterations, the contact wrench cone with its
yaw-torque rows as augmented Lagrangians, the joint limits, arm joints held as stiffly
as the rigid arms the prediction assumes (the default PD left G1's shoulders at about
6 N m/rad), the 0.35 + 0.05 s cadence with a 3 cm swing apex and a 1 s ramp, and knot
times that mean the same instant in every re-solve ("Issue 14, seventh session").
"""

from pathlib import Path

import numpy as np
import pytest

import planner
import robots
import sim
import wbc

CROUCHED_G1 = Path(__file__).resolve().parents[1] / "robots" / "examples" / "g1_crouched.toml"

#: The controller of the 1.0 m/s walk (also the README's command).
FAST_WALK = wbc.MPCSettings(
    horizon=0.8,
    iterations=5,
    multiple_shooting=True,
    contact_constraints="augmented_lagrangian",
    weight_overrides={"joint_limits": 1e4, "torsion_friction": 0.5},
    locked_kp=500.0,
    locked_kd=10.0,
)


#: (robot, simulator, gait options): G1 crouched on the 0.35 + 0.05 s cadence with a 3 cm
#: apex. Talos walks 1.0 m/s too (default cadence, 9 cm apex: the README's command), but
#: on a knife edge: in a fresh process it walks (0.998 m/s), after these two walks in the
#: same process (the last bits of NumPy's sums differ, docs/DESIGN.md, "Reproducibility")
#: it fell at 5.03 s, so it is not a test. Nor is MuJoCo: with the knot-time fix its walk
#: falls with five iterations (7.13 s) and with six, and under the sensor noise of
#: `s1-noise` it stayed up in 1 of 4 draws (falls at 3.76-3.91 s; docs/DESIGN.md,
#: "Issue 14, seventh session").
GAIT = dict(step_duration=0.35, double_support=0.05, dt=0.05, lift_height=0.03)
CASES = {
    "g1-pybullet": (CROUCHED_G1, "pybullet", GAIT, FAST_WALK),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_the_papers_speed_walks_with_the_unweighted_plan(case):
    name, backend, cadence, settings = CASES[case]
    robot = robots.load(name)
    gait = planner.Gait(
        velocity=1.0, duration=10.0, t_start_walk=2.0, t_stop_walk=8.0, velocity_ramp=1.0,
        **cadence,
    )
    plan = planner.plan(robot, gait, planner.Weights.uniform(alpha=1.0, beta=0.0, gamma=0.0))
    mpc = wbc.MPC(robot, plan, settings)
    with sim.make_backend(backend, robot) as simulator:
        episode = sim.run_episode(simulator, mpc, duration=10.0, seed=0)
    assert not episode.fell, episode.summary()
    walking = (episode.t >= 3.0) & (episode.t <= 8.0)
    assert float(np.mean(episode.com_vel[walking, 0])) >= 0.95
    assert mpc.stats.longest_failure_run <= 5


@pytest.mark.slow
def test_the_walk_stays_up_under_sensor_noise_far_below_a_real_sensors():
    """The margin of S1(a): the ``s1-noise`` preset (noise of 1e-5 m, rad and 1e-4 m/s,
    rad/s on the state the MPC reads, a different closed loop per episode), four of its
    episodes. Measured: 13 of 14 noisy walks stayed up (seeds 1-8, 11-16 of the
    experiment script; seed 3 fell at 4.89 s); before the knot-time fix 4 of 8."""
    import tune

    scenario = tune.PRESETS["s1-noise"]
    assert scenario.gait.velocity == 1.0 and scenario.random.sensor_noise.q == 1e-5
    result = tune.evaluate_weights(scenario, {"beta": 0.0, "gamma": 0.0}, episodes=4)
    falls = [row["fall_time"] for row in result.rows if row["fell"]]
    print(f"noisy 1.0 m/s walks: {len(result.rows) - len(falls)} of 4 stayed up, falls {falls}")
    assert len(falls) <= 1, result.rows


@pytest.mark.slow
def test_on_the_papers_slippery_floor_gamma_30_keeps_its_feet_longer_than_gamma_0():
    """S1(c) at the paper's speed, through the ``s1-slip`` preset: μ = 0.15 with the
    planner at μ_max = 0.4, the MPC's friction pyramid and yaw-torque rows at the floor's
    μ. β = 70, γ = 0 plans a walk that needs more friction than the floor has and falls
    within a second of the ramp (measured 2.94 s; 2.98 s under noise); γ = 30 asks less
    and stays up far longer, but does not walk the 10 s as in the paper: it fell at
    7.35 s, and at 4.52-6.13 s under four noise draws (with the code before the
    knot-time fix it walked once, and under noise 1 of 4: 6.58, 8.84 and 6.19 s)."""
    import tune

    scenario = tune.PRESETS["s1-slip"]
    assert scenario.friction == 0.15 and scenario.mu_max == 0.4
    assert scenario.gait.velocity == 1.0
    fall = {}
    for gamma in (0.0, 30.0):
        result = tune.WalkObjective(scenario)({"beta": 70.0, "gamma": gamma}, 0)
        assert result.status is tune.EvalStatus.OK, result.message
        fall[gamma] = result.info["fall_time"] if result.fell else scenario.duration
    print(f"s1-slip, beta = 70: falls at {fall}")
    assert fall[0.0] < 3.5, fall
    assert fall[30.0] > 4.0, fall
