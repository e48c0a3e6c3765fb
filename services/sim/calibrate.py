"""`python -m services.sim.calibrate`: measure the stride calibration of the simulated robot.

The gait dead-reckons its odometry from the commanded (kinematic) stride. On the simulated robot
(as on a real one) the true stride differs: the foot spheres roll as the tibias turn during
stance (the sphere's centre, the gait's foot point, moves by radius x tibia rotation) and a
lifting foot drags a little. This walks the gait (shared.gait, in-process, no transport) on
the Drake robot forward, sideways, diagonally and backward at the planner's speed, and half a
turn on the spot at its turning rate, the commands smoothed as the planner smooths them, and
prints true / dead-reckoned distance and turn: the `odometry_scale` and `odometry_yaw_scale`
of the planner's config (deploy/planner.toml). Repeat it after changing the robot, the servos
or the gait.

`--area-images DIR` instead renders the sim camera's view of the paper's box (0.25 m, dark) at
known distances and prints the `hexapod vision calibrate` command that fits the paper's
area-proportion distance to them, with the paper's pipeline (`pipeline.method=paper`, the one
the paper profile detects with: a calibration holds only for the pipeline that measured its
areas): how deploy/paper_area_calibration.toml was made.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np


def _smoothed(cmd, n_walk: int, n_total: int, window: int = 25) -> np.ndarray:
    """The command held for n_walk ticks then zero, through the planner's moving average."""
    raw = np.zeros((n_total, 3))
    raw[:n_walk] = cmd
    padded = np.vstack([np.zeros((window, 3)), raw])
    kernel = np.ones(window) / window
    return np.stack([np.convolve(padded[:, j], kernel, mode="full")[window:window + n_total] for j in range(3)], axis=1)


def measure(cmd: tuple[float, float, float], seconds: float, sim_cfg=None) -> dict:
    from services.sim.config import SimConfig
    from services.sim.robot import SimRobot
    from shared.gait import Command, Gait
    from shared.scenario import Goal, RobotStart, Scenario

    cfg = sim_cfg if sim_cfg is not None else SimConfig(camera=False)
    scn = Scenario(name="calibration", duration_s=seconds + 5, robot=RobotStart(), goal=Goal(position=(1.0, 0.0)))
    sim = SimRobot(scn, cfg, render=False)
    gait = Gait()
    n_walk = int(round(seconds / cfg.control_period_s))
    n_stop = int(round(2.0 / cfg.control_period_s))
    out = gait.last
    cmds = _smoothed(cmd, n_walk, n_walk + n_stop)
    for k in range(n_walk + n_stop):
        out = gait.step(Command(*cmds[k])) if k else gait.last
        sim.set_targets(out.q, out.qd)
        sim.advance()
    truth = sim.truth()["pose"]
    odo = out.pose_W
    d_odo, d_true = math.hypot(odo[0], odo[1]), math.hypot(truth[0], truth[1])
    return {"cmd": list(cmd), "seconds": seconds,
            "stride_scale": d_true / d_odo if d_odo > 1e-6 else None,
            "yaw_scale": truth[5] / odo[5] if abs(odo[5]) > 1e-6 else None,
            "direction_error_deg": math.degrees(math.remainder(math.atan2(truth[1], truth[0]) - math.atan2(odo[1], odo[0]), 2 * math.pi))
            if d_odo > 1e-6 else None,
            "max_torque_ratio": sim.meas.max_torque_ratio}


AREA_DISTANCES_M = (0.4, 0.6, 0.8, 1.0, 1.3, 1.6, 2.0)


def area_images(out_dir, distances=AREA_DISTANCES_M, box_m: float = 0.25) -> list[tuple[str, float]]:
    """Camera frames of the simulated robot standing before the paper's box (a dark cube of
    `box_m`) whose near face is d ahead of the camera's ground point, for each d: the images
    `hexapod vision calibrate` fits the area-proportion distance to. Returns (file, d) pairs."""
    from pathlib import Path

    import cv2

    from services.sim.config import SimConfig
    from services.sim.robot import SimRobot
    from shared.camera import default_camera
    from shared.scenario import Goal, Obstacle, RobotStart, Scenario

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cam = default_camera()
    files = []
    for d in distances:
        x = cam.mount_x_m + d + 0.5 * box_m
        scn = Scenario(name="area calibration", duration_s=5.0, robot=RobotStart(), goal=Goal(position=(3.0, 0.0)),
                       obstacles=(Obstacle(center=(x, 0.0), size=(box_m, box_m, box_m), color=(0.1, 0.1, 0.1)),))
        sim = SimRobot(scn, SimConfig(), camera_file=cam)
        for _ in range(10):                      # 0.2 s: settled on its feet
            sim.advance()
        f = out / f"box_{1000 * d:04.0f}mm.png"
        cv2.imwrite(str(f), sim.render_bgr())
        sim.close()
        files.append((str(f), d))
    return files


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m services.sim.calibrate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--speed", type=float, default=0.06, help="walking speed (m/s, default 0.06: the planner's)")
    p.add_argument("--yaw-rate", type=float, default=0.25, help="turning rate (rad/s, default 0.25)")
    p.add_argument("--seconds", type=float, default=10.0, help="walking time of each measurement (default 10 s)")
    p.add_argument("--area-images", metavar="DIR", default=None,
                   help="instead: write camera frames of the paper's box at known distances to DIR and print "
                        "the `hexapod vision calibrate` command that fits the area-proportion distance to them")
    args = p.parse_args(argv)
    if args.area_images:
        files = area_images(args.area_images)
        print("hexapod vision calibrate " + " ".join(f for f, _ in files) + " --distances "
              + " ".join(f"{d:g}" for _, d in files) + " --set pipeline.method=paper -o deploy/paper_area_calibration.toml")
        return 0
    v, w = args.speed, args.yaw_rate
    c = v / math.sqrt(2.0)
    walks = [measure(cmd, args.seconds) for cmd in ((v, 0.0, 0.0), (0.0, v, 0.0), (c, c, 0.0), (-v, 0.0, 0.0))]
    turn = measure((0.0, 0.0, w), math.pi / w)             # half a turn on the spot (a start facing away)
    runs = walks + [turn]
    strides = [r["stride_scale"] for r in walks]
    yaws = [turn["yaw_scale"]]
    for r in runs:
        print(json.dumps(r), file=sys.stderr)
    print(json.dumps({"odometry_scale": round(float(np.mean(strides)), 4), "stride_scale_spread":
                      round(float(np.ptp(strides)), 4), "yaw_scale": round(float(np.mean(yaws)), 4)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
