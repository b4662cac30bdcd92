"""Issue 17's test: pushes that fell the paper-speed walk when it is planned once and are
survived when the LIPM QP is re-planned online (same plan weights, same push): a backward
push with the default re-planning settings, and a lateral one with the fast settings
(every knot, a 5 mm dead band, no swing freeze).

G1 crouched at 1.0 m/s on its paper-speed setup (the ``s1-nominal`` preset: β = γ = 0),
pushed backwards with 90 N for 0.2 s (18 N·s) at 4.9 s, mid-stance of the right foot.
Planned once it falls (measured: 5.49 s); re-planned (`planner.RecedingPlanner`, its
defaults: every 0.1 s from the measured DCM, 2 cm dead band) it walks the 10 s. The
windows at 5.0 and 5.1 s start from a DCM 4-5 cm behind the plan's and move the CoM
reference back with it, and the footholds landing at 5.45 and 5.85 s back by 1.9 and
2.6 cm (the left one landing at 5.05 s is frozen), where the offline plan keeps asking
the MPC to catch up with a CoM reference that walks on at 1.0 m/s.

The effect is real but narrow (docs/DESIGN.md, "Online re-planning", thirteenth
session): over the backward pushes of 70, 80, 90 and 100 N at 4.7, 4.8, ..., 5.1 s
(one walk each) re-planning walks 3 of 20 against 1 of 20, all three at 4.9 s; with the
``s1-noise`` sensor noise on the 80 and 90 N pushes at 4.9 s (8 draws each) 5 of 16
against 1 of 16. Undisturbed, the re-planned walk is the planned-once one (J 0.11064
against 0.11062).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

#: One walk in a fresh Python process, as the other 1.0 m/s walks (tests/test_mpc_fast_walk.py):
#: what ran before in a process can decide a walk on a knife edge.
_WALK = """
import json
import sim, tune
scenario = tune.PRESETS["s1-nominal"].replace(
    pushes=(sim.Push(force=(-90.0, 0.0, 0.0), start=4.9, duration=0.2),), replan={replan})
ev = tune.WalkObjective(scenario)({{"beta": 0.0, "gamma": 0.0}}, 0)
print(json.dumps({{"status": ev.status.value, "fell": ev.fell,
                  "fall_time": ev.info.get("fall_time")}}))
"""


def _walk(replan: bool) -> dict:
    done = subprocess.run([sys.executable, "-c", _WALK.format(replan=replan)],
                          capture_output=True, text=True, timeout=3600, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_a_backward_push_that_fells_the_planned_once_walk_is_survived_with_replanning():
    once, replanned = _walk(False), _walk(True)
    print(f"-90 N x 0.2 s at 4.9 s: planned once {once}, re-planned {replanned}")
    assert once["status"] == replanned["status"] == "ok"
    assert once["fell"] and once["fall_time"] < 7.0, once
    assert not replanned["fell"], replanned


#: The README's G1 1.0 m/s walk (β = γ = 0), as `robustwalk walk` runs it.
_G1_FAST = [
    "--robot", "robots/examples/g1_crouched.toml", "--velocity", "1.0", "--beta", "0",
    "--gamma", "0", "--velocity-ramp", "1", "--multiple-shooting", "--hold-tail",
    "--iterations", "2", "--horizon", "0.6", "--step-duration", "0.35",
    "--double-support", "0.05", "--lift-height", "0.03", "--contact-constraints",
    "augmented_lagrangian", "--joint-limits", "1e4", "--torsion-friction", "0.5",
    "--angular-momentum-x", "10", "--foot-vertical", "100", "--foot-vertical-velocity", "90",
    "--locked-gains", "500,10", "--no-figures", "--json",
]
_FAST_REPLAN = ["--replan", "--replan-period", "0.05", "--replan-deadband", "0.005",
                "--replan-swing-freeze", "0"]


def _cli_walk(tmp_path, name: str, extra: list[str]) -> dict:
    root = Path(__file__).resolve().parents[1]
    command = [sys.executable, "-m", "tune.cli", "walk", *_G1_FAST, *extra,
               "--out", str(tmp_path / name)]
    done = subprocess.run(
        command,
        capture_output=True, text=True, timeout=3600, check=False, cwd=root,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout)


@pytest.mark.slow
def test_a_lateral_push_that_fells_the_planned_once_walk_is_survived_with_fast_replanning(
    tmp_path,
):
    """+y 25 N × 0.2 s at 4.8 s (right stance, the left swing landing at 5.06 s): planned
    once the walk falls (measured 6.06 s), and with the default re-planning too (5.23 s:
    the MPC holds the push in the sole's CoP, so the DCM error stays inside the 2 cm dead
    band until the lateral loop is lost). Re-planned every knot (0.05 s) with a 5 mm dead
    band and the swing in flight free, the landing moves out (footholds by up to 4.2 cm)
    and the walk goes on (measured 0.995 m/s). Over 20 and 25 N at 4.5, 4.6, ..., 5.0 s
    (one walk each) these settings walk 11 of 12 pushes, planning once 2 of 12 and the
    default re-planning 2 of 12 (docs/DESIGN.md, "Online re-planning", thirteenth
    session)."""
    push = ["--push", "0,25,0@4.8:0.2"]
    once = _cli_walk(tmp_path, "once", push)
    fast = _cli_walk(tmp_path, "fast", [*push, *_FAST_REPLAN])
    print(f"+25 N x 0.2 s at 4.8 s: once fell {once['fell']} at {once['fall_time']}, "
          f"fast re-planning fell {fast['fell']}, replan {fast['replan']}")
    assert once["fell"] and once["fall_time"] < 8.0, once
    assert not fast["fell"], fast
    assert fast["replan"]["dcm_deadband"] == 0.005 and fast["replan"]["period"] == 0.05
    assert fast["replan"]["failures"] == 0
    assert fast["forward_velocity"]["mean"] >= 0.95
