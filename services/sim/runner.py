"""`hexapod sim --scenario FILE --json`: the whole closed loop, headless, in lockstep, scored.

sim camera -> vision -> planner -> gait -> simulated servos, every service its own process over
Zenoh: this process starts a router and the services as children (each a client of that
router, `--clock sim`), runs the sim itself as the lockstep master (services.sim.lockstep), and
scores the run on the true state (services.sim.metrics). Progress goes to stderr; the last
stdout line is one JSON object (the README's "The JSON result"). The run ends when the planner has stopped at
the goal (plus `end_after_goal_s`), when the robot fell, or after the scenario's duration_s.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from services.sim.config import SimConfig
from services.sim.metrics import PathScore, goal_reached, realtime_factor
from shared.bus import CONGESTION_ENV, DEPLOY_DIR
from shared.keys import Keys
from shared.procs import Children, describe_exit, free_port, wait_port

log = logging.getLogger("sim")


# Children of a lockstep run publish with congestion control BLOCK (shared.bus.CONGESTION_ENV),
# and run OpenCV and OpenBLAS on their own thread: the run's processes already take every core,
# and a worker pool only adds wake-ups beside them (vision's OpenCV workers took about 0.4 ms of
# CPU a control period, for nothing; the results are the same on one thread).
LOCKSTEP_ENV = {CONGESTION_ENV: "block", "OPENCV_FOR_THREADS_NUM": "1", "OPENBLAS_NUM_THREADS": "1"}


class ChildFailed(RuntimeError):
    def __init__(self, name: str, code: int, tail: str):
        self.name, self.code, self.tail = name, code, tail
        super().__init__(f"service {name} {describe_exit(code)}")


@dataclass
class RunOptions:
    scenario_path: Path
    controller: str = "pd"
    rerun_save: Path | None = None
    robot_id: str = "hexapod"
    sim_config: SimConfig = field(default_factory=SimConfig)
    planner_config: Path | None = DEPLOY_DIR / "planner.toml"
    camera_file: Path | None = None
    log_dir: Path | None = None          # services' logs (default: a temporary folder, kept on failure)
    progress_every_s: float = 5.0        # simulated seconds between progress lines (0: none)
    planner_overrides: tuple[str, ...] = ()
    service_overrides: dict[str, tuple[str, ...]] = field(default_factory=dict)   # service -> --set items (a profile)
    service_log_level: str = "WARNING"
    commands: dict[str, list[str]] = field(default_factory=dict)   # service -> argv replacing `python -m module`
    trace: Path | None = None            # CSV, one row per control period: truth, odometry, path error
    record: Path | None = None           # MCAP recording of every key (`hexapod record`), started before the run
    run_record: Path | None = None       # JSON run record for `hexapod report` (services/sim/report.py)


def _service_argv(opts: RunOptions, endpoint: str, camera_path: Path) -> dict[str, tuple[str, list[str]]]:
    common = ["--clock", "sim", "--zenoh-mode", "client", "--connect", endpoint,
              "--robot-id", opts.robot_id, "--log-level", opts.service_log_level]
    planner = [*common, "--scenario", str(opts.scenario_path), "--camera", str(camera_path)]
    if opts.planner_config is not None and Path(opts.planner_config).exists():
        planner += ["--config", str(opts.planner_config)]
    for o in (*opts.service_overrides.get("planner", ()), *opts.planner_overrides):
        planner += ["--set", o]
    start = [str(v) for v in load_start(opts.scenario_path)]
    services = {
        # the sim spawns the robot standing at the scenario's start: the gait holds that stance
        # and dead-reckons from there
        "gait": ("services.gait", [*common, "--start", "stand", "--start-pose", *start]),
        "planner": ("services.planner", planner),
        "vision": ("services.vision", [*common, "--camera", str(camera_path)]),
        "dynamics_check": ("services.dynamics_check", list(common)),
    }
    if opts.rerun_save is not None:
        services["dashboard"] = ("services.dashboard", [*common, "--save", str(opts.rerun_save),
                                                        "--scenario", str(opts.scenario_path),
                                                        "--camera", str(camera_path)])
    if opts.record is not None:
        services["recorder"] = ("services.record", [str(opts.record), "--zenoh-mode", "client", "--connect", endpoint,
                                                    "--robot-id", opts.robot_id, "--log-level",
                                                    opts.service_log_level])
    for name, (_module, argv) in services.items():
        if name != "planner":
            for o in opts.service_overrides.get(name, ()):
                argv += ["--set", o]
    return services


def load_start(path) -> tuple[float, float, float]:
    from shared.scenario import load_scenario
    return tuple(load_scenario(path).robot.start)


def run_closed_loop(opts: RunOptions, *, progress=None) -> dict:
    """Run one scenario; returns the result dict (the README's "The JSON result").

    Raises ConfigError for a bad scenario or camera file, ChildFailed / LockstepTimeout when
    the loop could not run."""
    from services.sim.lockstep import LockstepMaster, make_reliable
    from services.sim.robot import SimRobot
    from shared.bus import ZenohBus, ZenohOptions
    from shared.camera import DEFAULT_CAMERA_FILE, load_camera_file
    from shared.scenario import load_scenario

    say = progress if progress is not None else (lambda msg: print(msg, file=sys.stderr, flush=True))
    t_start = time.monotonic()
    scenario = load_scenario(opts.scenario_path)
    camera_path = Path(opts.camera_file) if opts.camera_file else DEFAULT_CAMERA_FILE
    camera = load_camera_file(camera_path)
    cfg = opts.sim_config
    cfg = dataclasses.replace(cfg, servo=dataclasses.replace(cfg.servo, controller=opts.controller))
    services_wanted = tuple(s for s in cfg.lockstep.services)
    if opts.rerun_save is not None and "dashboard" not in services_wanted:
        services_wanted += ("dashboard",)
    if opts.record is not None and "recorder" not in services_wanted:
        services_wanted += ("recorder",)         # the run starts once the recorder subscribes
    cfg = dataclasses.replace(cfg, lockstep=dataclasses.replace(cfg.lockstep, services=services_wanted))

    own_logs = opts.log_dir is None
    log_dir = Path(tempfile.mkdtemp(prefix="hexapod-sim-")) if own_logs else Path(opts.log_dir)
    children = Children(log_dir)
    keys = Keys(opts.robot_id)
    bus = master = trace = sim = None
    ok = False
    try:
        port = free_port()
        endpoint = f"tcp/127.0.0.1:{port}"
        router = children.python("router", "services.router", ["--listen", endpoint], env=LOCKSTEP_ENV)
        wait_port(port, router)
        extra = {n: ("", [endpoint]) for n in opts.commands
                 if n not in ("gait", "planner", "vision", "dynamics_check", "dashboard", "recorder")}
        for name, (module, argv) in {**_service_argv(opts, endpoint, camera_path), **extra}.items():
            if name in opts.commands:
                children.start(name, [*opts.commands[name], *argv], env=LOCKSTEP_ENV)
            else:
                children.python(name, module, argv, env=LOCKSTEP_ENV)
        say(f"sim: {scenario.name!r}: services starting (router {endpoint}, logs {log_dir}); building the world")

        def check() -> None:
            failed = children.poll()
            if failed is not None:
                child, code = failed
                raise ChildFailed(child.name, code, child.tail())

        sim = SimRobot(scenario, cfg, camera_file=camera)
        os.environ[CONGESTION_ENV] = "block"
        bus = ZenohBus.open(ZenohOptions(mode="client", connect=(endpoint,)))
        score = PathScore()
        state = {"planner": "", "goal_at": None}
        rec = RunRecord() if opts.run_record is not None else None

        def on_message(name: str, msg) -> None:
            if rec is not None:
                rec.message(name, msg, master.t if master is not None else 0.0)
            if name == "path":
                score.set_path(msg.default_path, msg.avoid_path)
                if msg.state != state["planner"]:
                    state["planner"] = msg.state
                    if msg.state == "goal" and state["goal_at"] is None:
                        state["goal_at"] = msg.stamp

        odo_err = [0.0]
        trace = open(opts.trace, "w") if opts.trace else None
        if trace is not None:
            trace.write("t,x,y,yaw,odo_x,odo_y,odo_yaw,path_error_m,planner_state,vx_cmd,vy_cmd,wz_cmd\n")

        def on_period(t: float, truth: dict) -> None:
            p = truth["pose"][:2]
            e = score.update(t, p)
            if rec is not None:
                rec.period(t, truth["pose"], e, float(np.max(sim.period_peak)), state["planner"])
            odo = master.last_odometry if master is not None else None
            if odo is not None:
                odo_err[0] = max(odo_err[0], float(np.hypot(*(odometry_in_world(odo, scenario) - p))))
            if trace is not None:
                o = odo.pose if odo is not None else np.zeros(6)
                c = master.last_cmd
                cv = (c.vx_mps, c.vy_mps, c.yaw_rate_radps) if c is not None else (0.0, 0.0, 0.0)
                trace.write(f"{t:.3f},{p[0]:.5f},{p[1]:.5f},{truth['pose'][5]:.5f},{o[0]:.5f},{o[1]:.5f},{o[5]:.5f},"
                            f"{(e if e is not None else 0.0):.5f},{state['planner']},{cv[0]:.4f},{cv[1]:.4f},{cv[2]:.4f}\n")

        master = LockstepMaster(sim, bus, keys, cfg, on_message=on_message, check=check,
                                reliable=make_reliable(bus), on_period=on_period)
        master.wait_services()
        t_loop = time.monotonic()
        startup_s = t_loop - t_start
        say(f"sim: all services up after {startup_s:.1f} s; running (controller {opts.controller})")
        next_progress = opts.progress_every_s
        end_at = scenario.duration_s
        while master.t < end_at - 1e-9:
            master.step(ahead=master.t + cfg.control_period_s < end_at - 1e-9)
            t = master.t
            if state["goal_at"] is not None:
                end_at = min(end_at, state["goal_at"] + cfg.end_after_goal_s)
            if sim.meas.fell:
                end_at = min(end_at, (sim.meas.fell_at_s or t) + 1.0)
            if opts.progress_every_s > 0 and t >= next_progress - 1e-9:
                next_progress += opts.progress_every_s
                pose = sim.truth()["pose"]
                wall = time.monotonic() - t_loop
                say(f"sim: t={t:6.1f} s  x={pose[0]:6.3f} y={pose[1]:6.3f} m  planner {state['planner'] or '-':8s} "
                    f"path err {1e3 * (score.samples[-1][1] if score.samples else 0.0):5.1f} mm  "
                    f"rtf {realtime_factor(t, wall):4.2f}")
        wall_s = time.monotonic() - t_loop
        final = sim.truth()["pose"]
        m = sim.meas
        goal_xy = scenario.goal.position
        reached = goal_reached(final[:2], goal_xy, scenario.goal.tolerance_m)
        paths = score.report(collisions=int(m.contact_events), goal_reached=reached, fell=bool(m.fell))
        result = {
            "scenario": scenario.name,
            "file": str(opts.scenario_path),
            "goal_reached": reached,
            "collisions": int(m.contact_events),
            "min_clearance_m": round(m.min_clearance_m, 4) if math.isfinite(m.min_clearance_m) else None,
            "path_error_mm_max_3s": paths.pop("path_error_mm_max_3s"),
            "path_error_mm_rms": paths.pop("path_error_mm_rms"),
            "fell": bool(m.fell),
            "max_torque_ratio": round(m.max_torque_ratio, 4),
            "sim_time_s": round(master.t, 3),
            "wall_time_s": round(wall_s, 3),
            "realtime_factor": round(realtime_factor(master.t, wall_s), 3),
            "controller": opts.controller,
            "goal_distance_m": round(float(np.hypot(final[0] - goal_xy[0], final[1] - goal_xy[1])), 4),
            "final_pose": [round(float(v), 4) for v in (final[0], final[1], final[5])],
            "planner_state": state["planner"],
            **paths,
            "odometry_drift_mm_max": round(1e3 * odo_err[0], 3),
            "contact_steps": int(m.contact_steps),
            "frames": master.stats.frames,
            "lockstep_violations": master.stats.violations,
            "lockstep_resends": master.stats.resends,
            "startup_s": round(startup_s, 3),
            "time_s": {k: round(v, 2) for k, v in sorted({**master.stats.waits,
                                                            "render_process": sim.render_time_s}.items())},
            "camera_latency_s": cfg.camera_latency_s,
            "camera_rate_hz": cfg.camera_rate_hz if cfg.camera else 0.0,
            "rerun_recording": str(opts.rerun_save) if opts.rerun_save else None,
            "mcap_recording": str(opts.record) if opts.record else None,
        }
        if rec is not None:
            rec.write(opts.run_record, result, scenario)
            result["run_record"] = str(opts.run_record)
        ok = True
        return result
    finally:
        try:
            if trace is not None:
                trace.close()
            if master is not None:
                master.close()
            if bus is not None:
                bus.close()
            if sim is not None:
                sim.close()
        finally:                                 # the services stop whatever the closes above raise
            codes = children.stop()
        if opts.rerun_save is not None and codes.get("dashboard") not in (0, None):
            say(f"sim: the dashboard {describe_exit(codes['dashboard'])} while closing the recording")
        if opts.record is not None and codes.get("recorder") not in (0, None):
            say(f"sim: the recorder {describe_exit(codes['recorder'])} while closing {opts.record}")
        if own_logs and ok:
            shutil.rmtree(log_dir, ignore_errors=True)
        elif own_logs:
            say(f"sim: service logs kept in {log_dir}")


class RunRecord:
    """What `hexapod report` draws a run from, gathered tick by tick: the true pose, the path
    error, the peak |tau| / stall of every control period, each detection, and every change of
    the planned path. Written as one JSON file (format "hexapod-run-record/1")."""

    def __init__(self):
        self.t, self.pose, self.err, self.torque, self.state = [], [], [], [], []
        self.detections: list[list] = []          # t, obstacle, distance_m, distance_area_m, bearing_rad
        self.paths: list[dict] = []               # {"t", "default", "avoid"} at every change
        self._last_path = None

    def message(self, name: str, msg, t: float) -> None:
        if name == "obstacle":
            self.detections.append([float(msg.stamp), bool(msg.obstacle), msg.distance_m, msg.distance_area_m,
                                    msg.bearing_rad if msg.obstacle else None])
        elif name == "path":
            key = (np.asarray(msg.default_path).tobytes(), np.asarray(msg.avoid_path).tobytes())
            if key != self._last_path:
                self._last_path = key
                self.paths.append({"t": float(msg.stamp), "default": np.asarray(msg.default_path).tolist(),
                                   "avoid": np.asarray(msg.avoid_path).tolist()})

    def period(self, t: float, pose, err: float | None, torque_ratio: float, planner_state: str) -> None:
        self.t.append(round(float(t), 4))
        self.pose.append([round(float(v), 5) for v in (pose[0], pose[1], pose[5])])
        self.err.append(None if err is None else round(float(err), 6))
        self.torque.append(round(torque_ratio, 4))
        self.state.append(planner_state)

    def write(self, path, result: dict, scenario) -> None:
        doc = {"format": "hexapod-run-record/1", "result": result, "scenario": scenario.name,
               "goal": list(scenario.goal.position), "goal_tolerance_m": scenario.goal.tolerance_m,
               "obstacles": [{"center": list(o.center), "size": list(o.size), "yaw": o.yaw} for o in scenario.obstacles],
               "default_path": np.asarray(scenario.default_path(), dtype=float).tolist(),
               "t": self.t, "pose": self.pose, "path_error_m": self.err, "torque_ratio_max": self.torque,
               "planner_state": self.state, "detections": self.detections, "paths": self.paths}
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(doc, default=float))


def odometry_in_world(odo, scenario) -> np.ndarray:
    """The odometry position in W (the gait's odometry starts at the scenario's start pose)."""
    return np.asarray(odo.pose[:2], dtype=float)
