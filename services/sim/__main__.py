"""`hexapod sim`: the Drake stand-in for the robot (servos, body, camera), and the scenario runner.

Service (`hexapod sim [--scenario FILE]`, or `python -m services.sim`; the keys it uses end
this help): `gait/joints` are the simulated servos' references; `camera/image` is the robot's
camera (RgbdSensor, RenderEngineVtk), 640 x 480, bgr8 or jpeg; `state/truth` (the true body
pose, twist, feet in W and robot-obstacle contacts) is for the dashboard and scoring only;
`sim/clock` only with --clock sim, where the sim is the lockstep master and every service
started with --clock sim ticks on it.
  --clock real (default): the physics is paced by the wall clock. --clock sim: lockstep (see
  services/sim/lockstep.py); run the other services with --clock sim as Zenoh clients of one
  router (hexapod up --clock sim does that).

Scenario runner (`hexapod sim --scenario FILE --json [--controller NAME] [--rerun-save FILE.rrd]
[--record FILE.mcap]`):
  runs the whole closed loop headless (sim camera -> vision -> planner -> gait -> simulated
  servos), every service its own process over Zenoh, in lockstep, as fast as the machine allows;
  progress on stderr, and as the last stdout line one JSON object: goal_reached, collisions,
  min_clearance_m (null without obstacles), path_error_mm_max_3s, path_error_mm_rms, fell,
  max_torque_ratio, sim_time_s, wall_time_s, realtime_factor, controller, and more
  (path_error_mm_max every tick, default_path_error_mm_max outside avoidance; every path error
  null, with path_error_verdict saying why, after a collision, a missed goal or a fall). Exit code 0
  when it ran, whatever the outcome; 2 for a bad scenario / config file (file, field, why); 1
  when the loop could not run (a service died or stopped answering: named, with its log).

Controllers (--controller): pd (a hobby servo: position loop limited to stall torque and
no-load speed), pid and fuzzy_pid (the paper's eq. 38-46, shared/control.py).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import signal
import sys
from pathlib import Path

from services.sim.config import CONTROLLERS, DEFAULT_CONFIG, SimConfig, load_sim_config
from shared.bus import DEPLOY_DIR
from shared.camera import add_camera_argument, camera_file_path
from shared.config import ConfigError
from shared.procs import stop_on_signals
from shared.service import common_arguments, config_error_exit, setup_logging

log = logging.getLogger("sim")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hexapod sim", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    from services.sim.node import SimNode

    common_arguments(p, config_help=f"sim config (TOML; default {DEFAULT_CONFIG.relative_to(DEPLOY_DIR.parent)})",
                     node=SimNode, set_example="camera_rate_hz=5",
                     robot_unused="the sim simulates the packaged robot (drake_model/hexapod.urdf, made from shared/robot.toml)")
    p.add_argument("--scenario", metavar="FILE.toml", default=None,
                   help="scenario file (drake_model/scenarios/); service mode: default the config's scenario")
    p.add_argument("--json", action="store_true",
                   help="run the whole closed loop headless in lockstep and print one JSON result line")
    p.add_argument("--controller", choices=CONTROLLERS, default=None,
                   help="simulated joint controller (default: the config's servo.controller, pd)")
    p.add_argument("--record", metavar="FILE.mcap", default=None,
                   help="with --json: also record every key with `hexapod record FILE.mcap` (replay: hexapod replay)")
    p.add_argument("--rerun-save", metavar="FILE.rrd", default=None,
                   help="with --json: also record the run with `hexapod dashboard --save FILE.rrd`")
    add_camera_argument(p)
    p.add_argument("--planner-config", metavar="PLANNER.toml", default=str(DEPLOY_DIR / "planner.toml"),
                   help="with --json: the planner's config (default deploy/planner.toml)")
    p.add_argument("--log-dir", metavar="DIR", default=None,
                   help="with --json: keep the services' logs here (default: a temporary folder, kept on failure)")
    p.add_argument("--quiet", action="store_true", help="with --json: no progress lines on stderr")
    p.add_argument("--run-record", metavar="RUN.json", default=None,
                   help="with --json: also write the run record `hexapod report` draws its figures from")
    p.add_argument("--profile", metavar="NAME", default=None,
                   help="a set of settings for the sim and, with --json, the services it starts "
                        "(deploy/profiles/NAME.toml; 'paper': the paper's own: one look every 3 s, the "
                        "area-proportion distance, the largest blob, the fuzzy PID)")
    return p


def _camera_path(args, cfg: SimConfig) -> Path:
    return camera_file_path(args.camera, cfg.camera_file, args.config)


def run_json(args, cfg: SimConfig) -> int:
    from services.sim.lockstep import LockstepTimeout
    from services.sim.runner import ChildFailed, RunOptions, run_closed_loop
    from shared.camera import load_camera_file
    from shared.scenario import load_scenario

    scenario_path = Path(args.scenario)
    camera_path = _camera_path(args, cfg)
    try:
        load_scenario(scenario_path)           # fail fast, before any process starts
        load_camera_file(camera_path)
    except ConfigError as exc:
        return config_error_exit(exc)
    controller = args.controller or cfg.servo.controller
    opts = RunOptions(scenario_path=scenario_path, controller=controller,
                      rerun_save=Path(args.rerun_save) if args.rerun_save else None,
                      record=Path(args.record) if args.record else None,
                      robot_id=args.robot_id or cfg.robot_id, sim_config=cfg,
                      planner_config=Path(args.planner_config) if args.planner_config else None,
                      camera_file=camera_path, log_dir=Path(args.log_dir) if args.log_dir else None,
                      progress_every_s=0.0 if args.quiet else 5.0, service_overrides=args.service_overrides,
                      run_record=Path(args.run_record) if args.run_record else None)

    signalled: list[int] = []

    def on_signal(signum, _frame):
        signalled.append(signum)
        raise KeyboardInterrupt(f"signal {signum}")

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    try:
        result = run_closed_loop(opts)
    except ConfigError as exc:
        return config_error_exit(exc)
    except ChildFailed as exc:
        print(f"error: {exc}; the end of its log:\n{exc.tail}", file=sys.stderr)
        print(json.dumps({"error": str(exc), "service": exc.name, "controller": controller}))
        return 1
    except LockstepTimeout as exc:
        print(f"error: {exc}", file=sys.stderr)
        print(json.dumps({"error": str(exc), "service": exc.service, "controller": controller}))
        return 1
    except KeyboardInterrupt:
        print("sim: interrupted; services stopped", file=sys.stderr)
        return 130
    except Exception:
        if signalled:       # interrupted inside an import (pydrake's raises ImportError for it)
            print("sim: interrupted; services stopped", file=sys.stderr)
            return 130
        raise
    print(json.dumps(result), flush=True)
    return 0


def run_service_mode(args, cfg: SimConfig) -> int:
    from services.sim.robot import SimRobot
    from shared.camera import load_camera_file
    from shared.scenario import load_scenario

    scenario_file = args.scenario or cfg.scenario
    if not scenario_file:
        print("error: hexapod sim needs a scenario: --scenario FILE (or `scenario` in the sim config)", file=sys.stderr)
        return 2
    try:
        scenario = load_scenario(scenario_file)
        camera = load_camera_file(_camera_path(args, cfg))
    except ConfigError as exc:
        return config_error_exit(exc)
    if args.controller:
        cfg = dataclasses.replace(cfg, servo=dataclasses.replace(cfg.servo, controller=args.controller))
    sim = SimRobot(scenario, cfg, camera_file=camera)
    robot_id = args.robot_id or cfg.robot_id
    try:
        if args.clock == "sim":
            return run_lockstep_service(args, cfg, sim, scenario, robot_id)
        from services.sim.node import SimNode
        from shared.service import run_service
        return run_service(SimNode(sim, cfg), args, robot_id)
    finally:
        sim.close()                  # stops the camera process


def run_lockstep_service(args, cfg: SimConfig, sim, scenario, robot_id: str) -> int:
    """The sim as lockstep master for services started elsewhere (hexapod up --clock sim)."""
    from services.sim.lockstep import LockstepMaster, LockstepTimeout, make_reliable
    from shared.bus import ZenohBus, ZenohOptions
    from shared.keys import Keys

    keys = Keys(robot_id)
    bus = ZenohBus.open(ZenohOptions.from_args(args))
    token = bus.declare_token(keys.alive("sim"))
    stop = stop_on_signals()
    master = LockstepMaster(sim, bus, keys, cfg, reliable=make_reliable(bus))
    try:
        log.info("lockstep master: waiting for %s", ", ".join(cfg.lockstep.services))
        master.wait_services()
        while not stop.is_set() and master.t < scenario.duration_s:
            master.step()
            if master.last_path is not None and master.last_path.state == "goal" and \
                    master.t > master.last_path.stamp + cfg.end_after_goal_s:
                break
        log.info("lockstep run over at t=%.2f s (%d steps, %d violations)", master.t, master.stats.steps,
                 master.stats.violations)
        return 0
    except LockstepTimeout as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    finally:
        master.close()
        token.close()
        bus.close()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level, "sim")
    try:
        profile = {}
        if args.profile:
            from shared.profile import load_profile
            profile = load_profile(args.profile)
        cfg = load_sim_config(args.config, [*profile.get("sim", ()), *args.overrides])
    except ConfigError as exc:
        return config_error_exit(exc)
    args.service_overrides = {k: v for k, v in profile.items() if k != "sim"}
    if args.json:
        if not args.scenario:
            print("error: --json needs --scenario FILE", file=sys.stderr)
            return 2
        return run_json(args, cfg)
    return run_service_mode(args, cfg)


if __name__ == "__main__":
    sys.exit(main())
