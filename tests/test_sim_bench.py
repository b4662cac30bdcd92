"""`robustwalk bench sim`: both backends in one run, JSON keys, bad input."""

import json

import pytest

from tune import cli


def test_bench_sim_json_has_both_backends(capfd):
    assert cli.main(["bench", "sim", "--json", "--duration", "0.2", "--steps", "50"]) == 0
    out = capfd.readouterr().out.strip().splitlines()
    assert len(out) == 1  # PyBullet's C-level prints must not corrupt the JSON
    result = json.loads(out[0])
    for key in ("pybullet_wall_per_sim_s", "mujoco_wall_per_sim_s", "pybullet_realtime_factor",
                "mujoco_realtime_factor", "pybullet_step_us", "mujoco_step_us"):
        assert result[key] > 0
    for name in ("pybullet", "mujoco"):
        assert result[f"{name}_realtime_factor"] == pytest.approx(
            1 / result[f"{name}_wall_per_sim_s"]
        )
        assert result[f"{name}_dt"] > 0
    assert result["pybullet_fell"] is False and result["mujoco_fell"] is False


def test_bench_sim_bad_duration_is_a_user_error(capfd):
    assert cli.main(["bench", "sim", "--duration", "0"]) == 2
    err = capfd.readouterr().err
    assert "--duration must be > 0" in err and "Traceback" not in err
