"""`hexapod`: one command, a subcommand per service and tool.

Each subcommand is the `main(argv)` of a module, imported only when used, so a robot-side
subcommand (gait, servo-bridge, camera) never imports Drake, OpenCV or Rerun.
"""

from __future__ import annotations

import importlib
import sys

# subcommand -> (module with main(argv), one-line summary)
COMMANDS = {
    "vision": ("services.vision.__main__", "obstacle detection on camera frames (laptop side)"),
    "planner": ("services.planner.__main__", "path following and obstacle avoidance"),
    "gait": ("services.gait.__main__", "tripod / wave / ripple gait and inverse kinematics at 50 Hz (robot side)"),
    "dynamics-check": ("services.dynamics_check.__main__", "torque and speed verdicts on commanded motion"),
    "servo-bridge": ("services.servo_bridge.__main__", "joint targets to Pololu Maestro frames (robot side)"),
    "sim": ("services.sim.__main__", "the Drake stand-in for the robot; --scenario --json runs a closed loop"),
    "dashboard": ("services.dashboard.__main__", "Rerun live dashboard"),
    "camera": ("services.camera.__main__", "robot-side camera frame publisher (V4L2 / OpenCV capture)"),
    "up": ("services.up.__main__", "start a set of services as processes on this machine"),
    "router": ("services.router.__main__", "a Zenoh router (pub/sub, queries, liveliness) in this process"),
    "maestro-emulator": ("services.servo_bridge.emulator", "a Pololu Mini Maestro on a pty"),
    "topics": ("services.topics", "the key table: what each service publishes and subscribes (its node's declarations)"),
    "topic": ("services.introspect.topic", "the live bus: topic list | echo KEY | hz KEY | info KEY"),
    "node": ("services.introspect.node", "the services alive on the bus: node list | info SERVICE"),
    "param": ("services.introspect.param", "a running service's config: param get SERVICE [FIELD] | set SERVICE "
                                           "FIELD VALUE"),
    "courses": ("services.courses.__main__", "seeded obstacle courses (scenario files) with a passage for the robot"),
    "sweep": ("services.sweep.__main__", "many closed-loop runs (scenario files or a folder), N at once: success rate, distributions, failures"),
    "bench": ("services.bench.__main__", "performance figures as JSON"),
    "health": ("services.health.__main__", "is a service alive on the bus (its liveliness token)? the images' HEALTHCHECK"),
    "control-study": ("services.sim.study", "pd, pid and fuzzy_pid side by side on the Drake robot (laptop side)"),
    "sim-compare": ("services.sim.compare", "the shipped scenarios under two sets of sim settings, side by side"),
    "report": ("services.sim.report", "PNG figures of a run (paper Fig. 15-16, torque, detections) from its run record"),
    "certs": ("services.certs.__main__", "make the CA, robot and laptop certificates of the robot-laptop TLS link"),
    "teleop": ("services.teleop.__main__", "drive the robot by hand: terminal keys (also over SSH) or a gamepad"),
    "record": ("services.record.__main__", "record every key of a robot to an MCAP file"),
    "replay": ("services.record.replay", "republish an MCAP recording (its timing, faster, or in lockstep)"),
    "doctor": ("services.doctor.__main__", "check a setup (files, serial port, Maestro, camera, router, clock) "
                                           "and say what to fix"),
}


def usage() -> str:
    width = max(len(c) for c in COMMANDS)
    lines = ["usage: hexapod COMMAND [options]   (hexapod COMMAND --help for its options)", "", "commands:"]
    lines += [f"  {name:<{width}}  {summary}" for name, (_, summary) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"hexapod: unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    module_name = COMMANDS[name][0]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and (module_name == exc.name or module_name.startswith(exc.name + ".")):
            print(f"hexapod {name}: not available yet in this build ({module_name} is missing)", file=sys.stderr)
            return 3
        raise
    from shared.config import ConfigError
    try:
        return int(module.main(rest) or 0)
    except ConfigError as exc:          # e.g. a Zenoh config or TLS file found only when the bus opens
        print(f"hexapod {name}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
