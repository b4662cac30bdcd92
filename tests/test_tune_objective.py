"""J(δ) (paper eq. 2) as a pure function, the seeds, and the BO adapter."""

import numpy as np
import pytest

import tune
from tune import walk_cost


def _v_des(ts):
    ts = np.atleast_1d(ts)
    out = np.zeros((ts.size, 2))
    out[:, 0] = np.where((ts >= 1.0) & (ts < 3.0), 0.5, 0.0)
    return out


T = np.arange(0, 4.0, 1e-3)
KW = dict(duration=4.0, h_des=0.68, lambda_=1000.0, threshold=0.1)


def test_perfect_tracking_costs_nothing():
    parts = walk_cost(T, _v_des(T), _v_des, h_final=0.68, fell=False, **KW)
    assert parts.cost == pytest.approx(0.0, abs=1e-9)
    assert parts.tracking == parts.penalty == 0.0


def test_tracking_error_is_the_integral_of_the_squared_velocity_error():
    v = _v_des(T) + np.array([0.1, -0.2])
    parts = walk_cost(T, v, _v_des, h_final=0.68, fell=False, **KW)
    assert parts.tracking == pytest.approx((0.1**2 + 0.2**2) * 4.0, rel=1e-6)
    assert parts.penalty == 0.0
    # Within the height threshold: no penalty; beyond it: λ (|h_N − h_des| − threshold).
    low = walk_cost(T, v, _v_des, h_final=0.68 - 0.15, fell=False, **KW)
    assert low.penalty == pytest.approx(1000.0 * 0.05)
    assert low.cost == pytest.approx(low.tracking + low.penalty)


def test_falling_early_is_never_cheaper_than_walking():
    # A fall at 1.5 s: the log stops there, standing still after it.
    t = T[T < 1.5]
    fall = walk_cost(t, np.zeros((t.size, 2)), _v_des, h_final=0.6, fell=True, **KW)
    # The remaining 1.5 s at v_des = 0.5 m/s count with v_real = 0: 0.25 * 1.5 + 0.25 * 0.5.
    assert fall.tracking == pytest.approx(0.25 * 2.0, rel=1e-2)
    assert fall.penalty == pytest.approx(1000.0 * 0.1)  # a fall pays at least λ·threshold
    walk_badly = walk_cost(T, np.zeros((T.size, 2)), _v_des, h_final=0.68, fell=False, **KW)
    assert walk_badly.cost < fall.cost
    with pytest.raises(tune.TuneError, match="NaN"):
        walk_cost(T, np.full((T.size, 2), np.nan), _v_des, h_final=0.6, fell=True, **KW)


def test_evaluation_seeds_are_deterministic_and_distinct():
    seeds = [tune.evaluation_seed(7, c) for c in range(100)]
    assert seeds == [tune.evaluation_seed(7, c) for c in range(100)]
    assert len(set(seeds)) == 100
    assert tune.evaluation_seed(8, 0) != seeds[0]


def test_quadratic_objective_has_its_known_minimum():
    s = tune.PRESETS["s2-push"].replace(
        objective=tune.ObjectiveSpec(kind="quadratic", minimum={"beta": 150.0, "gamma": 97.0})
    )
    obj = tune.make_objective(s)
    assert isinstance(obj, tune.Objective)
    assert obj({"beta": 150.0, "gamma": 97.0}, 0).cost == 0.0
    assert obj({"beta": 250.0, "gamma": 97.0}, 0).cost == pytest.approx(0.01)
    assert obj.fall_cost > obj({"beta": 1000.0, "gamma": 1000.0}, 0).cost


def test_bo_adapter_is_deterministic_and_returns_floats():
    space = tune.PRESETS["s3-push"].weights

    def run():
        bo = tune.BayesianOptimizer(space, initial_points=3, seed=4)
        out = []
        for _ in range(3):
            pts = bo.ask(2)
            out += pts
            bo.tell(pts, [sum(p.values()) / 1e3 for p in pts])
        return out

    a, b = run(), run()
    assert a == b
    assert all(type(v) is float for p in a for v in p.values())
    for p in a:
        for name, (lo, hi) in space.bounds.items():
            assert lo <= p[name] <= hi
