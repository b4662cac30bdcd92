"""The whole-body MPC closing the loop on G1 in PyBullet: standing under a push, stepping
in place, the solver-failure fallback, settings validation, and the ``walk`` command."""

import dataclasses
import json

import numpy as np
import pytest

import planner
import robots
import sim
import tune.cli
import wbc
import wbc._mpc

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")

#: α = 1, β = γ = 0: the plan the MPC steps in place on (β = 70 falls at t ≈ 1.5 s).
WEIGHTS = planner.Weights.uniform(alpha=1.0)
_REAL = wbc._mpc.solve


@pytest.fixture(scope="module")
def g1():
    return robots.load("g1")


def _standing_gait(seconds: float) -> planner.Gait:
    """Double support for ``seconds`` + 0.5 s before the single step a Gait must have."""
    return planner.Gait(velocity=0.0, initial_double_support=seconds + 0.5,
                        duration=seconds + 1.4, t_start_walk=0.0, t_stop_walk=0.0)


def _planned_com(plan, t):
    return np.array([plan.sample(float(s)).com_position for s in t])


def _episode(robot, plan, duration, pushes=(), backend="pybullet"):
    mpc = wbc.MPC(robot, plan)
    with sim.make_backend(backend, robot) as b:
        ep = sim.run_episode(b, mpc, duration=duration, pushes=pushes)
    return mpc, ep


@pytest.mark.slow
def test_stands_5_s_under_a_sideways_push(g1):
    plan = planner.plan(g1, _standing_gait(5.0), WEIGHTS)
    push = sim.Push(force=(0.0, 30.0, 0.0), start=1.0, duration=0.2)
    mpc, ep = _episode(g1, plan, 5.0, pushes=[push])
    assert not ep.fell, ep.summary()
    assert ep.duration == pytest.approx(5.0)
    assert abs(ep.base_height[-1] - g1.q_standing[2]) < 0.03
    err = np.linalg.norm(ep.com - _planned_com(plan, ep.t), axis=1)
    assert err[-1] < 0.03 and err.max() < 0.03  # measured: 0.2 mm at the end, 2.7 mm max
    # The push did move the robot: the CoM left the plan by more than a millimetre.
    after = (ep.t > 1.0) & (ep.t < 2.0)
    assert err[after].max() > 1e-3
    assert mpc.stats.failures == 0 and mpc.stats.solves >= 240


@pytest.mark.slow
def test_steps_in_place_5_s(g1):
    gait = planner.Gait(velocity=0.0, duration=5.5, t_start_walk=0.0, t_stop_walk=0.0)
    plan = planner.plan(g1, gait, WEIGHTS)
    assert plan.schedule.steps >= 8
    mpc, ep = _episode(g1, plan, 5.0)
    assert not ep.fell, ep.summary()
    # Each foot is lifted at least 3 cm at some point (plan: 5 cm apex).
    lift = ep.foot_position[:, :, 2].max(axis=0) - ep.foot_position[0, :, 2]
    assert np.all(lift > 0.03), lift
    # Both feet leave the ground (no stance force) at some point.
    assert np.all((~ep.foot_contact).any(axis=0))
    assert mpc.stats.solves >= 240
    # CoM tracking bound: 2 cm (measured 3.5 mm max).
    err = np.linalg.norm(ep.com - _planned_com(plan, ep.t), axis=1)
    assert err.max() < 0.02, err.max()


class _FailingTicks:
    """Wraps the MPC: every solve (retries included) during the ticks in ``ticks`` (ms) fails,
    in turn by raising LinAlgError (first), by returning NaN controls (a diverged solve) and
    by returning a finite cost with NaN feedback gains (a rollout that blew up)."""

    def __init__(self, mpc, ticks):
        self.mpc, self.ticks, self.failing, self.failed_ticks = mpc, set(ticks), None, []

    def solve(self, real):
        def fake(*args, **kwargs):
            if self.failing is None:
                return real(*args, **kwargs)
            if self.failing % 3 == 1:
                raise np.linalg.LinAlgError("injected failure")
            result = real(*args, **kwargs)
            if self.failing % 3 == 2:
                return dataclasses.replace(result, cost=float("nan"), us=result.us * np.nan)
            # A blown-up rollout seen on G1: a finite (huge) cost with NaN gains.
            return dataclasses.replace(result, cost=7e267, K=result.K * np.nan)

        return fake

    def set_dt(self, dt):
        self.mpc.set_dt(dt)

    def reset(self, t, q, v):
        self.mpc.reset(t, q, v)

    def __call__(self, t, q, v):
        tick = round(t * 1e3)
        self.failing = len(self.failed_ticks) + 1 if tick in self.ticks else None
        before = self.mpc.result
        tau = self.mpc(t, q, v)
        if self.failing is not None:
            assert self.mpc.result is before  # the previous policy stays
            self.failed_ticks.append(tick)
        self.failing = None
        return tau


def test_solver_failure_keeps_the_previous_policy(g1, monkeypatch):
    plan = planner.plan(g1, _standing_gait(1.0), WEIGHTS)
    # One failing tick by hand: the re-solve at 80 ms raises in every retry.
    mpc = wbc.MPC(g1, plan)
    wrapper = _FailingTicks(mpc, ticks=[80])
    monkeypatch.setattr(wbc._mpc, "solve", wrapper.solve(_REAL))
    q, v = g1.q_standing.copy(), np.zeros(g1.nv)
    wrapper.set_dt(1e-3)
    wrapper.reset(0.0, q, v)
    for tick in range(1, 80):  # re-solves at 20, 40, 60 ms succeed
        wrapper(tick * 1e-3, q, v)
    solves = mpc.stats.solves
    tau_prev = wrapper(0.079, q, v)
    tau = wrapper(0.080, q, v)
    assert wrapper.failed_ticks == [80] and mpc.stats.failures == 1
    assert mpc.stats.solves == solves  # no solve returned
    # The previous policy, evaluated 1 ms further along its trajectory.
    assert np.all(np.isfinite(tau)) and np.abs(tau - tau_prev).max() < 5.0
    # The next re-solve (100 ms) succeeds again and replaces the policy.
    for tick in range(81, 101):
        wrapper(tick * 1e-3, q, v)
    assert mpc.stats.solves > solves and mpc.stats.failures == 1

    # A closed-loop second with 9 failed re-solves (every 100 ms) does not fall.
    mpc = wbc.MPC(g1, plan)
    wrapper = _FailingTicks(mpc, ticks=range(100, 1000, 100))
    monkeypatch.setattr(wbc._mpc, "solve", wrapper.solve(_REAL))
    with sim.make_backend("pybullet", g1) as b:
        ep = sim.run_episode(b, wrapper, duration=1.0)
    assert not ep.fell, ep.summary()
    assert wrapper.failed_ticks == list(range(100, 1000, 100))
    assert mpc.stats.failures == 9


def test_numerical_failure_outside_the_solver_is_a_counted_failed_resolve(g1, monkeypatch):
    # Seen with horizon = 0.8: "SVD did not converge" in the quasi-static torques of a
    # knot whose contacts changed under the shift, before any solve, escaped run_episode.
    # Any numerical error of a re-solve is a failed re-solve: the previous policy stays,
    # and the counters say how many failed and how many in a row at most.
    plan = planner.plan(g1, _standing_gait(1.0), WEIGHTS)
    mpc = wbc.MPC(g1, plan)
    real = mpc._update_references
    broken = {40, 60, 80, 140}  # ms: three re-solves in a row, then one alone

    def update(t, q):
        if round(t * 1e3) in broken:
            raise np.linalg.LinAlgError("SVD did not converge")
        return real(t, q)

    monkeypatch.setattr(mpc, "_update_references", update)
    q, v = g1.q_standing.copy(), np.zeros(g1.nv)
    mpc.set_dt(1e-3)
    mpc.reset(0.0, q, v)
    taus = [mpc(tick * 1e-3, q, v) for tick in range(1, 201)]
    assert all(np.all(np.isfinite(tau)) for tau in taus)
    assert mpc.stats.failures == 4
    assert mpc.stats.longest_failure_run == 3
    assert mpc.stats.failure_run == 0  # the re-solves after 140 ms succeeded


def test_a_long_horizon_starts_from_the_held_state(g1):
    # With horizon = 0.8 s (40 knots) the open-loop rollout of the quasi-static torques
    # that starts the first solve diverges to NaN, and every re-solve after it failed
    # (the "SVD did not converge" of the issue). The first solve then starts again
    # from the measured state held at every knot as shooting nodes.
    plan = planner.plan(g1, _standing_gait(1.0), WEIGHTS)
    mpc = wbc.MPC(g1, plan, wbc.MPCSettings(horizon=0.8))
    q, v = g1.q_standing.copy(), np.zeros(g1.nv)
    mpc.set_dt(1e-3)
    mpc.reset(0.0, q, v)
    assert np.isfinite(mpc.result.cost) and mpc.result.gap < 1e-6
    taus = [mpc(tick * 1e-3, q, v) for tick in range(1, 101)]
    assert all(np.all(np.isfinite(tau)) for tau in taus)
    assert mpc.stats.failures == 0


@pytest.mark.parametrize(("single", "double"), [(0.35, 0.05), (0.3, 0.1)])
def test_a_long_horizon_on_a_quick_cadence_starts_from_the_better_first_solve(
    g1, single, double
):
    # Stepping in place (2 s) with a 0.8 s horizon, the open-loop rollout of the
    # quasi-static torques ends at a finite cost of 2.5e301 from which no step descends
    # (0.35 + 0.05 s steps), or at 5.6e5 after its 20 iterations (0.3 + 0.1 s); that
    # first solve was kept, the re-solves from it failed (30 in a row) and G1 fell at
    # 0.61 s while standing. The held-state start is tried too and kept when it costs
    # at most half (here about 4).
    gait = planner.Gait(velocity=1.0, step_duration=single, double_support=double, dt=0.05,
                        duration=2.0, t_start_walk=2.0, t_stop_walk=2.0)
    plan = planner.plan(g1, gait, planner.Weights.uniform(1.0, 0.0, 0.0))
    settings = wbc.MPCSettings(horizon=0.8, multiple_shooting=True, iterations=3)
    mpc = wbc.MPC(g1, plan, settings)
    with sim.make_backend("pybullet", g1) as b:  # its state at rest, as a walk starts
        b.reset(g1.q_standing, None)
        q, v = b.state()
    mpc.set_dt(1e-3)
    mpc.reset(0.0, q, v)
    assert mpc.result.cost < 1e3
    taus = [mpc(tick * 1e-3, q, v) for tick in range(1, 61)]
    assert all(np.all(np.isfinite(tau)) for tau in taus)
    assert mpc.stats.failures == 0


def test_a_stranded_multiple_shooting_resolve_is_counted(g1, monkeypatch):
    # A multiple-shooting solve that accepts no step returns the warm start's nodes: its
    # first state is not the measured one (at 1.0 m/s it stayed 0.3 rad and 4-16 rad/s
    # away for half a second before the fall, no failure counted). It is kept, as
    # before, and counted in `stranded`.
    plan = planner.plan(g1, _standing_gait(1.0), WEIGHTS)
    mpc = wbc.MPC(g1, plan, wbc.MPCSettings(multiple_shooting=True, iterations=1))

    def stuck(problem, xs_init=None, us_init=None, settings=None, **kw):
        if settings is not None and settings.multiple_shooting and hasattr(xs_init, "K"):
            settings = dataclasses.replace(settings, max_iterations=0)  # no step taken
        return _REAL(problem, xs_init, us_init, settings, **kw)

    q, v = g1.q_standing.copy(), np.zeros(g1.nv)
    mpc.set_dt(1e-3)
    mpc.reset(0.0, q, v)
    for tick in range(1, 40):
        mpc(tick * 1e-3, q, v)
    assert mpc.stats.stranded == 0
    monkeypatch.setattr(wbc._mpc, "solve", stuck)
    pushed = v.copy()
    pushed[6:] += 0.5  # the measured state is not the shifted prediction's
    mpc(0.040, q, pushed)
    assert mpc.stats.stranded == 1 and mpc.stats.failures == 0
    assert not np.array_equal(mpc.result.xs[0], mpc.problem.x0)
    mpc(0.041, q, pushed)  # a policy step between re-solves still works
    assert mpc.stats.stranded == 1


@pytest.mark.parametrize("hold_tail", [False, True])
def test_multiple_shooting_mpc_stands_and_steps(g1, hold_tail):
    # The FDDP warm start in the loop: standing, then one step, in PyBullet; no failed
    # re-solve (a multiple-shooting re-solve cannot diverge on its warm start).
    plan = planner.plan(g1, _standing_gait(0.5), WEIGHTS)
    settings = wbc.MPCSettings(multiple_shooting=True, iterations=2, hold_tail=hold_tail)
    mpc = wbc.MPC(g1, plan, settings)
    with sim.make_backend("pybullet", g1) as b:
        ep = sim.run_episode(b, mpc, duration=1.9)
    assert not ep.fell, ep.summary()
    assert mpc.stats.failures == 0 and mpc.stats.longest_failure_run == 0
    assert mpc.result.gap < 1e-2


def test_the_held_tail_holds_each_appended_knot_and_rolls_its_node_out(g1):
    # ``hold_tail``: a knot the shift appends starts from the torques that hold its node
    # still on its contacts, and the node after it is that knot's rollout, so the warm
    # start has no gap there (repeated, G1's 1.0 m/s walk had a median largest gap of
    # 6.3 at the last knot); the knots before it are the shifted solution's.
    plan = planner.plan(g1, _standing_gait(0.5), WEIGHTS)
    mpc = wbc.MPC(g1, plan, wbc.MPCSettings(multiple_shooting=True, iterations=2,
                                              hold_tail=True))
    mpc.set_dt(1e-3)
    mpc.reset(0.0, g1.q_standing.copy(), np.zeros(g1.nv))
    n = mpc.settings.knots
    warm = wbc.shift(mpc.result, 2)
    mpc._hold_tail(warm, 2)
    np.testing.assert_array_equal(warm.xs[: n - 1], mpc.result.xs[2:])
    for k in (n - 2, n - 1):
        stage = mpc._stages[k]
        np.testing.assert_allclose(
            warm.us[k], mpc.dynamics.quasi_static(warm.xs[k], stage.contacts), atol=1e-9
        )
        assert not warm.K[k].any()
        data = stage.create_data()
        stage.calc(data, warm.xs[k], np.clip(warm.us[k], stage.u_lower, stage.u_upper))
        np.testing.assert_array_equal(data.xnext, warm.xs[k + 1])
    # Held torques keep the standing robot still: the rolled-out velocities stay small.
    assert np.abs(warm.xs[n, g1.nq:]).max() < 0.5


def test_the_multiplier_step_reads_the_solvers_own_evaluation(g1):
    # After a re-solve the solver's stage data hold its evaluation of the solution
    # (`Result.evaluated`): the augmented Lagrangian's multiplier step reads the
    # residuals there instead of evaluating every knot again (a tenth of G1's 1.0 m/s
    # wall time). The same multipliers and torques as evaluating again, to the bit.
    plan = planner.plan(g1, _standing_gait(0.5), WEIGHTS)
    settings = wbc.MPCSettings(multiple_shooting=True, iterations=2, hold_tail=True,
                               contact_constraints="augmented_lagrangian")
    reading, evaluating = wbc.MPC(g1, plan, settings), wbc.MPC(g1, plan, settings)
    solve = evaluating._solve

    def solve_and_forget(*args):
        result = solve(*args)
        evaluating._last_solved = None  # the step then evaluates the knots again
        return result

    evaluating._solve = solve_and_forget
    rng = np.random.default_rng(0)
    fresh = 0
    for mpc in (reading, evaluating):
        mpc.set_dt(1e-3)
    for tick in range(0, 120):
        q = g1.q_standing.copy()
        q[7:] += 0.01 * rng.standard_normal(g1.nq - 7)
        v = 0.05 * rng.standard_normal(g1.nv)
        taus = [mpc(tick * 1e-3, q, v) for mpc in (reading, evaluating)]
        np.testing.assert_array_equal(taus[0], taus[1])
        fresh += reading.result.evaluated and reading.result is reading._last_solved
    for ka, kb in zip(reading._knots, evaluating._knots, strict=True):
        for (a, _, _), (b, _, _) in zip(ka.multipliers, kb.multipliers, strict=True):
            np.testing.assert_array_equal(a.shift, b.shift)
    assert fresh >= 5
    assert any(a.shift.any() for k in reading._knots for a, _, _ in k.multipliers)


def _predicted_violation(mpc, knots=(0, 1)):
    """The largest contact-wrench inequality of the MPC's current prediction at ``knots``
    (N or N m; <= 0 when every stance wrench is feasible)."""
    worst = -np.inf
    r = mpc.result
    for k in knots:
        stage = mpc._stages[k]
        data = stage.create_data()
        stage.calc(data, r.xs[k], r.us[k])
        for side in stage.contacts.sides:
            i = stage.costs.terms.index(stage.costs[f"{side.value}_wrench"])
            worst = max(worst, float(data.costs.r[i].max()))
    return worst


@pytest.mark.slow
def test_augmented_lagrangian_keeps_the_predicted_wrenches_feasible(g1):
    # The first steps of the 0.5 m/s walk with the same weight (ρ = 1): the largest
    # contact-wrench inequality over the prediction's knots, per re-solve. Measured
    # (N, N m): median 0.041 with the penalty, 0.0038 with the augmented Lagrangian;
    # 99th percentile 31 and 22 (the touch-down knots at the end of the horizon).
    gait = planner.Gait(velocity=0.5, duration=4.5, t_start_walk=1.0, t_stop_walk=3.0,
                        velocity_ramp=1.0)
    plan = planner.plan(g1, gait, WEIGHTS)
    worst = {}
    for mode in ("penalty", "augmented_lagrangian"):
        settings = wbc.MPCSettings(multiple_shooting=True, iterations=3,
                                   contact_constraints=mode)
        mpc = wbc.MPC(g1, plan, settings)
        violations = []
        replan = mpc._replan

        def record(t, q, v, mpc=mpc, replan=replan, violations=violations):
            replan(t, q, v)
            violations.append(_predicted_violation(mpc, range(mpc.settings.knots)))

        mpc._replan = record
        with sim.make_backend("pybullet", g1) as b:
            ep = sim.run_episode(b, mpc, duration=2.6)
        assert not ep.fell, (mode, ep.summary())
        worst[mode] = np.percentile(violations, [50, 99])
    assert worst["augmented_lagrangian"][0] < 0.25 * worst["penalty"][0], worst
    assert worst["augmented_lagrangian"][1] < worst["penalty"][1], worst


def test_a_knot_on_a_contact_switch_has_the_same_contacts_in_every_resolve(g1):
    # Every re-solve asks the plan for its knots at t + k knot_dt. Unrounded, the re-solve
    # at 4.68 s asked for knot 1 at 4.68 + 0.02 = 4.699999999999999 s (still before
    # a phase switch at 4.7 s) and the one at 4.7 s for knot 0 at 4.7 s (after it): a
    # knot on a switch could change contacts under the warm start, lose its torques,
    # gains and multipliers, and be the knot applied next.
    gait = planner.Gait(velocity=0.5, duration=4.5, t_start_walk=1.0, t_stop_walk=3.0)
    plan = planner.plan(g1, gait, WEIGHTS)
    mpc = wbc.MPC(g1, plan, wbc.MPCSettings(horizon=0.2))
    dt = mpc.settings.knot_dt
    switches = sorted({round(t, 9) for fs in plan.footsteps for t in (fs.t_start, fs.t_end)})
    switches = [t for t in switches if 0.5 < t < 3.5]
    assert len(switches) >= 4
    q = np.asarray(mpc.robot.q_standing)
    seen = {}
    checked = 0
    for j in range(round(0.5 / dt), round(3.5 / dt)):
        t = j * dt  # the episode's clock: step count times the step
        mpc._update_references(t, q)
        for k, stage in enumerate(mpc._stages[:-1]):
            at = round(t + k * dt, 6)
            sides = stage.contacts.sides
            if at in seen:
                assert seen[at] == sides, (t, k, at, seen[at], sides)
                checked += at in switches
            seen[at] = sides
    assert checked >= 4 * (mpc.settings.knots - 1)  # every switch knot seen again


def test_two_feedback_taps_cancel_a_period_two_oscillation_of_the_measured_state(g1):
    # At 1.0 m/s the feedback on a double support's stiff contacts chattered at the
    # simulator's rate (period 2 ms). Fed a measured velocity that alternates from one
    # call to the next, the policy's torques alternate with one tap and not with two.
    gait = planner.Gait(velocity=0.5, duration=4.5, t_start_walk=1.0, t_stop_walk=3.0)
    plan = planner.plan(g1, gait, WEIGHTS)
    q = np.asarray(g1.q_standing)
    wobble = np.zeros(g1.nv)
    wobble[6:] = 0.05  # [rad/s] on every joint
    swings = {}
    for taps in (1, 2):
        mpc = wbc.MPC(g1, plan, wbc.MPCSettings(horizon=0.2, feedback_taps=taps))
        mpc.reset(0.0, q, np.zeros(g1.nv))
        # Ten simulator steps inside the first re-solve period (no new solve); the
        # first fills the taps. The locked arms' PD is not the policy's.
        taus = np.array([mpc(1e-3 * i, q, (-1) ** i * wobble) for i in range(1, 11)])
        taus = taus[:, mpc._keep]
        swings[taps] = np.abs(np.diff(taus[1:], 2, axis=0)).max()
    assert swings[1] > 1.0, swings  # [N m]: the gains do act on the wobble
    assert swings[2] < 1e-3 * swings[1], swings


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"feedback_taps": 0}, "feedback_taps"),
        ({"horizon": -0.4}, "horizon"),
        ({"knot_dt": 0.0}, "knot_dt"),
        ({"horizon": 0.41}, "horizon"),
        ({"replan_period": 0.04}, "replan_period"),
        ({"iterations": 0}, "iterations"),
        ({"initial_iterations": 2.5}, "initial_iterations"),
        ({"max_solve_time": -1.0}, "max_solve_time"),
        ({"touchdown_height": 0}, "touchdown_height"),
        ({"contact_constraints": "barrier"}, "contact_constraints"),
        ({"multiplier_cap": 0.0}, "multiplier_cap"),
        ({"contact_anchor": "ground"}, "contact_anchor"),
        ({"posture_weights": (1.0, -1.0)}, "posture_weights"),
        ({"hold_tail": True}, "hold_tail"),
    ],
)
def test_settings_validation_names_the_field(kwargs, field):
    with pytest.raises(wbc.WBCError, match=field):
        wbc.MPCSettings(**kwargs)
    assert issubclass(wbc.WBCError, ValueError)


def test_walk_command_writes_log_figures_and_json(tmp_path, capsys):
    out = tmp_path / "walk"
    code = tune.cli.main([
        "walk", "--velocity", "0", "--duration", "1.5", "--push", "0,20,0@0.5:0.1",
        "--friction", "0.8", "--beta", "0", "--iterations", "2", "--out", str(out), "--json",
    ])
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    for key in ("fell", "fall_time", "tracking", "final_com_height", "wall_s", "cost",
                "realtime_factor", "wall_per_sim_s", "sim_wall_s"):
        assert key in result
    assert result["realtime_factor"] == pytest.approx(1.5 / result["wall_s"])
    assert result["wall_per_sim_s"] == pytest.approx(result["wall_s"] / 1.5)
    assert 0 < result["sim_s"] == result["sim_wall_s"] < result["wall_s"]
    assert result["fell"] is False and result["fall_time"] is None
    assert result["mpc"]["iterations_per_solve"] == 2
    assert result["mpc"]["iterations"] > 1.5 * result["mpc"]["solves"]
    assert result["friction"] == 0.8 and result["pushes"][0]["force"] == [0.0, 20.0, 0.0]
    # The summary puts the push next to what the plan could take in the LIPM.
    cap = result["pushes"][0]["lipm_capacity"]
    plan = planner.Plan.from_json((out / "plan.json").read_text())
    ref = planner.push_capacity(plan, robots.load("g1").mass, start=0.5, duration=0.1)
    assert cap["horizontal_force"] == 20.0
    assert cap["force_fixed"] == pytest.approx(ref.force, rel=1e-9)
    assert cap["force_fixed"] > 20.0
    assert cap["force_adapted"] >= cap["force_fixed"]
    assert 0.0 <= result["tracking"] < 0.05  # v_des = 0: only the sway
    assert abs(result["final_com_height"] - 0.68) < 0.03
    for name in ("episode.npz", "plan.json", "summary.json", "com_velocity.png",
                 "footsteps.png", "rcof.png"):
        assert (out / name).stat().st_size > 0, name
    ep = sim.Episode.load(out / "episode.npz")
    assert ep.duration == pytest.approx(1.5) and not ep.fell
    assert json.loads((out / "summary.json").read_text())["tracking"] == result["tracking"]


@pytest.mark.parametrize(
    ("args", "bad"),
    [
        (["--push", "0,60@4.9:0.2"], "0,60@4.9:0.2"),
        (["--push", "0,60,0@4.9"], "0,60,0@4.9"),
        (["--push", "0,60,0@4.9:0"], "0,60,0@4.9:0"),
        (["--friction", "-0.1"], "-0.1"),
        (["--sim", "gazebo"], "gazebo"),
        (["--robot", "atlas"], "atlas"),
        (["--iterations", "0"], "--iterations 0"),
        (["--joint-limits", "-1"], "--joint-limits -1"),
        (["--push", "0,60,0@9:0.2", "--duration", "4"], "--push 0,60,0@9:0.2"),
        (["--t-start", "5", "--duration", "4"], "--t-start 5"),
        (["--t-stop", "1", "--t-start", "2"], "--t-stop 1"),
        (["--step-duration", "0.333"], "--step-duration 0.333"),
        (["--double-support", "-0.1"], "--double-support -0.1"),
        (["--lift-height", "0"], "--lift-height 0"),
        (["--angular-momentum", "-1"], "--angular-momentum -1"),
        (["--angular-momentum-x", "-1"], "--angular-momentum-x -1"),
        (["--foot-vertical", "nan"], "--foot-vertical nan"),
        (["--foot-velocity", "-1"], "--foot-velocity -1"),
        (["--foot-vertical-velocity", "inf"], "--foot-vertical-velocity inf"),
        (["--horizon", "0.33"], "horizon=0.33 s"),
        (["--torsion-friction", "-1"], "--torsion-friction -1"),
        (["--contact-friction", "0"], "--contact-friction 0"),
        (["--locked-gains", "500"], "--locked-gains '500'"),
        (["--locked-gains", "500,-1"], "--locked-gains '500,-1'"),
    ],
)
def test_walk_command_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, args, bad):
    out = tmp_path / "walk"
    assert tune.cli.main(["walk", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and bad in err
    if "--sim" in args:
        assert "pybullet" in err and "mujoco" in err
    if "--robot" in args:
        assert "g1" in err
    assert not out.exists()


def test_bench_mpc_json_splits_the_time_and_has_a_reference(capsys):
    code = tune.cli.main(["bench", "mpc", "--json", "--duration", "1.5", "--velocity", "0"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["fell"] is False and out["repeat"] == 1
    assert out["solver_s"] > out["linearization_s"] > 0 and out["sim_s"] > 0
    assert out["wall_per_sim_s"] == pytest.approx(out["wall_s"] / out["simulated_s"])
    assert out["realtime_factor"] == pytest.approx(out["simulated_s"] / out["wall_s"])
    assert out["sim_s"] < out["wall_s"] - out["solver_s"]
    # The PD loop on the same simulator is cheaper than the MPC loop on it.
    assert 0 < out["reference_wall_per_sim_s"] < out["wall_per_sim_s"]
    assert out["wall_over_reference"] == pytest.approx(
        out["wall_per_sim_s"] / out["reference_wall_per_sim_s"]
    )
    # The deprecated names repeat the wall-per-simulated-second figures.
    assert (out["rtf"], out["reference_rtf"]) == (
        out["wall_per_sim_s"], out["reference_wall_per_sim_s"]
    )


@pytest.mark.parametrize(("args", "named"), [
    (["--repeat", "0"], "--repeat"), (["--iterations", "0"], "--iterations"),
    (["--duration", "0"], "--duration"), (["--hold-tail"], "--hold-tail"),
    (["--scenario", "s1-nominal", "--beta", "3"], "--beta"),
    (["--scenario", "s1-nominal", "--hold-tail"], "--hold-tail"),
    (["--scenario", "s9-nowhere"], "s9-nowhere"),
])
def test_bench_mpc_bad_input_exits_2(capsys, args, named):
    assert tune.cli.main(["bench", "mpc", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and named in err


def test_bench_mpc_walks_a_scenario_on_its_own_setup(capsys):
    # ``--scenario s1-nominal``: the presets' 1.0 m/s walk (G1 crouched, the unweighted
    # plan, the paper-speed MPC), timed like any walk; its first second here.
    code = tune.cli.main(["bench", "mpc", "--json", "--scenario", "s1-nominal",
                          "--duration", "1.0"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["scenario"], out["robot"], out["velocity"]) == ("s1-nominal", "g1-crouched", 1.0)
    assert out["fell"] is False and out["simulated_s"] == pytest.approx(1.0)
    assert (out["mpc"]["iterations"], out["mpc"]["horizon"], out["mpc"]["hold_tail"],
            out["knots"]) == (2, 0.6, True, 30)


def test_posture_weights_are_a_setting_checked_against_the_model(g1):
    plan = planner.plan(g1, _standing_gait(0.5), WEIGHTS)
    with pytest.raises(wbc.WBCError, match="posture_weights must have 2 nv"):
        wbc.MPC(g1, plan, wbc.MPCSettings(posture_weights=(1.0,) * 5))
    mpc = wbc.MPC(g1, plan)
    nv = mpc.robot.nv
    w = tuple(float(i % 3) for i in range(2 * nv))
    custom = wbc.MPC(g1, plan, wbc.MPCSettings(posture_weights=w))
    np.testing.assert_array_equal(custom._knots[0].costs["state"].activation.w, w)


def test_cadence_options_set_the_gait_and_its_sample_time():
    import argparse

    from tune.cli._args import gait_from_args

    def gait(**cadence):
        args = argparse.Namespace(velocity=0.6, duration=10.0, t_start=None, t_stop=None,
                                  velocity_ramp=1.0, step_duration=None, double_support=None,
                                  lift_height=None)
        vars(args).update(cadence)
        return gait_from_args(args)

    assert (gait().step_duration, gait().double_support, gait().dt) == (0.4, 0.1, 0.1)
    g = gait(step_duration=0.35, double_support=0.05)
    assert (g.step_duration, g.double_support, g.dt) == (0.35, 0.05, 0.05)
    assert gait(step_duration=0.3).dt == 0.1
    assert gait(step_duration=0.32, double_support=0.08).dt == 0.01
    assert gait(lift_height=0.03).lift_height == 0.03


def test_mpc_options_and_the_crouched_robot_file_reach_the_controller():
    # The command line of the crouched 1.0 m/s walks (README, Status): the robot file,
    # the horizon and the weights reach the MPC, over the crouched robot's own defaults.
    import argparse

    import robots
    from tune.cli._args import add_mpc_arguments, mpc_settings_from_args

    crouched = robots.load(str(robots.EXAMPLES_DIR / "g1_crouched.toml"))
    g1 = robots.load("g1")
    assert crouched.com_height == pytest.approx(0.614, abs=1e-3)
    assert crouched.mass == g1.mass and crouched.nq == g1.nq
    p = argparse.ArgumentParser()
    add_mpc_arguments(p)
    args = p.parse_args(["--horizon", "0.8", "--joint-limits", "1e4", "--angular-momentum", "3",
                         "--multiple-shooting", "--iterations", "5", "--torsion-friction",
                         "0.5", "--locked-gains", "500,10", "--contact-friction", "0.15",
                         "--angular-momentum-x", "10", "--foot-vertical", "100",
                         "--foot-velocity", "20", "--foot-vertical-velocity", "90"])
    settings = mpc_settings_from_args(args)
    assert (settings.horizon, settings.knots, settings.iterations) == (0.8, 40, 5)
    assert (settings.locked_kp, settings.locked_kd) == (500.0, 10.0)
    weights = settings.resolve_weights(crouched)
    assert (weights.joint_limits, weights.angular_momentum) == (1e4, 3.0)
    assert (weights.angular_momentum_x, weights.foot_vertical) == (10.0, 100.0)
    assert (weights.foot_velocity, weights.foot_vertical_velocity) == (20.0, 90.0)
    assert weights.torsion_friction == 0.5
    assert weights.friction == 0.15
    assert weights.com == wbc.default_weights(crouched).com


def _mass_matrix(robot) -> np.ndarray:
    import pinocchio as pin

    m = pin.crba(robot.model, robot.model.createData(), robot.q_standing)
    return np.triu(m) + np.triu(m, 1).T


def _locked_step_radius(mpc, implicit=True) -> float:
    """Spectral radius of the locked joints' PD under semi-implicit 1 ms Euler steps, the
    rest of the robot held: tau = F (-Kp x - Kd v), v' = v + dt M^-1 tau, x' = x + dt v'
    (F: the MPC's implicit-damping matrix, or I)."""
    minv = np.linalg.inv(_mass_matrix(mpc.full_robot))[np.ix_(mpc._lv, mpc._lv)]
    dt, eye = 1e-3, np.eye(len(mpc._lv))
    f = mpc._pd_filter if implicit and mpc._pd_filter is not None else eye
    b = dt * minv @ f
    ax, av = -b @ np.diag(mpc._kp), eye - b @ np.diag(mpc._kd)
    step = np.block([[eye + dt * ax, dt * av], [ax, av]])
    return float(np.abs(np.linalg.eigvals(step)).max())


@pytest.mark.parametrize(("name", "gains", "implicit"), [
    ("g1_crouched", (500.0, 10.0), True),  # the 1.0 m/s walk's arms
    ("talos", (500.0, 10.0), True),
    ("g1", (40.0, 1.0), False),  # the defaults stay as measured
    ("talos", (40.0, 1.0), False),
])
def test_the_locked_arms_pd_is_stable_at_the_simulator_rate(name, gains, implicit):
    # The explicit PD of G1's arms at kd = 10 has a step radius of 2.3 (Talos 1.2): they
    # buzzed at 500 Hz against their torque limits. Computed against the velocity it
    # causes it contracts, with the same gains; the defaults stay explicit.
    path = robots.EXAMPLES_DIR / "g1_crouched.toml" if name == "g1_crouched" else name
    robot = robots.load(path)
    plan = planner.plan(robot, planner.Gait(velocity=0.5), WEIGHTS)
    kp, kd = gains
    mpc = wbc.MPC(robot, plan, wbc.MPCSettings(locked_kp=kp, locked_kd=kd))
    assert (mpc._pd_filter is not None) == implicit
    assert _locked_step_radius(mpc) < 1.0
    if implicit:
        assert _locked_step_radius(mpc, implicit=False) > 1.1
        assert mpc._kd.max() == kd  # the gains themselves are kept
