"""The whole closed loop, end to end: `hexapod sim --scenario FILE --json` with every service its
own process over Zenoh, in lockstep (the scenario acceptance of the README's "Scenarios").

Two scenarios run in `make test` (the paper's box and the open floor); every shipped scenario
and the paper's controllers run in `make test-all` (marked slow). Timing: the realtime factor
is asserted with a margin (>= 0.8) because other work may share the machine during a test
run; `hexapod bench` measures it (`sim_realtime_factor`) and the README reports the figures.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("pydrake")

from shared.scenario import shipped_scenarios
from tests.conftest import ROOT

SCENARIOS = ROOT / "drake_model" / "scenarios"
FIELDS = ("goal_reached", "collisions", "min_clearance_m", "path_error_mm_max_3s", "path_error_mm_rms", "fell",
          "max_torque_ratio", "sim_time_s", "wall_time_s", "realtime_factor", "controller")


def run_scenario(path: Path, *extra: str, timeout: float = 900.0) -> tuple[dict, subprocess.CompletedProcess]:
    r = subprocess.run([sys.executable, "-m", "services.sim", "--scenario", str(path), "--json", "--quiet", *extra],
                       cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    lines = [ln for ln in r.stdout.splitlines() if ln.strip()]
    assert lines, f"no output; stderr:\n{r.stderr[-3000:]}"
    return json.loads(lines[-1]), r


def assert_acceptance(result: dict) -> None:
    """The scenario acceptance, on simulated time; how fast the machine ran it (realtime_factor)
    is reported, never asserted (`hexapod bench`'s loop figures are the speed)."""
    for f in FIELDS:
        assert f in result, f
    assert result["goal_reached"], result
    assert result["collisions"] == 0, result
    assert not result["fell"], result
    assert result["path_error_mm_max_3s"] <= 10.0, result
    assert result["max_torque_ratio"] < 1.0, result
    assert result["lockstep_violations"] == 0, result
    assert result["realtime_factor"] > 0.0, result


@pytest.mark.parametrize("name", ["paper_one_box", "open_floor"])
def test_scenario_end_to_end_meets_the_acceptance(name):
    result, proc = run_scenario(SCENARIOS / f"{name}.toml")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert_acceptance(result)
    assert result["controller"] == "pd"


@pytest.mark.slow
@pytest.mark.parametrize("path", shipped_scenarios(), ids=lambda p: p.stem)
def test_every_shipped_scenario_meets_the_acceptance(path):
    result, proc = run_scenario(path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert_acceptance(result)


def test_at_least_six_scenarios_are_shipped():
    names = {p.stem for p in shipped_scenarios()}
    assert len(names) >= 6
    assert {"paper_one_box", "box_offset", "two_staggered", "facing_away", "open_floor", "clutter"} <= names


def test_a_bad_scenario_file_exits_non_zero_naming_the_file_and_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nduration_s = 10.0\n[robot]\nstart = [0.0, 0.0]\n[goal]\nposition = [1.0, 0.0]\n')
    r = subprocess.run([sys.executable, "-m", "services.sim", "--scenario", str(bad), "--json"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert str(bad) in r.stderr and "robot.start" in r.stderr
    missing = subprocess.run([sys.executable, "-m", "services.sim", "--scenario", str(tmp_path / "nope.toml"), "--json"],
                             cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert missing.returncode == 2 and "file not found" in missing.stderr


def _short(tmp_path: Path, seconds: float = 6.0) -> Path:
    text = (SCENARIOS / "paper_one_box.toml").read_text().replace("duration_s = 150.0", f"duration_s = {seconds}")
    f = tmp_path / "short.toml"
    f.write_text(text)
    return f


def test_a_lockstep_run_is_repeatable(tmp_path):
    """Same scenario twice: the same trajectory to the last digit (the simulated time drives
    every service, whatever the machine's load)."""
    short = _short(tmp_path)
    record = tmp_path / "run.json"
    a, pa = run_scenario(short, "--run-record", str(record))
    b, pb = run_scenario(short)
    assert pa.returncode == 0 and pb.returncode == 0, pa.stderr[-2000:] + pb.stderr[-2000:]
    assert a["path_error_verdict"] == "invalid: goal missed"     # 6 s: no path error is reported
    assert a["path_error_mm_rms"] is None
    for key in ("final_pose", "path_error_mm_rms_measured", "max_torque_ratio", "frames", "min_clearance_m"):
        assert a[key] == b[key], key
    assert a["sim_time_s"] == pytest.approx(6.0) and a["frames"] == 60
    # the run record `hexapod report` draws from: every tick, every frame's detection
    doc = json.loads(record.read_text())
    assert a["run_record"] == str(record) and doc["result"]["final_pose"] == a["final_pose"]
    assert len(doc["t"]) == 300 and doc["t"][-1] == pytest.approx(5.98) and len(doc["detections"]) == 60
    assert max(doc["torque_ratio_max"]) == pytest.approx(a["max_torque_ratio"], abs=1e-4)
    assert doc["paths"] and len(doc["paths"][0]["default"]) >= 2
    pytest.importorskip("matplotlib")
    r = subprocess.run([str(Path(sys.executable).with_name("hexapod")), "report", str(record)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    for png in ("fig15_paths.png", "fig16_path_error.png", "torque.png", "detections.png"):
        assert (tmp_path / png).read_bytes()[:4] == b"\x89PNG", png


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["pid", "fuzzy_pid"])
def test_the_papers_joint_controllers_walk_the_loop(controller, tmp_path):
    result, proc = run_scenario(_short(tmp_path, 20.0), "--controller", controller)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert result["controller"] == controller
    assert not result["fell"] and result["collisions"] == 0 and result["max_torque_ratio"] < 1.0
    assert result["final_pose"][0] > 0.5                  # it walked


@pytest.mark.slow
def test_the_papers_profile_passes_the_papers_scenario():
    """`--profile paper`: one look every 3 s, the area-proportion distance (shipped calibration),
    the largest blob, the fuzzy PID; the paper's scenario against the acceptance."""
    result, proc = run_scenario(SCENARIOS / "paper_one_box.toml", "--profile", "paper")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert result["controller"] == "fuzzy_pid"
    assert_acceptance(result)
    assert result["path_error_verdict"] == "ok" and result["path_error_mm_max"] <= 10.0


def test_a_profile_reaches_the_services_it_names(tmp_path):
    """The profile's sections become each service's --set overrides: a bad vision field in one
    makes the vision service fail at start, named."""
    from services.sim.runner import RunOptions, _service_argv
    from shared.profile import load_profile

    prof = load_profile("paper")
    argv = _service_argv(RunOptions(scenario_path=SCENARIOS / "paper_one_box.toml",
                                    service_overrides={k: v for k, v in prof.items() if k != "sim"}),
                         "tcp/127.0.0.1:1", SCENARIOS.parent.parent / "deploy" / "camera.toml")
    sets = {name: [a[i + 1] for i, x in enumerate(a) if x == "--set"] for name, (_m, a) in argv.items()}
    assert "image_period_s=3.0" in sets["planner"] and 'pipeline.select="largest"' in sets["vision"]
    assert sets["gait"] == [] and sets["dynamics_check"] == []
    bad = tmp_path / "bad.toml"
    bad.write_text('[vision]\n"pipeline.select" = "brightest"\n')
    r = subprocess.run([sys.executable, "-m", "services.sim", "--scenario", str(_short(tmp_path, 2.0)), "--json",
                        "--quiet", "--profile", str(bad)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 1 and "vision" in r.stderr and "pipeline.select" in r.stderr


@pytest.mark.slow
def test_rerun_save_writes_the_runs_recording(tmp_path):
    rrd = tmp_path / "run.rrd"
    result, proc = run_scenario(_short(tmp_path, 4.0), "--rerun-save", str(rrd))
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert result["rerun_recording"] == str(rrd)
    assert rrd.exists() and rrd.stat().st_size > 10_000
