"""Comparing simulators: `sim.compare` on episode logs, and `robustwalk compare` end to end."""

import dataclasses
import json
import math

import numpy as np
import pytest

import sim
from sim import SimError
from tune import cli
from tune._compare import parse_sims


def _episode(backend="pybullet", *, n=101, dt=0.01, com_offset=0.0, force_offset=0.0,
             fell=False, wall_s=0.5):
    t = np.arange(n) * dt
    com = np.column_stack([0.3 * t, 0.02 * np.sin(t), np.full(n, 0.68)])
    com[:, 0] += com_offset
    normal = np.column_stack([150 + 10 * np.cos(t), 180 - 10 * np.cos(t)]) + force_offset
    zeros = np.zeros((n, 2))
    return sim.Episode(
        t=t, q=np.zeros((n, 7)), v=np.zeros((n, 6)), tau=np.zeros((n, 0)), com=com,
        com_vel=np.column_stack([np.full(n, 0.3), 0.02 * np.cos(t), np.zeros(n)]),
        base_height=np.full(n, 0.75), foot_normal=normal,
        foot_tangential=np.zeros((n, 2, 2)), foot_cop=np.zeros((n, 2, 3)),
        foot_contact=np.ones((n, 2), dtype=bool), foot_position=np.zeros((n, 2, 3)),
        zmp=np.zeros((n, 2)), rcof=np.linspace(0.1, 0.2, n),
        foot_slip=np.column_stack([np.linspace(0, 0.01, n), zeros[:, 1]]),
        fell=fell, fall_time=t[-1] if fell else math.nan,
        fall_reason=sim.FallReason.BASE_HEIGHT if fell else sim.FallReason.NONE,
        backend=backend, robot="g1", dt=dt, friction=1.0, seed=0, pushes=(),
        duration_requested=(n - 1) * dt, fall_height=0.4, wall_s=wall_s, steps=n - 1,
    )


def test_identical_episodes_differ_by_nothing():
    a = _episode()
    c = sim.compare({"a": a, "b": dataclasses.replace(a, backend="mujoco")})
    d = c.difference("b")
    assert (d.com_rms, d.com_max, d.contact_force_rms, d.contact_force_max) == (0, 0, 0, 0)
    assert d.samples == 101 and d.t_end == pytest.approx(1.0)
    m = c.metric("a")
    assert m.mean_velocity == pytest.approx(0.3) and m.max_foot_slip == pytest.approx(0.01)
    assert m.peak_rcof == pytest.approx(0.2)
    assert m.realtime_factor == pytest.approx(2.0) and m.wall_per_sim_s == pytest.approx(0.5)
    assert not m.fell and m.fall_time is None


def test_differences_are_taken_over_the_common_time_and_interpolated():
    a = _episode()
    # Offset by 1 cm and 5 N on each foot, at half the time step, falling at 0.5 s.
    b = _episode("mujoco", n=101, dt=0.005, com_offset=0.01, force_offset=5.0, fell=True)
    c = sim.compare([a, b])
    assert c.labels == ("pybullet", "mujoco")
    d = c.difference("mujoco")
    assert d.t_end == pytest.approx(0.5) and d.samples == 51
    assert d.com_rms == pytest.approx(0.01, abs=2e-6)  # the sine interpolated linearly
    assert d.com_max == pytest.approx(0.01, abs=2e-6)
    assert d.contact_force_rms == pytest.approx(5.0, abs=1e-3)  # per foot, norm of (0, 0, 5)
    assert c.metric("mujoco").fell and c.metric("mujoco").fall_time == pytest.approx(0.5)
    with pytest.raises(SimError, match="reference"):
        c.difference("pybullet")
    with pytest.raises(SimError, match="no episode 'gazebo'; labels: pybullet, mujoco"):
        c.metric("gazebo")


def test_compare_rejects_what_cannot_be_compared():
    a = _episode()
    with pytest.raises(SimError, match="at least two episodes, got 1"):
        sim.compare([a])
    with pytest.raises(SimError, match="repeated labels"):
        sim.compare([a, a])
    with pytest.raises(SimError, match="different robots"):
        sim.compare({"a": a, "b": dataclasses.replace(a, robot="talos")})


@pytest.mark.parametrize(
    ("text", "match"),
    [("pybullet,gazebo", "unknown simulator 'gazebo'; valid: pybullet, mujoco"),
     ("pybullet", "name at least two simulators"),
     ("mujoco,mujoco", "a simulator named twice")],
)
def test_bad_sims(text, match):
    import tune

    with pytest.raises(tune.TuneError, match=match):
        parse_sims(text)


def test_compare_command_bad_sims_exits_2_naming_the_choices(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert cli.main(["compare", "--sims", "pybullet,gazebo", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'gazebo'" in err and "pybullet, mujoco" in err
    assert not out.exists()


ROWS = [
    "fell / fall time [s]", "tracking J", "mean velocity [m/s]", "CoM difference RMS [m]",
    "CoM difference max [m]", "max foot slip [m]", "peak RCoF",
    "contact-force difference RMS [N]", "contact-force difference max [N]", "realtime factor",
]


def test_compare_walks_g1_in_both_simulators_end_to_end(tmp_path, capsys):
    out = tmp_path / "cmp"
    code = cli.main(["compare", "--sims", "pybullet,mujoco", "--duration", "2.5", "--beta", "70",
                     "--gamma", "30", "--out", str(out), "--json"])
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert result["sims"] == ["pybullet", "mujoco"] and result["reference"] == "pybullet"
    rows = {r["quantity"]: r for r in result["rows"]}
    assert list(rows) == ROWS
    assert all(set(r) == {"quantity", "pybullet", "mujoco"} for r in rows.values())
    # G1 steps through 2.5 s of the β = 70, γ = 30 plan in both.
    assert rows["fell / fall time [s]"] == {"quantity": ROWS[0], "pybullet": False,
                                            "mujoco": False}
    assert rows["CoM difference RMS [m]"]["pybullet"] is None  # the reference
    # The differences are those of the two logged episodes (recomputed here).
    a = sim.Episode.load(out / "pybullet" / "episode.npz")
    b = sim.Episode.load(out / "mujoco" / "episode.npz")
    assert a.backend == "pybullet" and b.backend == "mujoco"
    np.testing.assert_array_equal(a.t, b.t)  # both at 1 ms
    d_com = np.linalg.norm(a.com - b.com, axis=1)
    assert rows["CoM difference RMS [m]"]["mujoco"] == pytest.approx(
        np.sqrt(np.mean(d_com**2)), rel=1e-12)
    assert rows["CoM difference max [m]"]["mujoco"] == pytest.approx(d_com.max(), rel=1e-12)
    assert 0 < d_com.max() < 0.05  # the same plan and controller: close, not equal
    fa = np.concatenate([a.foot_tangential, a.foot_normal[:, :, None]], axis=2)
    fb = np.concatenate([b.foot_tangential, b.foot_normal[:, :, None]], axis=2)
    d_f = np.linalg.norm(fa - fb, axis=2)
    assert rows["contact-force difference RMS [N]"]["mujoco"] == pytest.approx(
        np.sqrt(np.mean(d_f**2)), rel=1e-12)
    for ep, name in ((a, "pybullet"), (b, "mujoco")):
        assert rows["peak RCoF"][name] == pytest.approx(np.nanmax(ep.rcof))
        assert rows["max foot slip [m]"][name] == pytest.approx(ep.foot_slip[-1].max())
        assert rows["mean velocity [m/s]"][name] == pytest.approx(ep.com_vel[:, 0].mean())
        assert rows["realtime factor"][name] == pytest.approx(ep.duration / ep.wall_s)
        e = result["episodes"][name]
        assert rows["tracking J"][name] == e["cost"] > 0
        assert e["realtime_factor"] * e["wall_per_sim_s"] == pytest.approx(1.0)
    # The same plan for both: what plan.json holds.
    for name in ("plan.json", "comparison.json", "compare_com.png", "compare_velocity.png",
                 "compare_contact_forces.png"):
        assert (out / name).stat().st_size > 1000, name
    assert json.loads((out / "comparison.json").read_text())["rows"] == result["rows"]
    # sim.compare on the saved logs gives the same numbers.
    c = sim.compare({"pybullet": a, "mujoco": b})
    assert c.difference("mujoco").com_rms == pytest.approx(
        rows["CoM difference RMS [m]"]["mujoco"], rel=1e-12)


def test_the_text_table_lists_every_row_with_the_reference_marked():
    import types

    import tune

    a, b = _episode(), _episode("mujoco", com_offset=0.01, fell=True)
    walks = tuple(
        tune._compare.SimulatorWalk(
            tune.Simulator(ep.backend),
            types.SimpleNamespace(episode=ep, sim_s=0.1,
                                  controller=types.SimpleNamespace(
                                      stats=types.SimpleNamespace(failures=0))),
            types.SimpleNamespace(cost=0.25, tracking=0.25, penalty=0.0),
        )
        for ep in (a, b)
    )
    result = tune.SimulatorComparison(plan=None, gait=None, walks=walks,
                                      comparison=sim.compare([a, b]))
    lines = result.format_table().splitlines()
    assert lines[0].split() == ["quantity", "pybullet", "mujoco"]
    assert [ln[: len(q)] for ln, q in zip(lines[1:], ROWS, strict=True)] == ROWS
    assert "walked" in lines[1] and "fell at 1.000" in lines[1]
    assert "(reference)" in lines[4] and "0.01" in lines[4]
    assert json.loads(json.dumps(result.to_dict()))["episodes"]["mujoco"]["fell"] is True
