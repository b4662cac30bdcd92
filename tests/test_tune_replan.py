"""The re-planning options of the CLI and the scenario (no simulation)."""

from __future__ import annotations

import pytest

import tune
from tune.cli import main


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--replan-period", "0.1"], "--replan-period needs --replan"),
        (["--replan", "--replan-period", "0.15"], "bad --replan-period 0.15"),
        (["--replan", "--replan-period", "-1"], "bad --replan-period -1"),
        (["--replan-deadband", "0.01"], "--replan-deadband needs --replan"),
        (["--replan-swing-freeze", "0"], "--replan-swing-freeze needs --replan"),
        (["--replan", "--replan-deadband", "-0.01"], "bad --replan-deadband -0.01: must be >= 0 m"),
        (["--replan", "--replan-swing-freeze", "nan"], "bad --replan-swing-freeze nan"),
    ],
)
def test_walk_replan_errors(tmp_path, capsys, argv, message):
    assert main(["walk", "--out", str(tmp_path / "w"), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "w").exists()


def test_scenario_replan_field():
    base = dict(name="x", duration=5.0)
    assert tune.scenario_from_dict(base).replan is False
    assert "replan" not in tune.scenario_from_dict(base).to_dict()
    on = tune.scenario_from_dict({**base, "replan": True})
    assert on.replan is True and on.to_dict()["replan"] is True
    with pytest.raises(tune.TuneError, match="replan: expected true or false"):
        tune.scenario_from_dict({**base, "replan": "yes"})
    with pytest.raises(tune.TuneError, match="replan: needs controller = 'mpc'"):
        tune.scenario_from_dict({**base, "replan": True, "controller": "pd"})


def test_walk_replan_options_reach_the_receding_settings():
    import argparse

    from tune.cli._args import add_walk_arguments, replan_settings_from_args

    parser = argparse.ArgumentParser()
    add_walk_arguments(parser)
    args = parser.parse_args(["--replan", "--replan-period", "0.05", "--replan-deadband",
                              "0.005", "--replan-swing-freeze", "0"])
    got = replan_settings_from_args(args)
    assert (got.period, got.dcm_deadband, got.swing_freeze) == (0.05, 0.005, 0.0)
    default = replan_settings_from_args(parser.parse_args(["--replan"]))
    assert (default.period, default.dcm_deadband, default.swing_freeze) == (0.1, 0.02, 0.1)
    assert replan_settings_from_args(parser.parse_args([])) is None
