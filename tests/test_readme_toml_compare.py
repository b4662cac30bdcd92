"""The README's robot-TOML and `compare` commands and Python snippet run as written."""

import json
import re
import shlex
from pathlib import Path

import pytest

from tune import cli

ROOT = Path(__file__).parents[1]
README = (ROOT / "README.md").read_text()


def _block(marker: str) -> str:
    m = re.search(rf"<!-- {re.escape(marker)} -->\n```[a-z]*\n(.*?)```", README, re.S)
    assert m, f"README has no block after <!-- {marker} -->"
    return m.group(1)


def _run(line: str, tmp_path: Path, monkeypatch) -> Path:
    """Run one README command from the checkout, its --out moved under tmp_path."""
    args = shlex.split(line)
    assert args[0] == "robustwalk"
    i = args.index("--out")
    out = tmp_path / args[i + 1]
    args[i + 1] = str(out)
    monkeypatch.chdir(ROOT)  # the README's paths are relative to a checkout
    assert cli.main(args[1:]) == 0, line
    return out


@pytest.mark.parametrize("marker", ["readme-commands: robot-toml", "readme-commands: compare"])
def test_readme_commands(marker, tmp_path, monkeypatch):
    lines = [ln for ln in _block(marker).splitlines() if ln.strip()]
    assert lines
    for line in lines:
        out = _run(line, tmp_path, monkeypatch)
        command = shlex.split(line)[1]
        if command == "plan":
            assert (out / "plan.json").is_file() and (out / "footsteps.png").is_file()
        elif command == "walk":
            summary = json.loads((out / "summary.json").read_text())
            assert summary["robot"] == "talos" and not summary["fell"]
        else:
            result = json.loads((out / "comparison.json").read_text())
            assert result["sims"] == ["pybullet", "mujoco"]
            assert not any(e["fell"] for e in result["episodes"].values())
            # What the README reports of this run, to its digits (J to 2e-3).
            j = {r["quantity"]: r for r in result["rows"]}["tracking J"]
            assert j["pybullet"] == pytest.approx(0.1875, abs=2e-3)
            assert j["mujoco"] == pytest.approx(0.1873, abs=2e-3)


def test_readme_python_compare_snippet(capsys):
    namespace: dict = {}
    exec(compile(_block("readme-python: compare"), "README.md", "exec"), namespace)
    result = namespace["result"]
    out = capsys.readouterr().out
    assert out.splitlines()[0].split() == ["quantity", "pybullet", "mujoco"]
    assert [w.simulator.value for w in result.walks] == ["pybullet", "mujoco"]
    assert result.walks[0].walk.episode.robot == "talos"
    assert 0 < result.comparison.difference("mujoco").com_rms < 0.05
