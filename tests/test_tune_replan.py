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
