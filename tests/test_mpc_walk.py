"""The MPC walks G1 forward along the paper's scenario-1 profile (PyBullet), and the
planner weights decide whether it can."""

import numpy as np
import pytest

import planner
import robots
import sim
import wbc

PROFILE = dict(velocity=0.5, duration=10.0, t_start_walk=2.0, t_stop_walk=8.0)


def _episode(
    beta: float, gamma: float, duration: float, pushes=(), friction=1.0, robot="g1", iterations=1,
    velocity=PROFILE["velocity"], ramp=0.0, shooting=False, cadence=None,
    constraints="penalty", joint_limits=0.0, backend="pybullet",
):
    robot = robots.load(robot)
    extra = {} if cadence is None else dict(
        step_duration=cadence[0], double_support=cadence[1], dt=cadence[2]
    )
    gait = planner.Gait(**{**PROFILE, "velocity": velocity, "velocity_ramp": ramp}, **extra)
    plan = planner.plan(robot, gait, planner.Weights.uniform(alpha=1.0, beta=beta, gamma=gamma))
    weights = None
    if joint_limits:
        import dataclasses

        weights = dataclasses.replace(wbc.default_weights(robot), joint_limits=joint_limits)
    with sim.make_backend(backend, robot) as simulator:
        episode = sim.run_episode(
            simulator,
            wbc.MPC(
                robot,
                plan,
                wbc.MPCSettings(iterations=iterations, multiple_shooting=shooting,
                                contact_constraints=constraints, weights=weights),
            ),
            duration=duration,
            pushes=pushes,
            friction=friction,
            seed=0,
        )
    return robot, plan, episode


def _walking_velocity(episode, plan) -> tuple[float, float]:
    """Mean forward CoM velocity from 3 s to 8 s, measured and planned. [m/s]"""
    walking = (episode.t > 3.0) & (episode.t < 8.0)
    measured = float(np.mean(episode.com_vel[walking, 0]))
    planned = float(np.mean([plan.sample(t).com_velocity[0] for t in episode.t[walking][::50]]))
    return measured, planned


@pytest.mark.slow
def test_g1_walks_the_scenario_one_profile_at_half_a_metre_per_second():
    # Step in place 2 s, walk at v_des = 0.5 m/s until 8 s, step in place again: 10 s,
    # with the paper's robust weights beta = 70, gamma = 30. The RCoF weight shortens
    # the steps: the plan itself walks at about 0.29 m/s, and the robot follows it.
    robot, plan, episode = _episode(70.0, 30.0, 10.0)
    assert not episode.fell, episode.summary()
    measured, planned = _walking_velocity(episode, plan)
    assert planned > 0.25
    assert measured == pytest.approx(planned, abs=0.05)
    com_error = max(
        np.linalg.norm(episode.com[i, :2] - plan.sample(episode.t[i]).com_position[:2])
        for i in range(0, len(episode.t), 20)
    )
    assert com_error < 0.05
    assert abs(episode.com[-1, 2] - robot.com_height) < 0.03
    assert episode.com[-1, 0] > 1.2  # it got somewhere: ~6 s of walking at ~0.29 m/s
    print(f"walked: mean vx {measured:.3f} m/s (plan {planned:.3f}), CoM error {com_error:.3f} m")


@pytest.mark.slow
def test_g1_walks_at_nearly_half_a_metre_per_second_with_two_iterations():
    # The same profile with a plan that asks for nearly the full v_des: beta = 0 and a
    # small RCoF weight (gamma = 5, a 0.47 m/s plan). With one iteration per re-solve it
    # falls at 3.0 s, a second after the walk starts; with two it walks the 10 s.
    # (gamma = 3, 0.48 m/s, walks too; gamma <= 2, 0.485 m/s and faster, falls.)
    robot, plan, episode = _episode(0.0, 5.0, 10.0, iterations=2)
    assert not episode.fell, episode.summary()
    measured, planned = _walking_velocity(episode, plan)
    assert planned > 0.45
    assert measured == pytest.approx(planned, abs=0.03)
    assert abs(episode.com[-1, 2] - robot.com_height) < 0.03
    print(f"walked: mean vx {measured:.3f} m/s (plan {planned:.3f})")


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["g1", "talos"])
def test_the_unweighted_plan_walks_with_multiple_shooting_and_a_ramp(robot):
    # beta = gamma = 0 at v_des = 0.5 m/s: the plan that asks for the full speed with the
    # ZMP on the sole edges. Single shooting falls it with 1 to 8 iterations per re-solve
    # (G1) and at 3.4 s on Talos; with the velocity reference ramped over 1 s, warm starts
    # kept as shooting nodes (FDDP) and 3 iterations it walks the 10 s at the plan's speed.
    # (Without the ramp it falls at 3.0 s; beta = 1 still falls at 4.0 s; in MuJoCo G1
    # needs 5 iterations.) At 1.0 m/s it still falls, on both robots, 1.5 s into the walk.
    # Talos takes 5 iterations here: with 3 it fell at 6.49 s in 2 of 3 processes that had
    # walked another episode before (CI's order), and walked in every fresh one; the
    # outcome hung on the last bits of the arithmetic (docs/DESIGN.md, "Reproducibility").
    # With 5 it walked in 3 of 3 such processes.
    robot, plan, episode = _episode(0.0, 0.0, 10.0, robot=robot,
                                    iterations=5 if robot == "talos" else 3, ramp=1.0,
                                    shooting=True)
    assert not episode.fell, episode.summary()
    measured, planned = _walking_velocity(episode, plan)
    assert planned > 0.49
    assert measured == pytest.approx(planned, abs=0.03)
    assert abs(episode.com[-1, 2] - robot.com_height) < 0.03


@pytest.mark.slow
@pytest.mark.parametrize(("backend", "iterations"), [("mujoco", 5)])
def test_the_unweighted_plan_walks_at_0_6_with_contact_constraints_and_a_quicker_cadence(
    backend, iterations
):
    # beta = gamma = 0 at v_des = 0.6 m/s, 0.35 s single + 0.05 s double support (steps
    # of 0.24 m instead of 0.3 m), 1 s ramp, multiple shooting, 3 iterations: with the
    # contact wrenches as augmented Lagrangians (and the joint limits in the prediction)
    # it walks the 10 s. Measured: with the wrench penalty instead it falls at 5.6 s,
    # with the penalty and the joint limits at 7.3 s, with the augmented Lagrangian alone
    # it walks; at the default cadence (0.4 + 0.1 s) everything falls at 0.6 m/s; 0.65
    # and 0.7 m/s fall (about 3.4-6.4 s). MuJoCo needs five iterations (with three it
    # falls at 3.6 s), as at 0.5 m/s. In PyBullet it walked with 3 iterations until the
    # knot-time fix of issue 14's seventh session; with it, it falls at 3.72 s with 3
    # and at 3.85 s with 5 (the standing G1 at 0.6 m/s; the crouched G1's 1.0 m/s walk
    # replaced this setup), so only MuJoCo's case is left.
    robot, plan, episode = _episode(
        0.0, 0.0, 10.0, iterations=iterations, velocity=0.6, ramp=1.0, shooting=True,
        cadence=(0.35, 0.05, 0.05), constraints="augmented_lagrangian", joint_limits=1e4,
        backend=backend,
    )
    assert not episode.fell, episode.summary()
    measured, planned = _walking_velocity(episode, plan)
    assert planned > 0.59
    assert measured == pytest.approx(planned, abs=0.03)
    assert abs(episode.com[-1, 2] - robot.com_height) < 0.03


@pytest.mark.slow
@pytest.mark.parametrize(
    ("beta", "gammas", "min_planned"),
    [
        # The paper's robust weights: the plan walks at about 0.32 m/s.
        (70.0, (30.0,), 0.25),
        # About 0.46 m/s. It used to fall at 8.9 s, after the stop, when the plan ended
        # at rest with the CoM on the toe edge of the feet; the rest is now centred.
        # Through the stop this plan is at the edge of what the controller holds: a
        # swing foot that scuffs the ground can twist the stance foot and fell it (gamma
        # 29.6 ... 30.4 in steps of 0.1, 11 runs: one fall on the compiled kernels, two on
        # the NumPy code before them). So three neighbouring plans, two of which must
        # walk, instead of one coin toss.
        (0.0, (29.9, 30.0, 30.1), 0.42),
    ],
    ids=["robust-weights", "fast-plan-through-the-stop"],
)
def test_talos_walks_the_same_profile_with_the_same_defaults(beta, gammas, min_planned):
    # The second robot, 2.7 times heavier, with no setting changed: the MPC's torque and
    # wrench weights are rescaled to its size (wbc.default_weights).
    walked = []
    for gamma in gammas:
        robot, plan, episode = _episode(beta, gamma, 10.0, robot="talos")
        if not episode.fell:
            walked.append((gamma, robot, plan, episode))
        else:
            print(f"gamma = {gamma}: fell at {episode.fall_time:.2f} s")
    needed = max(1, len(gammas) - 1)  # one plan: it walks; three: at least two of them
    assert len(walked) >= needed, f"walked: {[g for g, *_ in walked]} of {gammas}"
    for _, robot, plan, episode in walked:
        measured, planned = _walking_velocity(episode, plan)
        assert planned > min_planned
        assert measured == pytest.approx(planned, abs=0.05)
        last_two = np.mean([f.position[:2] for f in plan.footsteps[-2:]], axis=0)
        assert np.linalg.norm(episode.com[-1, :2] - last_two) < 0.03  # stopped over its feet
        assert abs(episode.com[-1, 2] - robot.com_height) < 0.03


def test_planner_weights_decide_whether_g1_walks():
    # The same 4 s of the profile (walking starts at 2 s): the plan with beta = gamma = 0
    # asks for 0.5 m/s from a standstill with the ZMP on the sole edge; G1's whole body
    # cannot put its CoP there and swing the leg too (the prediction's CoP-in-sole
    # penalty is violated at the first forward step; 4x the torque limits do not help),
    # and it falls within a second of walking. The paper's beta = 70, gamma = 30 plan
    # is walked.
    _, _, brittle = _episode(0.0, 0.0, 4.0)
    _, _, robust = _episode(70.0, 30.0, 4.0)
    assert brittle.fell and 2.0 < brittle.fall_time < 3.5, brittle.summary()
    assert not robust.fell, robust.summary()


@pytest.mark.slow
def test_slippery_ground_separates_a_fast_plan_from_a_low_friction_one():
    # The paper's scenario 1(c) at the friction where this controller shows it: on
    # mu = 0.25 (the planner assumes its own limit, the MPC's pyramid 0.5) the gamma = 10
    # plan (0.37 m/s) slips and falls once walking starts, while gamma = 30 (shorter,
    # slower steps: 0.29 m/s, less friction asked) walks on. On mu = 1 both walk.
    _, _, undisturbed = _episode(70.0, 10.0, 5.0)
    _, _, fast = _episode(70.0, 10.0, 5.0, friction=0.25)
    _, _, robust = _episode(70.0, 30.0, 5.0, friction=0.25)
    assert not undisturbed.fell, undisturbed.summary()
    assert fast.fell and 2.0 < fast.fall_time < 5.0, fast.summary()
    assert not robust.fell, robust.summary()
    assert robust.summary()["max_foot_slip"] < 0.05


@pytest.mark.slow
def test_the_papers_weights_walk_on_slippery_ground_where_the_unweighted_plan_falls():
    # The paper's scenario 1(c) with its weights, near its friction, at v_des = 0.3 m/s
    # (where beta = gamma = 0 walks on mu = 1): on mu = 0.2 the unweighted plan (0.30 m/s)
    # slips and falls within a second of walking, while beta = 70, gamma = 30 (0.17 m/s,
    # the price in velocity tracking) walks the 10 s. Measured around it: beta = gamma = 0
    # falls on every mu from 0.15 to 0.25 and walks from 0.26; beta = 70, gamma = 30 walks
    # on 0.15 to 0.25 (and with gamma = 29.9, 30.1 on 0.18), falls on 0.14.
    _, _, nominal = _episode(0.0, 0.0, 10.0, velocity=0.3)
    _, _, unweighted = _episode(0.0, 0.0, 10.0, friction=0.2, velocity=0.3)
    _, plan, robust = _episode(70.0, 30.0, 10.0, friction=0.2, velocity=0.3)
    assert not nominal.fell, nominal.summary()
    assert unweighted.fell and 2.0 < unweighted.fall_time < 4.0, unweighted.summary()
    assert not robust.fell, robust.summary()
    measured, planned = _walking_velocity(robust, plan)
    assert 0.15 < planned < 0.2
    assert measured == pytest.approx(planned, abs=0.03)


@pytest.mark.slow
def test_a_zmp_margin_lets_more_pushes_be_survived():
    # The paper's push mechanism, counted over when the push lands in the gait cycle:
    # 20 N sideways for 0.2 s at ten times 4.5, 4.6, ..., 5.4 s. The beta = 70 plan (ZMP
    # kept towards the sole centres) survives 8 of the 10, the beta = 0 plan (same
    # gamma = 30; ZMP at the sole edges, 0.43 m/s) 0 of the 10 (6 and 2 before the
    # knot-time fix).
    # The bounds keep one push of margin on each side: a single outcome flipped by a
    # numerical change elsewhere must not fail the test, a lost separation must.
    # Undisturbed, the beta = 70 plan walks; the beta = 0 plan walked until the knot-time
    # fix of issue 14's seventh session and now falls at 3.95 s (under sensor noise of
    # 1e-5 / 1e-4 it stayed up in 3 of 8 draws before the fix, 1 of 8 after): a plan on
    # the sole edges with this one-iteration single-shooting MPC has no margin.
    _, _, undisturbed = _episode(70.0, 30.0, 7.5)
    assert not undisturbed.fell, undisturbed.summary()
    starts = np.round(np.arange(4.5, 5.45, 0.1), 1)
    survived = {}
    for beta in (70.0, 0.0):
        survived[beta] = 0
        for start in starts:
            push = [sim.Push(force=np.array([0.0, 20.0, 0.0]), start=start, duration=0.2)]
            _, _, episode = _episode(beta, 30.0, 7.5, push)
            survived[beta] += not episode.fell
    print(f"survived of {len(starts)}: {survived}")
    assert survived[70.0] >= 5 and survived[0.0] <= 3, survived
