"""`hexapod sweep`, local mode: real closed-loop runs (`hexapod sim --json`, each its own process
tree with its own router and robot id), two at once, summarized.

Two tiny generated courses (0.6-0.7 m, one box beside the path) and a third run that cannot reach
its goal in time (one of those courses with duration_s = 2 s): the summary counts 2 successes and
1 failure, names its reason and keeps its run record. Counts and fields are asserted, never speed.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("pydrake")

from services.courses.__main__ import write_courses
from services.sweep.summary import METRICS
from tests.conftest import ROOT

TINY = ["distance_m=[0.6,0.7]", "box_count=[1,1]", "start_clear_m=0.25", "goal_clear_m=0.25",
        "box_lateral_m=[0.45,0.55]", "start_heading_offset_deg=[0.0,0.0]", "waypoint_probability=0.0"]


def test_a_local_sweep_of_two_tiny_courses_and_a_failing_run(tmp_path):
    courses = tmp_path / "courses"
    write_courses(4, 2, courses, TINY)
    text = (courses / "course_0001.toml").read_text()
    late = tmp_path / "no_time.toml"
    late.write_text(re.sub(r"(?m)^duration_s = .*$", "duration_s = 2.0", text))
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "services.cli", "sweep", str(courses), str(late), "--jobs", "2",
                        "--out", str(out), "--json"], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s == json.loads((out / "summary.json").read_text())
    assert (s["runs"], s["succeeded"], s["failed"], s["errors"]) == (3, 2, 1, 0), s
    assert s["success_rate"] == pytest.approx(2 / 3, abs=1e-3)
    lo, hi = s["success_rate_ci95"]
    assert 0.0 < lo < 2 / 3 < hi < 1.0
    assert set(s["distributions"]) == set(METRICS)
    for key in ("path_error_mm_max_3s", "min_clearance_m", "max_torque_ratio", "sim_time_s"):
        d = s["distributions"][key]
        assert d["n"] >= 2 and d["min"] <= d["median"] <= d["p90"] <= d["max"], (key, d)
    assert s["distributions"]["max_torque_ratio"]["max"] < 1.0
    # the two courses: their seed and index from index.json, each run's result saved, nothing else kept
    ok = [run for run in s["run_list"] if run["success"]]
    assert sorted((run["seed"], run["index"]) for run in ok) == [(4, 0), (4, 1)]
    assert all(run["attempts"] == 1 for run in s["run_list"])
    # the failure: its reason, its file, and its run record kept (a report can be drawn from it)
    (fail,) = s["failures"]
    assert fail["file"] == str(late) and fail["reason"].startswith("goal missed") and fail["seed"] is None
    record = json.loads(open(fail["recording"]).read())
    assert record["format"] == "hexapod-run-record/1" and record["result"]["sim_time_s"] <= 2.0 + 0.05
    kept = sorted(p.name for p in (out / "runs").iterdir())
    assert kept == sorted(["course_0000.json", "course_0000.log", "course_0001.json", "course_0001.log",
                           "no_time.json", "no_time.log", "no_time.run.json"])
    for name in ("course_0000", "course_0001"):
        res = json.loads((out / "runs" / f"{name}.json").read_text())
        assert res["goal_reached"] and res["collisions"] == 0 and not res["fell"]
    # isolation: every run its own robot id and its own router port (the port is in its log)
    assert len({run["robot_id"] for run in s["run_list"]}) == 3
    ports = {re.search(r"router tcp/127\.0\.0\.1:(\d+)", open(run["log"]).read()).group(1) for run in s["run_list"]}
    assert len(ports) == 3


def test_a_bad_input_is_one_line_naming_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nduration_s = 10.0\n[robot]\nstart = [0.0, 0.0]\n[goal]\nposition = [1.0, 0.0]\n')
    r = subprocess.run([sys.executable, "-m", "services.cli", "sweep", str(bad)], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2 and str(bad) in r.stderr and "robot.start" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "services.cli", "sweep", str(tmp_path / "none")], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "no such file or folder" in r.stderr


def test_a_run_past_its_limit_is_stopped_whole_retried_and_reported_as_an_error(tmp_path):
    # 4 m: about 80 s of walking, which no machine runs in 8 s (a tiny course can: on a fast
    # day one ended in 7.7 s, the limit then falling in the sim's own stop)
    write_courses(4, 1, tmp_path / "c", [*TINY, "distance_m=[4.0,4.0]"])
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "services.cli", "sweep", str(tmp_path / "c"), "--timeout-s", "8",
                        "--retries", "1", "--out", str(out), "--json", "--record-failed"], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert (s["runs"], s["succeeded"], s["errors"]) == (1, 0, 1)
    (fail,) = s["failures"]
    assert fail["attempts"] == 2 and "limit of 8 s" in fail["reason"] and (fail["seed"], fail["index"]) == (4, 0)
    # nothing of either attempt is left (8 s: its services were started, the world being built):
    # no process carries their robot ids (sweep<pid>-0-1, -0-2)
    robot_id = s["run_list"][0]["robot_id"]
    assert robot_id.endswith("-0-2")
    left = subprocess.run(["pgrep", "-af", "--", f"--robot-id {robot_id[:-1]}"], capture_output=True, text=True)
    assert left.returncode == 1 and left.stdout.strip() == "", \
        (left.stdout, open(s["run_list"][0]["log"]).read()[-4000:])


def test_a_sweep_stopped_by_sigterm_stops_its_runs_whole(tmp_path):
    write_courses(4, 1, tmp_path / "c", TINY)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "services.cli", "sweep", str(tmp_path / "c"), "--out", str(out)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    log = out / "runs" / "course_0000.log"
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline and not (log.exists() and "services starting" in log.read_text()):
        time.sleep(0.2)
    assert log.exists() and "services starting" in log.read_text(), "the run never started its services"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in err, err[-2000:]
    time.sleep(1.0)
    left = subprocess.run(["pgrep", "-f", "--", f"--robot-id sweep{proc.pid}-"], capture_output=True, text=True)
    assert left.returncode == 1, left.stdout
