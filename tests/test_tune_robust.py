"""Issue 16: disturbance distributions, common random numbers, risk aggregates,
evaluate / transfer end to end on G1 (short episodes), safe exploration."""

import json
import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import tune
from tune import TuneError
from tune._bo import BayesianOptimizer, SafeBayesianOptimizer
from tune._disturbance import DisturbanceSpec, episode_seed
from tune._episodes import aggregate_episodes
from tune._objective import EvalStatus, Evaluation
from tune._risk import Aggregate, cvar, wilson_interval

#: G1 steps in place for 0.6 s (the walk starts at 2 s) under drawn pushes, friction,
#: torso mass / CoM errors and sensor noise.
SHORT = textwrap.dedent(
    """
    name = "short-random"
    duration = 0.6
    episodes = 2
    objective = "cvar:0.5"
    [gait]
    velocity = 0.5
    t_start_walk = 2.0
    t_stop_walk = 8.0
    duration = 10.0
    [random]
    friction = [0.3, 1.0]
    [random.pushes]
    count = [0, 1]
    force = [10.0, 60.0]
    direction = "any"
    start = [0.1, 0.4]
    duration = 0.2
    [random.model]
    torso_mass = 0.2
    torso_com = 0.01
    [random.sensor_noise]
    q = 0.0005
    v = 0.005
    [weights]
    tuned = ["beta", "gamma"]
    fixed = { alpha = 1.0 }
    """
)


def _ev(cost, fell=False, tracking=None, status=EvalStatus.OK):
    return Evaluation(
        cost=cost,
        tracking=cost if tracking is None else tracking,
        penalty=0.0 if tracking is None else cost - tracking,
        fell=fell,
        status=status,
        wall_time=1.0,
        seed=3,
    )


# -- aggregates ------------------------------------------------------------------------
def test_each_aggregate_on_known_values():
    costs = [3.0, 1.0, 5.0, 2.0, 4.0]
    assert Aggregate.parse("mean")(costs) == pytest.approx(3.0, abs=1e-12)
    assert Aggregate.parse("worst")(costs) == pytest.approx(5.0, abs=1e-12)
    # The worst 40 % of five episodes: 5 and 4.
    assert Aggregate.parse("cvar:0.4")(costs) == pytest.approx(4.5, abs=1e-12)
    # The worst 30 %: 1.5 episodes, the second worst with weight 0.5.
    assert Aggregate.parse("cvar:0.3")(costs) == pytest.approx((5 + 0.5 * 4) / 1.5, abs=1e-12)
    assert Aggregate.parse("cvar:1")(costs) == pytest.approx(3.0, abs=1e-12)
    assert cvar(costs, 0.1) == pytest.approx(5.0, abs=1e-12)  # below 1/K: the worst
    assert str(Aggregate.parse(" CVaR:0.20 ")) == "cvar:0.2"


@pytest.mark.parametrize("bad", ["median", "cvar:0", "cvar:1.5", "cvar:x", "cvar:", ""])
def test_bad_aggregate_names_the_valid_forms(bad):
    with pytest.raises(TuneError, match=r"'mean', 'cvar:A'.*'worst'"):
        Aggregate.parse(bad)


def test_aggregate_episodes_keeps_every_episode():
    eps = [_ev(1.0, tracking=1.0), _ev(9.0, fell=True, tracking=2.0), _ev(2.0, tracking=2.0)]
    ev = aggregate_episodes(eps, "worst", seed=11)
    assert ev.cost == pytest.approx(9.0, abs=1e-12)
    assert ev.tracking == pytest.approx(5.0 / 3.0, abs=1e-12)
    assert ev.penalty == pytest.approx(9.0 - 5.0 / 3.0, abs=1e-12)
    assert ev.fell and ev.status is EvalStatus.OK and ev.seed == 11
    assert ev.info["falls"] == 1 and ev.info["success_rate"] == pytest.approx(2 / 3, abs=1e-12)
    assert [r["cost"] for r in ev.info["episodes"]] == [1.0, 9.0, 2.0]
    assert [r["fell"] for r in ev.info["episodes"]] == [False, True, False]
    assert aggregate_episodes(eps, "mean", seed=0).cost == pytest.approx(4.0, abs=1e-12)
    assert aggregate_episodes(eps, "cvar:0.5", seed=0).cost == pytest.approx(
        (9.0 + 0.5 * 2.0) / 1.5, abs=1e-12
    )
    failed = [_ev(5.0, fell=True, status=EvalStatus.SIM_ERROR)] * 2
    assert aggregate_episodes(failed, "mean", seed=0).status is EvalStatus.SIM_ERROR


def test_wilson_interval_known_values():
    # Wilson (1927) 95 % interval, values from the closed form.
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson_interval(30, 30)
    assert lo == pytest.approx(0.8865, abs=1e-4) and hi == pytest.approx(1.0, abs=1e-12)
    with pytest.raises(TuneError):
        wilson_interval(3, 2)


# -- distributions ---------------------------------------------------------------------
def _short(tmp_path, text=SHORT):
    path = tmp_path / "short.toml"
    path.write_text(text)
    return path


def test_distribution_round_trip_and_draws(tmp_path):
    s = tune.load_scenario(_short(tmp_path))
    assert s.episodes == 2 and s.objective.aggregate == "cvar:0.5"
    again = tune.scenario_from_dict(
        __import__("tomllib").loads(tune.scenario_to_toml(s)), source="x"
    )
    assert again.to_dict() == s.to_dict()
    draws = [s.random.draw(episode_seed(0, k)) for k in range(50)]
    assert s.random.draw(episode_seed(0, 3)) == draws[3]  # same seed, same draw
    assert len({d.friction for d in draws}) == 50
    for d in draws:
        assert 0.3 <= d.friction <= 1.0
        assert 0.8 <= d.torso_mass_scale <= 1.2
        assert all(abs(o) <= 0.01 for o in d.torso_com_offset)
        assert len(d.pushes) in (0, 1)
        for p in d.pushes:
            assert 10.0 - 1e-9 <= math.hypot(*p.force[:2]) <= 60.0 + 1e-9 and p.force[2] == 0
            assert 0.1 <= p.start <= 0.4 and p.duration == 0.2
    assert {len(d.pushes) for d in draws} == {0, 1}
    # Another run seed, other draws.
    assert s.random.draw(episode_seed(1, 3)) != draws[3]
    # Parts draw from their own streams: dropping the pushes keeps the frictions.
    no_push = DisturbanceSpec(friction=(0.3, 1.0))
    assert no_push.draw(episode_seed(0, 3)).friction == draws[3].friction


def test_fixed_presets_are_unchanged():
    for name in ("s2-push", "s2-nominal", "s3-slip"):
        d = tune.PRESETS[name].to_dict()
        assert not {"random", "episodes", "safe"} & set(d)
        assert "aggregate" not in d["objective"]
    r = tune.PRESETS["s2-random"]
    h = tune.PRESETS["s2-random-heldout"]
    assert r.random == h.random and r.seed != h.seed and r.episodes == h.episodes == 8
    # The distributions walk the paper's 1.0 m/s walk on G1's paper-speed setup.
    s2 = tune.PRESETS["s2-push"]
    assert r.gait == s2.gait and r.robot == s2.robot
    assert r.controller_settings == s2.controller_settings
    assert r.random.pushes.force == (20.0, 75.0) and r.random.pushes.direction is None
    assert r.random.pushes.start == (3.0, 7.0) and r.random.friction == (0.1, 0.8)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ("[random]\nfriction = [0.8, 0.1]", "random.friction: high must be >= low"),
        ("[random]\nfriction = [0.0, 0.5]", "random.friction: must be > 0"),
        (
            "[random.pushes]\nforce = [1, 2]\nstart = [1, 20]",
            "random.pushes.start: 20 s is not within the episode",
        ),
        (
            "[random.pushes]\nforce = [1, 2]\nstart = 1\ndirection = 'north'",
            "random.pushes.direction: expected 'any'",
        ),
        ("[random.pushes]\nstart = 1", "random.pushes.force: missing"),
        ("[random.model]\ntorso_mass = 1.5", r"random.model.torso_mass: must be in \[0, 1\)"),
        ("[random]\nwind = 3", "random.wind: unknown key"),
        ("objective = 'median'", "objective.aggregate: unknown objective 'median'"),
        ("episodes = 0", "episodes: must be >= 1"),
        ("safe = 1.5", r"safe: a fall probability in \(0, 1\)"),
    ],
)
def test_bad_distributions_name_the_field(tmp_path, table, message):
    path = tmp_path / "bad.toml"
    path.write_text(f'name = "bad"\nduration = 10.0\n{table}\n')
    with pytest.raises(TuneError, match=message):
        tune.load_scenario(path)


# -- common random numbers through a real run, evaluate and transfer -------------------
@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """A 2-call tuning run of the short scenario (K = 2 episodes each, one worker)."""
    d = tmp_path_factory.mktemp("robust")
    scenario = tune.load_scenario(_short(d))
    result = tune.optimize(scenario, out=d / "run", calls=2, initial_points=1, workers=1, seed=5)
    return scenario, result


def test_two_weight_vectors_see_the_same_k_disturbances(short_run):
    scenario, result = short_run
    first, second = result.history
    assert first.weights != second.weights
    eps = [r.info["episodes"] for r in (first, second)]
    assert len(eps[0]) == len(eps[1]) == 2
    for k in range(2):
        a, b = eps[0][k], eps[1][k]
        assert a["seed"] == b["seed"] == episode_seed(5, k)
        assert a["disturbance"] == b["disturbance"]
        expected = scenario.random.draw(episode_seed(5, k)).to_dict()
        assert a["disturbance"] == json.loads(json.dumps(expected))
    assert eps[0][0]["disturbance"] != eps[0][1]["disturbance"]
    # The record's J is the scenario's aggregate (cvar:0.5 of two = the worse) of its episodes.
    for r in result.history:
        assert r.cost == pytest.approx(max(e["cost"] for e in r.info["episodes"]), abs=1e-12)
        assert r.fell == any(e["fell"] for e in r.info["episodes"])
    assert result.falls[1] == 4


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "tune.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=600,
        env={**__import__("os").environ, "OMP_NUM_THREADS": "1"},
    )


def _check_rates(row, n):
    eps = row["episodes"]
    assert len(eps) == n and [e["k"] for e in eps] == list(range(n))
    ok = sum(not e["fell"] for e in eps)
    assert row["success_rate"] == pytest.approx(ok / n, abs=1e-12)
    lo, hi = wilson_interval(ok, n)
    assert row["ci_low"] == pytest.approx(lo, abs=1e-12)
    assert row["ci_high"] == pytest.approx(hi, abs=1e-12)
    costs = [e["cost"] for e in eps]
    assert row["mean_cost"] == pytest.approx(float(np.mean(costs)), abs=1e-12)
    assert row["cvar_cost"] == pytest.approx(cvar(costs, row["cvar_level"]), abs=1e-12)


def test_evaluate_end_to_end_on_g1(tmp_path, short_run):
    _, result = short_run
    out = _cli(
        "evaluate", "--scenario", _short(tmp_path), "--weights-from", result.run_dir,
        "--episodes", 3, "--seed", 5, "--json",
    )
    assert out.returncode == 0, out.stderr
    row = json.loads(out.stdout)
    _check_rates(row, 3)
    assert row["cvar_level"] == 0.5 and row["weights"] == result.best_weights
    # Episode k is the k-th episode of the run with seed 5: the same seed and draw. (Not
    # always the same J: a walk is not bit-reproducible across processes, see DESIGN.md
    # "Reproducibility of walk evaluations", and near a fall the difference can flip it.)
    best = result.best_record().info["episodes"]
    for k in range(2):
        assert row["episodes"][k]["seed"] == best[k]["seed"] == episode_seed(5, k)
        assert row["episodes"][k]["disturbance"] == best[k]["disturbance"]


def test_transfer_end_to_end_on_g1(short_run):
    _, result = short_run
    out = _cli("transfer", result.run_dir, "--to", "seed:7", "mujoco", "--episodes", 2, "--json")
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)["rows"]
    assert [(r["label"], r["target"]) for r in rows] == [
        ("best", "seed:7"), ("best", "mujoco"), ("start", "seed:7"), ("start", "mujoco"),
    ]
    assert [r["backend"] for r in rows] == ["pybullet", "mujoco"] * 2
    assert [r["seed"] for r in rows] == [7, 5, 7, 5]
    assert rows[0]["weights"] == result.best_weights
    assert rows[2]["weights"] == {"beta": 1000.0, "gamma": 1000.0}
    for r in rows:
        _check_rates(r, 2)
    # Held-out draws are not the run's; the other simulator meets the run's own.
    run_draws = [e["disturbance"] for e in result.best_record().info["episodes"]]
    assert [e["disturbance"] for e in rows[0]["episodes"]] != run_draws
    assert [e["disturbance"] for e in rows[1]["episodes"]] == run_draws


def test_transfer_to_talos_by_default(short_run):
    _, result = short_run
    out = _cli("transfer", result.run_dir, "--episodes", 1, "--json")
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)["rows"]
    assert [r["target"] for r in rows] == ["seed:6", "mujoco", "talos"] * 2
    assert rows[2]["robot"] == "talos"
    for r in rows:
        _check_rates(r, 1)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["tune", "s2-random", "--objective", "cvar:2", "--out", "{out}"], "CVaR level"),
        (["tune", "s2-random", "--safe", "1.2", "--out", "{out}"], r"\(0, 1\)"),
        (["evaluate", "--scenario", "s2-random", "--beta", "1", "--episodes", "1"], "gamma"),
        (
            ["evaluate", "--scenario", "s2-random", "--alpha_x", "1", "--episodes", "1"],
            "unrecognized",
        ),
        (
            ["evaluate", "--scenario", "s2-random", "--weight", "beta_x=1", "--gamma", "1",
             "--beta", "1", "--episodes", "1"],
            "'beta_x' is not tuned.*tuned: beta, gamma",
        ),
        (["evaluate", "--scenario", "s2-random", "--beta", "1", "--gamma", "1", "--episodes",
          "1", "--sim", "gazebo"], "unknown --sim 'gazebo'; valid: pybullet, mujoco"),
        (["transfer", "{out}", "--episodes", "1"], "not a run directory"),
    ],
)
def test_cli_errors_exit_2_and_write_nothing(tmp_path, args, message):
    out = tmp_path / "out"
    r = _cli(*[a.replace("{out}", str(out)) for a in args])
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert __import__("re").search(message, r.stderr), r.stderr
    assert not out.exists()


def test_transfer_bad_target_lists_the_valid_ones(short_run):
    _, result = short_run
    r = _cli("transfer", result.run_dir, "--to", "mujocco", "--episodes", "1")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "did you mean 'mujoco'" in r.stderr and "seed:N" in r.stderr


# -- safe exploration ------------------------------------------------------------------
def test_safe_optimizer_proposes_below_the_fall_probability():
    space = tune.WeightSpace(tuned=("beta", "gamma"), fixed={"alpha": 1.0})
    rng = np.random.default_rng(0)
    pts = [{"beta": float(b), "gamma": float(g)} for b, g in rng.uniform(0, 1000, (24, 2))]
    # Falls wherever beta > 500 (the cost rises there too).
    falls = [[p["beta"] > 500] * 3 for p in pts]
    costs = [p["beta"] / 100 + (10.0 if f[0] else 0.0) for p, f in zip(pts, falls, strict=True)]
    plain = BayesianOptimizer(space, initial_points=30, seed=1)
    safe = SafeBayesianOptimizer(space, initial_points=30, seed=1, safe=0.2)
    for opt in (plain, safe):
        opt.tell(pts, costs, falls)
    # Still in the random phase: plain proposes anywhere, safe only where P(fall) < 0.2.
    p_plain = safe.fall_probability(plain.ask(8))
    proposals = safe.ask(8)
    assert safe.replaced > 0 and (p_plain >= 0.2).any()
    assert np.all(safe.fall_probability(proposals) < 0.2)
    assert all(p["beta"] < 550 for p in proposals)
    # The classifier separates the regions it was told.
    p = safe.fall_probability([{"beta": 100.0, "gamma": 500.0}, {"beta": 900.0, "gamma": 500.0}])
    assert p[0] < 0.2 and p[1] > 0.8
    # With the cost GP fitted (past the initial points) too.
    fitted = SafeBayesianOptimizer(space, initial_points=5, seed=1, safe=0.2)
    fitted.tell(pts, costs, falls)
    assert np.all(fitted.fall_probability(fitted.ask(3)) < 0.2)
    # Deterministic: the same seed and tells give the same proposals.
    again = SafeBayesianOptimizer(space, initial_points=5, seed=1, safe=0.2)
    again.tell(pts, costs, falls)
    assert again.ask(3) == SafeBayesianOptimizer_ask(space, pts, costs, falls)


def SafeBayesianOptimizer_ask(space, pts, costs, falls):
    opt = SafeBayesianOptimizer(space, initial_points=5, seed=1, safe=0.2)
    opt.tell(pts, costs, falls)
    return opt.ask(3)


def test_safe_run_resumes_to_the_same_history(tmp_path):
    """A safe run on the quadratic objective replays like a plain one (it never falls)."""
    s = tune.Scenario(
        name="q",
        duration=1.0,
        weights=tune.WeightSpace(tuned=("beta", "gamma")),
        objective=tune.ObjectiveSpec(kind="quadratic"),
        safe=0.2,
    )
    full = tune.optimize(s, out=tmp_path / "a", calls=6, initial_points=3, workers=1, seed=2)
    tune.optimize(s, out=tmp_path / "b", calls=3, initial_points=3, workers=1, seed=2)
    resumed = tune.optimize(s, out=tmp_path / "b", calls=6, resume=True, workers=1)
    assert [r.weights for r in resumed.history] == [r.weights for r in full.history]
    assert full.falls == (0, 6)
