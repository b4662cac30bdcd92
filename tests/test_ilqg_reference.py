"""The G1 reference problem (shared/bench/crocoddyl_reference.py) solved by our iLQG."""

from __future__ import annotations

import numpy as np
import pytest

import robots
import wbc
from wbc._reference import reference_problem

#: Crocoddyl 3.2.1 BoxFDDP's optimal cost on the same problem (measured with the script,
#: stored to four significant digits; ours: 0.247866).
CROCODDYL_COST = 0.2479


@pytest.fixture(scope="module")
def ref():
    return reference_problem(robots.load("g1"))


def test_reference_problem_matches_crocoddyl_cost(ref):
    res = wbc.solve(ref.problem, ref.xs_init, ref.us_init, wbc.SolverSettings(max_iterations=50))
    assert res.converged, res.status
    assert round(res.cost, 4) == CROCODDYL_COST  # the four digits stored
    assert np.all(res.us >= res.u_lower) and np.all(res.us <= res.u_upper)
    np.testing.assert_array_equal(res.u_lower[0], -robots.load("g1").effort_limit)
    assert all(b <= a for a, b in zip(res.costs, res.costs[1:], strict=False))
    # The CoM moves towards the target (5 cm forward): most of the way at the end.
    robot = robots.load("g1")
    com_end = robot.com(res.xs[-1, : robot.nq])
    com_start = robot.com(res.xs[0, : robot.nq])
    assert 0.5 * 0.05 < com_end[0] - com_start[0] < 0.05


def test_warm_one_iteration_resolve_from_shift(ref):
    p = ref.problem
    res = wbc.solve(p, ref.xs_init, ref.us_init, wbc.SolverSettings(max_iterations=50))
    p.set_x0(res.xs[1])
    warm = wbc.shift(res)
    again = wbc.solve(p, warm, settings=wbc.SolverSettings(max_iterations=1))
    assert again.iterations == 1
    assert again.cost <= again.costs[0] + 1e-12
    # The feedback policy at the nominal state gives the nominal torque.
    np.testing.assert_allclose(again.control(0, again.xs[0]), again.us[0], atol=1e-12)
    p.set_x0(ref.xs_init[0])


def test_warm_start_linearized_during_its_rollout_equals_two_passes(ref):
    """The warm-started solve linearizes each stage as its closed-loop rollout reaches
    it; that must give the same iteration as rolling the same controls out open loop and
    linearizing afterwards."""
    p = ref.problem
    res = wbc.solve(p, ref.xs_init, ref.us_init, wbc.SolverSettings(max_iterations=50))
    p.set_x0(res.xs[1] + 1e-3 * np.linspace(-1, 1, p.nx))  # off the predicted state
    try:
        warm = wbc.shift(res)
        rolled = wbc.solve(p, warm, settings=wbc.SolverSettings(max_iterations=0))
        one = wbc.SolverSettings(max_iterations=1)
        fused = wbc.solve(p, warm, settings=one)
        two_pass = wbc.solve(p, None, rolled.us, one)
    finally:
        p.set_x0(ref.xs_init[0])
    assert fused.iterations == two_pass.iterations == 1
    assert fused.costs[0] == pytest.approx(two_pass.costs[0], rel=1e-12)
    assert fused.cost == pytest.approx(two_pass.cost, rel=1e-12)
    np.testing.assert_allclose(fused.K, two_pass.K, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(fused.xs, two_pass.xs, rtol=0, atol=1e-12)
    assert fused.cost < fused.costs[0]


@pytest.mark.parametrize("iterations", [1, 2, 3])
def test_refreshed_gains_belong_to_the_returned_trajectory(ref, iterations):
    """With a budget that ends right after an accepted step, the gains are refreshed at the
    returned trajectory (from the linearization done during the line search's rollout):
    they must equal a backward pass run afresh there, at the same regularization."""
    p = ref.problem
    res = wbc.solve(p, ref.xs_init, ref.us_init, wbc.SolverSettings(max_iterations=iterations))
    assert res.status is wbc.Status.MAX_ITERATIONS
    mu = res.regularization
    afresh = wbc.solve(
        p,
        None,
        res.us,
        wbc.SolverSettings(max_iterations=1, refresh_gains=False, reg_init=mu, reg_min=mu),
    )
    assert afresh.costs[0] == pytest.approx(res.cost, rel=1e-12)
    np.testing.assert_allclose(res.K, afresh.K, rtol=1e-9, atol=1e-9 * np.abs(res.K).max())


@pytest.mark.parametrize("iterations", [1, 3])
def test_an_evaluated_result_leaves_its_own_evaluation_in_the_stage_data(ref, iterations):
    # `Result.evaluated`: the problem's stage data hold the evaluation of the returned
    # (xs, us) (the MPC's multiplier step reads its residuals there). A multiple-shooting
    # re-solve from a shifted warm start, as in the MPC; each knot evaluated again from
    # scratch gives the same cost.
    p = ref.problem
    res = wbc.solve(p, ref.xs_init, ref.us_init, wbc.SolverSettings(max_iterations=50))
    p.set_x0(res.xs[1] + 1e-3)
    warm = wbc.shift(res)
    settings = wbc.SolverSettings(max_iterations=iterations, multiple_shooting=True,
                                  refresh_gains=False)
    again = wbc.solve(p, warm, settings=settings)
    assert again.evaluated
    for k, (stage, data) in enumerate(zip(p.running, p.datas, strict=True)):
        fresh = stage.create_data()
        stage.calc(fresh, again.xs[k], again.us[k])
        assert data.cost == pytest.approx(fresh.cost, rel=1e-12, abs=1e-15), k
        np.testing.assert_allclose(data.xnext, fresh.xnext, rtol=0, atol=1e-12)
    fresh = p.terminal.create_data()
    p.terminal.calc(fresh, again.xs[-1], None)
    assert p.terminal_data.cost == pytest.approx(fresh.cost, rel=1e-12, abs=1e-15)


def test_a_result_whose_last_trial_was_rejected_is_not_evaluated(ref):
    # The stage data then hold the rejected trial: the flag must say so.
    p = ref.problem
    res = wbc.solve(p, ref.xs_init, ref.us_init, wbc.SolverSettings(max_iterations=50))
    p.set_x0(res.xs[1] + 1e-3)
    settings = wbc.SolverSettings(max_iterations=1, line_search=(1.0,), accept_ratio=1e9,
                                  refresh_gains=False)
    rejected = wbc.solve(p, wbc.shift(res), settings=settings)
    assert rejected.iterations == 1 and len(rejected.costs) == 2
    assert rejected.costs[-1] == rejected.costs[0]  # no step was taken
    assert not rejected.evaluated
