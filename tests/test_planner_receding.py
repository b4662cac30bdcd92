"""The receding re-plan of eq. (1): constraints, the undisturbed match, warm starts, blending."""

from __future__ import annotations

import numpy as np
import pytest

import planner
import robots
from planner._qp import FEASIBILITY_TOLERANCE
from robots import Side


@pytest.fixture(scope="module")
def g1():
    return robots.load("g1")


def _walk(robot, beta, gamma, settings=None, velocity=0.5):
    gait = planner.Gait(velocity=velocity)
    weights = planner.Weights.uniform(beta=beta, gamma=gamma)
    problem = planner.build_problem(robot, gait, weights)
    offline = planner.plan(robot, gait, weights)
    return offline, planner.RecedingPlanner(problem, offline, settings)


def _replan_all(receding, rng=None, sigma=(0.0, 0.0)):
    results = []
    for k in range(receding.n):
        if not receding.is_replan_knot(k):
            continue
        c = np.array(receding.plan.com[k])
        cd = np.array(receding.plan.com_velocity[k])
        if rng is not None:
            c += rng.normal(0.0, sigma[0], 2)
            cd += rng.normal(0.0, sigma[1], 2)
        results.append(receding.replan(k, c, cd))
    return results


@pytest.mark.parametrize(("beta", "gamma", "tol"), [(70.0, 30.0, 1e-3), (0.0, 30.0, 2e-3)])
def test_undisturbed_replans_reproduce_the_offline_plan(g1, beta, gamma, tol):
    # Re-planned at every knot from its own state, the walk stays the offline optimum
    # (the window cost includes the tail's exact change): measured 0.13 / 0.55 mm.
    offline, receding = _walk(g1, beta, gamma)
    results = _replan_all(receding)
    assert len(results) == 89
    assert all(r.solved for r in results)
    plan = receding.plan
    assert np.abs(plan.com - offline.com).max() < tol
    assert np.abs(plan.com_velocity - offline.com_velocity).max() < 5 * tol
    assert np.abs(plan.zmp - offline.zmp).max() < tol
    assert np.abs(plan.footholds_xy - offline.footholds_xy).max() < tol


def test_replanned_walks_keep_every_constraint(g1):
    offline, receding = _walk(g1, 70.0, 30.0, planner.RecedingSettings(dcm_deadband=0.0))
    rng = np.random.default_rng(3)
    half = offline.zmp_half_extents
    gait = receding.problem.gait
    # (Windows that reach the final rest, from 8 s on, are stricter: 1.5 cm sideways at
    # 9.1 s is infeasible there.)
    for k in range(receding.first_knot, receding.n - receding.window_knots, 2):
        # One re-plan from the offline plan at each knot, from a state off by errors of
        # the size the closed loop measures undisturbed (a few mm, a few cm/s). Lateral
        # DCM errors beyond 1-6 cm (by phase and side) make the window infeasible on G1:
        # a narrow sole, the narrowest steps already, no crossing, fixed timing.
        receding.plan = before = offline
        c = before.com[k] + rng.normal(0.0, 0.005, 2)
        cd = before.com_velocity[k] + rng.normal(0.0, 0.02, 2)
        result = receding.replan(k, c, cd)
        assert result.solved, (k, result.status)
        assert result.max_violation <= FEASIBILITY_TOLERANCE
        plan = receding.plan
        # Landed footholds (the current stance among them) are fixed.
        landed = [i for i in range(2, plan.footholds_xy.shape[0])
                  if receding.problem.schedule.land_knot[i - 2] <= k]
        np.testing.assert_array_equal(plan.footholds_xy[landed], before.footholds_xy[landed])
        # The spliced walk: ZMP in its support boxes from k0 to the end, ...
        excess = np.abs(plan.zmp[k + 1 :] - plan.zmp_reference[k + 1 :]) - half
        assert excess.max() <= 1e-5
        # ... every step reachable, no leg crossing, ...
        steps = np.diff(plan.footholds_xy[1:], axis=0)
        assert steps[:, 0].min() >= gait.step_length_min - 1e-6
        assert steps[:, 0].max() <= gait.step_length_max + 1e-6
        width = np.abs(steps[:, 1])
        assert width.min() >= gait.step_width_min - 1e-6
        assert width.max() <= gait.step_width_max + 1e-6
        # ... the friction cone (octagon of mu_max; the tail's CoM moves by a decaying
        # stable mode, within 1e-3) and the walk ends at rest.
        assert plan.rcof[k + 1 :].max() <= receding.problem.mu_max + 1e-3
        # (within the stable mode left over from a window that ends close to the end)
        assert np.abs(plan.com_velocity[-1]).max() < 5e-3
        # The window starts at the measured DCM (no dead band here).
        omega = receding.problem.omega
        np.testing.assert_allclose(
            plan.com[k] + plan.com_velocity[k] / omega, c + cd / omega, atol=1e-9
        )


def test_terminal_dcm_is_the_tail_dcm(g1):
    _, receding = _walk(g1, 70.0, 30.0, planner.RecedingSettings(dcm_deadband=0.0))
    k = 30
    before = receding.plan
    ke = k + receding.window_knots
    omega = receding.problem.omega
    result = receding.replan(k, before.com[k] + [0.0, 0.02], before.com_velocity[k] + [0.0, 0.1])
    assert result.solved and result.window == receding.window_knots
    plan = receding.plan
    xi_before = before.com[ke:] + before.com_velocity[ke:] / omega
    xi_after = plan.com[ke:] + plan.com_velocity[ke:] / omega
    # The tail is the previous one translated (by s per axis): same DCM relative to it.
    shift = xi_after[0] - xi_before[0]
    np.testing.assert_allclose(xi_after - xi_before, np.tile(shift, (len(xi_after), 1)),
                               atol=1e-6)
    np.testing.assert_allclose(plan.zmp[ke:] - before.zmp[ke:],
                               np.tile(shift, (len(xi_after), 1)), atol=1e-9)
    # A push sideways moves the next free footholds.
    assert np.abs(plan.footholds_xy - before.footholds_xy)[:, 1].max() > 0.01


def test_warm_start_reuses_the_structure(g1):
    _, receding = _walk(g1, 70.0, 30.0, planner.RecedingSettings(dcm_deadband=0.0))
    rng = np.random.default_rng(0)
    results = _replan_all(receding, rng, (0.005, 0.02))
    assert all(r.solved for r in results)
    reused = [r for r in results if not r.new_structure]
    # The window repeats every step of the steady walk: most re-plans reuse a solver.
    assert len(reused) >= 0.4 * len(results)
    assert receding.stats.structures == len(receding._solvers)
    # Matrices unchanged on a reuse, only the vectors differ.
    k = results[-30].knot
    qp = receding.build(k, receding.plan.com[k], receding.plan.com_velocity[k])
    solver = receding._solvers[qp.key]
    for name in ("H", "A", "C"):
        np.testing.assert_array_equal(getattr(qp, name), getattr(solver.initialized_with, name))
    # The warm start needs fewer iterations than cold solves of the same sequence.
    _, cold = _walk(g1, 70.0, 30.0, planner.RecedingSettings(dcm_deadband=0.0, warm_start=False))
    cold_results = _replan_all(cold, np.random.default_rng(0), (0.005, 0.02))
    assert np.median([r.iterations for r in reused]) < np.median(
        [r.iterations for r in cold_results]
    )
    # (89 re-plans accumulated: warm and cold agree to solver tolerance, 2.5e-5 m)
    np.testing.assert_allclose(cold.plan.com, receding.plan.com, atol=1e-4)


def test_references_stay_continuous_across_a_replan(g1):
    _, receding = _walk(g1, 70.0, 30.0, planner.RecedingSettings(dcm_deadband=0.0, blend=0.2))
    k = 49  # right foot standing, left foot swinging (lift 4.8 s, land 5.2 s)
    t0 = k * receding.dt
    old = receding.reference
    before = old.sample(t0 - 1e-6)
    result = receding.replan(k, old.plan.com[k] + [0.0, 0.01], old.plan.com_velocity[k] + [0, 0.05])
    assert result.solved
    new = result.plan
    after = new.sample(t0 + 1e-6)
    assert np.abs(after.com_position - before.com_position).max() < 1e-5
    assert np.abs(after.com_velocity - before.com_velocity).max() < 1e-4
    for side in Side:
        assert np.abs(after.feet[side].position - before.feet[side].position).max() < 1e-5
        assert np.abs(after.feet[side].velocity - before.feet[side].velocity).max() < 1e-3
    assert Side.LEFT not in after.contacts
    # The new plan moved the swing target; after the blend the reference is the new plan.
    moved = np.abs(new.plan.footholds_xy - old.plan.footholds_xy).max()
    assert moved > 0.01
    late = new.sample(t0 + 0.25)
    np.testing.assert_array_equal(late.com_position, new.plan.sample(t0 + 0.25).com_position)
    # The swing foot lands on the new target.
    land = new.sample(5.2)
    np.testing.assert_allclose(land.feet[Side.LEFT].position[:2], new.plan.footholds_xy[11],
                               atol=1e-9)


def test_settings_are_validated(g1):
    with pytest.raises(planner.PlannerError, match="period"):
        planner.RecedingSettings(period=0.0)
    with pytest.raises(planner.PlannerError, match="dcm_deadband"):
        planner.RecedingSettings(dcm_deadband=-1.0)
    with pytest.raises(planner.PlannerError, match=r"period=0.15 s must be a positive whole"):
        _walk(g1, 70.0, 30.0, planner.RecedingSettings(period=0.15))
    _, receding = _walk(g1, 70.0, 30.0)
    with pytest.raises(planner.PlannerError, match="re-plan knot 1 out of range"):
        receding.build(1, np.zeros(2), np.zeros(2))


def test_an_infeasible_window_falls_back_to_the_largest_feasible_dcm_error(g1):
    # A lateral DCM error of 30 cm at 5.0 s (0.5 m/s): no footholds catch it within the
    # window. Without the fallback the re-plan fails and keeps the reference; with it the
    # window starts from the largest fraction of the error that is feasible.
    settings = dict(dcm_deadband=0.02)
    k0 = 50
    error = np.array([0.0, 0.30])
    results = {}
    for steps in (0, 6):
        offline, receding = _walk(g1, 70.0, 30.0, planner.RecedingSettings(
            fallback_steps=steps, **settings))
        omega = offline.omega
        c = np.array(offline.com[k0])
        cd = np.array(offline.com_velocity[k0]) + omega * error  # the DCM moves by `error`
        results[steps] = (receding.replan(k0, c, cd), receding, offline, c, cd)
    plain, receding0, _, _, _ = results[0]
    assert not plain.solved and plain.fraction == 1.0
    assert receding0.stats.fallbacks == 0
    r, receding, offline, c, cd = results[6]
    assert r.solved and 0.0 < r.fraction < 1.0 and receding.stats.fallbacks == 1
    # The kept window is feasible and starts from the scaled DCM error.
    xi = receding.plan.com[k0] + receding.plan.com_velocity[k0] / offline.omega
    xi_off = offline.com[k0] + offline.com_velocity[k0] / offline.omega
    np.testing.assert_allclose(xi - xi_off, [0.0, r.fraction * (0.30 - 0.02)], atol=1e-6)
    assert r.max_violation <= FEASIBILITY_TOLERANCE
    # Bisection: a fraction 1/64 larger is infeasible.
    _, probe = _walk(g1, 70.0, 30.0, planner.RecedingSettings(**settings))
    larger = 0.02 + (r.fraction + 1.0 / 64) * (0.30 - 0.02)
    cd2 = np.array(offline.com_velocity[k0]) + offline.omega * np.array([0.0, larger])
    assert not probe.replan(k0, c, cd2).solved
    # The footholds moved towards the error (to the left, +y).
    assert (receding.plan.footholds_xy[:, 1] - offline.footholds_xy[:, 1]).max() > 0.02


def test_fallback_steps_must_be_a_whole_number():
    with pytest.raises(planner.PlannerError, match="fallback_steps"):
        planner.RecedingSettings(fallback_steps=-1)
    with pytest.raises(planner.PlannerError, match="fallback_steps"):
        planner.RecedingSettings(fallback_steps=2.5)


def test_a_known_force_enters_the_windows_dynamics(g1):
    # A sideways push known to the re-planner (15 N for 1 s from knot k, as the ZMP shift
    # d = f / (m ω²) it is for the LIPM): the window's CoM follows c̈ = ω² (c − z + d)
    # exactly, its ZMP stays in the soles, and the free footholds move with the push.
    offline, receding = _walk(g1, 70.0, 30.0, planner.RecedingSettings(dcm_deadband=0.0))
    k, omega, dt = 40, receding.problem.omega, receding.dt
    d = np.zeros((receding.n + 1, 2))
    d[k : k + round(1.0 / dt), 1] = 15.0 / (g1.mass * omega**2)
    result = receding.replan(k, offline.com[k], offline.com_velocity[k], disturbance=d)
    assert result.solved and result.max_violation <= FEASIBILITY_TOLERANCE
    plan = receding.plan
    from planner._lipm import interpolate

    for j in range(k, k + result.window):
        ze, ze1 = plan.zmp[j] - d[j], plan.zmp[j + 1] - d[j + 1]
        c, cd, _, _ = interpolate(omega, plan.com[j], plan.com_velocity[j], ze, (ze1 - ze) / dt, dt)
        np.testing.assert_allclose(c, plan.com[j + 1], atol=1e-7)
        np.testing.assert_allclose(cd, plan.com_velocity[j + 1], atol=1e-7)
    excess = np.abs(plan.zmp[k + 1 :] - plan.zmp_reference[k + 1 :]) - offline.zmp_half_extents
    assert excess.max() <= 1e-5
    moved = (plan.footholds_xy - offline.footholds_xy)[:, 1]
    assert moved.max() > 0.02 and moved.min() > -1e-9  # towards the push (+y), by cm
    # Zero force is no force: the same plan as without the argument.
    _, again = _walk(g1, 70.0, 30.0, planner.RecedingSettings(dcm_deadband=0.0))
    again.replan(k, offline.com[k], offline.com_velocity[k], disturbance=np.zeros_like(d))
    _, plain = _walk(g1, 70.0, 30.0, planner.RecedingSettings(dcm_deadband=0.0))
    plain.replan(k, offline.com[k], offline.com_velocity[k])
    np.testing.assert_array_equal(again.plan.com, plain.plan.com)
    with pytest.raises(planner.PlannerError, match=r"shape \(\d+, 2\).*got shape \(3, 2\)"):
        plain.replan(k + 2, offline.com[k + 2], offline.com_velocity[k + 2], disturbance=d[:3])
