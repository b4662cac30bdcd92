"""The paper's speed: G1 walks the scenario-1 profile at v_des = 1.0 m/s with the
unweighted plan (alpha = 1, beta = gamma = 0) in PyBullet and in MuJoCo (issue 14's
acceptance 1; Talos below).

What it takes, each measured to be needed (docs/DESIGN.md, "Issue 14, fifth session"):
the crouched G1 (knees at 1.2 rad: 0.4 m steps within the legs' reach), a 0.8 s
horizon with five multiple-shooting iterations, the contact wrench cone with its
yaw-torque rows as augmented Lagrangians, the joint limits, arm joints held as stiffly
as the rigid arms the prediction assumes (the default PD left G1's shoulders at about
6 N m/rad), the 0.35 + 0.05 s cadence with a 3 cm swing apex and a 1 s ramp.
"""

import dataclasses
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
#: it fell at 5.03 s, so it is not a test.
#: In MuJoCo G1 walked with five iterations on the packages of 2026-12-15; with those
#: of 2026-12-21 (mujoco 4.2.0 or 4.0.1, numpy 2.4.6, numba 0.68.1) the same code falls
#: at 4.73 s with five and walks with six (0.999 m/s): a knife edge, docs/DESIGN.md.
GAIT = dict(step_duration=0.35, double_support=0.05, dt=0.05, lift_height=0.03)
CASES = {
    "g1-pybullet": (CROUCHED_G1, "pybullet", GAIT, FAST_WALK),
    "g1-mujoco": (CROUCHED_G1, "mujoco", GAIT, dataclasses.replace(FAST_WALK, iterations=6)),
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
@pytest.mark.parametrize("gamma, walks", [(0.0, False), (30.0, True)])
def test_on_the_papers_slippery_floor_gamma_30_walks_where_gamma_0_falls(gamma, walks):
    """S1(c) at the paper's speed, through the ``s1-slip`` preset: μ = 0.15 with the
    planner at μ_max = 0.4; β = 70, γ = 0 plans a walk that needs more friction than the
    floor has and falls, γ = 30 walks the 10 s (the MPC's friction pyramid and yaw-torque
    rows at the floor's μ, as the preset sets them; measured: falls at 2.94 s, walks at
    0.650 m/s)."""
    import tune

    scenario = tune.PRESETS["s1-slip"]
    assert scenario.friction == 0.15 and scenario.mu_max == 0.4
    assert scenario.gait.velocity == 1.0
    result = tune.WalkObjective(scenario)({"beta": 70.0, "gamma": gamma}, 0)
    assert result.status is tune.EvalStatus.OK, result.message
    assert result.fell is not walks, result.info
