"""The MPC walks G1 forward along the paper's scenario-1 profile (PyBullet)."""

import numpy as np
import pytest

import planner
import robots
import sim
import wbc


@pytest.mark.slow
def test_g1_walks_the_scenario_one_profile_at_half_a_metre_per_second():
    # Step in place 2 s, walk at v_des = 0.5 m/s until 8 s, step in place again: 10 s.
    # With beta = gamma = 100 the plan keeps its ZMP near the sole centres and its steps
    # short; with beta = gamma = 0 this controller does not hold it yet (falls ~2.4 s).
    robot = robots.load("g1")
    gait = planner.Gait(velocity=0.5, duration=10.0, t_start_walk=2.0, t_stop_walk=8.0)
    plan = planner.plan(robot, gait, planner.Weights.uniform(alpha=1.0, beta=100.0, gamma=100.0))
    with sim.make_backend("pybullet", robot) as backend:
        episode = sim.run_episode(backend, wbc.MPC(robot, plan), duration=10.0, seed=0)
    assert not episode.fell, episode.summary()
    walking = (episode.t > 3.0) & (episode.t < 8.0)
    measured = float(np.mean(episode.com_vel[walking, 0]))
    planned = float(np.mean([plan.sample(t).com_velocity[0] for t in episode.t[walking][::50]]))
    assert planned > 0.15
    assert measured == pytest.approx(planned, abs=0.05)
    com_error = max(
        np.linalg.norm(episode.com[i, :2] - plan.sample(episode.t[i]).com_position[:2])
        for i in range(0, len(episode.t), 20)
    )
    assert com_error < 0.05
    assert abs(episode.com[-1, 2] - robot.com_height) < 0.03
    print(f"walked: mean vx {measured:.3f} m/s (plan {planned:.3f}), CoM error {com_error:.3f} m")
