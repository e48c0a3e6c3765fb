"""The sweep's verdicts and summary (services/sweep/summary.py, pure logic), and the runs it collects."""

from __future__ import annotations

import pytest

from services.sweep.summary import METRICS, distribution, quantile, summarize, table, verdict, wilson_interval
from shared.config import ConfigError


def test_the_wilson_interval_matches_the_textbook_values_and_stays_in_0_1():
    lo, hi = wilson_interval(95, 100)
    assert lo == pytest.approx(0.8882, abs=5e-4) and hi == pytest.approx(0.9785, abs=5e-4)
    lo, hi = wilson_interval(10, 10)
    assert hi == pytest.approx(1.0) and hi <= 1.0 and lo == pytest.approx(0.7225, abs=5e-4)
    lo, hi = wilson_interval(0, 4)
    assert lo == pytest.approx(0.0) and lo >= 0.0 and hi == pytest.approx(0.4899, abs=5e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_quantiles_and_distributions_skip_missing_values():
    assert quantile([1.0, 2.0, 3.0, 4.0], 0.5) == 2.5
    assert quantile([0.0, 10.0], 0.9) == pytest.approx(9.0)
    d = distribution([3.0, None, 1.0, 2.0, float("nan")])
    assert d == {"n": 3, "min": 1.0, "median": 2.0, "p90": 2.8, "max": 3.0}
    assert distribution([None])["n"] == 0


def _result(**kw):
    base = {"goal_reached": True, "collisions": 0, "fell": False, "path_error_mm_max_3s": 2.0,
            "path_error_mm_rms": 1.0, "min_clearance_m": 0.2, "max_torque_ratio": 0.4, "sim_time_s": 20.0,
            "wall_time_s": 30.0, "realtime_factor": 0.67, "goal_distance_m": 0.01, "planner_state": "goal"}
    base.update(kw)
    return base


def test_a_verdict_names_every_reason():
    assert verdict(_result()) == (True, "")
    ok, why = verdict(_result(fell=True, goal_reached=False, goal_distance_m=1.2, planner_state="follow"))
    assert not ok and "fell" in why and "goal missed (1.2 m" in why and "follow" in why
    ok, why = verdict(_result(collisions=3))
    assert not ok and why == "collision (3 contact events)"
    ok, why = verdict({"error": "service vision exited with code 1"})
    assert not ok and why == "error: service vision exited with code 1"


def test_the_summary_counts_rates_distributions_and_failures():
    runs = [{"file": f"c{k}.toml", "seed": 5, "index": k, "attempts": 1, "result": _result(sim_time_s=10.0 + k)}
            for k in range(8)]
    runs.append({"file": "c8.toml", "seed": 5, "index": 8, "attempts": 1, "result": _result(collisions=1)})
    runs.append({"file": "c9.toml", "seed": 5, "index": 9, "attempts": 2, "result": {"error": "lockstep stalled"}})
    s = summarize(runs)
    assert (s["runs"], s["succeeded"], s["failed"], s["errors"]) == (10, 8, 2, 1)
    assert s["success_rate"] == 0.8
    lo, hi = s["success_rate_ci95"]
    assert lo < 0.8 < hi and (lo, hi) == pytest.approx(wilson_interval(8, 10), abs=1e-4)
    assert set(s["distributions"]) == set(METRICS)
    assert s["distributions"]["sim_time_s"]["n"] == 9            # the error produced no metrics
    assert s["distributions"]["sim_time_s"]["max"] == 20.0
    assert [f["file"] for f in s["failures"]] == ["c8.toml", "c9.toml"]
    assert s["failures"][1]["attempts"] == 2 and s["failures"][0]["index"] == 8
    text = table(s)
    assert "success rate 80.0 %" in text and "c8.toml (seed 5, course 8): collision" in text
    assert "error: lockstep stalled" in text


def test_a_course_named_alone_gets_its_seed_and_index_from_its_folder(tmp_path):
    import json as _json

    from services.sweep.runner import collect

    for name in ("course_0003.toml", "other.toml"):
        (tmp_path / name).write_text('name = "c"\nduration_s = 5.0\n[robot]\nstart = [0.0, 0.0, 0.0]\n'
                                     '[goal]\nposition = [1.0, 0.0]\n')
    (tmp_path / "index.json").write_text(_json.dumps({"seed": 7, "courses": [{"file": "course_0003.toml", "index": 3}]}))
    (alone,) = collect([str(tmp_path / "course_0003.toml")])
    assert (alone.seed, alone.index) == (7, 3)
    by_folder = {j.file.name: (j.seed, j.index) for j in collect([str(tmp_path)])}
    assert by_folder == {"course_0003.toml": (7, 3), "other.toml": (None, None)}   # not in the index
    (tmp_path / "index.json").write_text("[1, 2")                                    # a broken index names itself
    with pytest.raises(ConfigError, match="index.json"):
        collect([str(tmp_path / "other.toml")])
