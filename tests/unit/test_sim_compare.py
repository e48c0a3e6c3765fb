"""`hexapod sim-compare`'s verdict (services/sim/compare.py): pure logic on two run results, and
the command's handling of bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from services.sim.compare import Tolerances, compare_runs

ROOT = Path(__file__).resolve().parents[2]


def result(**kw) -> dict:
    base = {"goal_reached": True, "fell": False, "collisions": 0, "min_clearance_m": 0.12, "path_error_mm_max": 2.0,
            "max_torque_ratio": 0.43, "sim_time_s": 54.2, "final_pose": [3.0, 0.01, 0.0]}
    return {**base, **kw}


def test_runs_within_every_tolerance_agree():
    v = compare_runs(result(), result(min_clearance_m=0.125, path_error_mm_max=2.8, max_torque_ratio=0.41,
                                      sim_time_s=54.9, final_pose=[3.01, 0.0, 0.0]))
    assert v["agree"] and v["why"] == []
    assert abs(v["differences"]["clearance_m"] - 0.005) < 1e-9


def test_an_outcome_flip_or_a_figure_beyond_its_tolerance_differs_and_says_which():
    v = compare_runs(result(), result(goal_reached=False, collisions=3))
    assert not v["agree"] and any("goal_reached" in w for w in v["why"]) and any("collisions" in w for w in v["why"])
    tol = Tolerances()
    v = compare_runs(result(), result(min_clearance_m=0.12 + 2 * tol.clearance_m))
    assert not v["agree"] and v["why"] == [f"clearance_m differs by {2 * tol.clearance_m:.4g} (tolerance {tol.clearance_m:g})"]


def test_a_figure_present_on_one_side_only_differs():
    v = compare_runs(result(), result(min_clearance_m=None))
    assert not v["agree"] and v["differences"]["clearance_m"] == float("inf")
    assert compare_runs(result(min_clearance_m=None), result(min_clearance_m=None))["agree"]


def test_a_bad_setting_or_a_missing_scenario_is_one_line_and_exit_2(tmp_path):
    for args in (["--a", "time_step_s=0.003"], [str(tmp_path / "nope.toml")]):
        r = subprocess.run([sys.executable, "-m", "services.cli", "sim-compare", *args], cwd=ROOT,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
