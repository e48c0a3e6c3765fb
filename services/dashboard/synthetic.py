"""A synthetic robot: publishes every topic the dashboard draws, at its nominal rate, over Zenoh.

    python -m services.dashboard.synthetic --connect tcp/127.0.0.1:7447 --duration 10

A robot walks the straight default path along x_W at 5 cm/s with a tripod gait (joint targets
from `shared.kinematics.body_ik`), and a camera sees a dark box that grows as it comes nearer.
Rates (the key table, `hexapod topics`): gait/joints, gait/feet, dynamics/verdict, state/odometry, state/truth
50 Hz; camera/image (bgr8, deploy/camera.toml's size), vision/obstacle, planner/cmd 10 Hz; vision/debug and
servo/status 5 Hz; planner/path 1 Hz; one safety/estop release at the start. With
--clock sim the stamps are simulated seconds from 0 (the pace stays real time).

It is a way to look at the dashboard without the simulator, and the load of the dashboard's
own tests. On exit it prints one JSON object: messages published per topic and the duration.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time

import numpy as np

from shared.bus import ZenohBus, ZenohOptions, wait_for
from shared.camera import default_camera
from shared.keys import DEFAULT_ROBOT_ID, SERVICES, TOPICS, Keys
from shared.kinematics import body_ik, feet_B_to_W
from shared.messages import (CameraImage, DynamicsVerdict, EStop, GaitFeet, GaitJoints, ObstacleDetection, Odometry,
                             PlannerCmd, PlannerPath, ServoStatus, TeleopCmd, Truth, VisionDebug)
from shared.procs import stop_on_signals
from shared.robot import TRIPOD_A, default_robot

TICK_HZ = 50.0
# topic attribute -> publish every N ticks of 50 Hz
EVERY = {
    "gait_joints": 1, "gait_feet": 1, "dynamics_verdict": 1, "state_odometry": 1, "state_truth": 1,
    "camera_image": 5, "vision_obstacle": 5, "planner_cmd": 5,
    "vision_debug": 10, "servo_status": 10,
    "planner_path": 50, "teleop_cmd": 50,
}
SPEED_MPS = 0.05
STRIDE_M = 0.04
STEP_HEIGHT_M = 0.03
GAIT_PERIOD_S = 2.0 * STRIDE_M / SPEED_MPS     # a stance foot travels one stride in half a period
FRAME_W, FRAME_H = default_camera().width, default_camera().height     # the robot's camera's frames


class SyntheticRobot:
    """Messages of one tick at time t (s since the start), for the pure part of the generator."""

    def __init__(self):
        self.robot = default_robot()
        self.neutral = self.robot.neutral_feet_B
        self.seq = 0
        self._floor = np.full((FRAME_H, FRAME_W, 3), 185, dtype=np.uint8)

    def feet_B(self, t: float) -> tuple[np.ndarray, np.ndarray, float]:
        """Foot targets (6, 3) in B, stance flags, phase at time t (tripod gait)."""
        phase = (t / GAIT_PERIOD_S) % 1.0
        u = (2.0 * phase) % 1.0                      # progress within the half period
        a_swings = phase < 0.5
        feet = self.neutral.copy()
        stance = np.zeros(6, dtype=bool)
        for leg in range(1, 7):
            swing = (leg in TRIPOD_A) == a_swings
            i = leg - 1
            if swing:
                feet[i, 0] += STRIDE_M * (u - 0.5)
                feet[i, 2] += STEP_HEIGHT_M * math.sin(math.pi * u)
            else:
                feet[i, 0] += STRIDE_M * (0.5 - u)
                stance[i] = True
        return feet, stance, phase

    def pose(self, t: float) -> np.ndarray:
        return np.array([SPEED_MPS * t, 0.0, self.robot.stance.body_height_m, 0.0, 0.0, 0.0])

    def tick(self, k: int, t: float, stamp: float) -> list[tuple[str, object]]:
        out: list[tuple[str, object]] = []
        self.seq += 1
        seq = self.seq
        feet, stance, phase = self.feet_B(t)
        pose = self.pose(t)
        if k % EVERY["planner_path"] == 0:      # first: the path the other views measure against
            avoid = np.array([[pose[0], 0.0], [pose[0] + 0.5, 0.3]]) if t > 2.0 else np.zeros((0, 2))
            out.append(("planner_path", PlannerPath(stamp=stamp, seq=seq, avoid_path=avoid,
                                                    default_path=np.array([[0.0, 0.0], [3.0, 0.0]]),
                                                    state="avoid" if t > 2.0 else "follow")))
        if k % EVERY["gait_joints"] == 0:
            q = body_ik(feet, self.robot, clamp=True)
            out.append(("gait_joints", GaitJoints(stamp=stamp, seq=seq, q_rad=q, qd_radps=np.zeros(18), phase=phase,
                                                  stance=stance, state="walk", cmd_seq=seq)))
            tau = 0.2 + 0.1 * np.sin(np.arange(18) + t)
            ratio = np.abs(tau) / self.robot.stall_torque_Nm
            out.append(("dynamics_verdict", DynamicsVerdict(stamp=stamp, seq=seq, joints_seq=seq, tau_Nm=tau,
                                                            torque_ratio=ratio, speed_ratio=0.2 * np.ones(18),
                                                            verdict="ok", scale=1.0)))
        if k % EVERY["gait_feet"] == 0:
            poly = feet[stance, :2]
            order = np.argsort(np.arctan2(poly[:, 1], poly[:, 0]))
            poly = poly[order]
            margin = min(_edge_distance(np.zeros(2), poly[i], poly[(i + 1) % len(poly)]) for i in range(len(poly)))
            out.append(("gait_feet", GaitFeet(stamp=stamp, seq=seq, p_BF_B=feet, stance=stance, support_polygon_B=poly,
                                              com_B=np.zeros(2), stability_margin_m=margin)))
        if k % EVERY["state_truth"] == 0:
            true_pose = pose.copy()
            true_pose[1] += 0.004 * math.sin(0.7 * t)            # the real robot drifts a little
            feet_W = feet_B_to_W(feet, true_pose)
            out.append(("state_truth", Truth(stamp=stamp, seq=seq, pose=true_pose,
                                             twist=np.array([SPEED_MPS, 0, 0, 0, 0, 0.0]), p_WF_W=feet_W)))
        if k % EVERY["state_odometry"] == 0:
            out.append(("state_odometry", Odometry(stamp=stamp, seq=seq, pose=pose,
                                                   twist=np.array([SPEED_MPS, 0, 0, 0, 0, 0.0]))))
        if k % EVERY["camera_image"] == 0:
            frame, bbox = self.frame(t)
            out.append(("camera_image", CameraImage(stamp=stamp, seq=seq, width=FRAME_W, height=FRAME_H,
                                                    encoding="bgr8", data=frame.tobytes())))
            x, y, w, h = bbox
            out.append(("vision_obstacle", ObstacleDetection(
                stamp=stamp, seq=seq, frame_seq=seq, frame_stamp=stamp, obstacle=True, area_px=float(w * h),
                bbox=np.array(bbox, dtype=float), centroid=np.array([x + w / 2, y + h / 2]), bearing_rad=0.0,
                distance_m=max(0.05, 1.2 - SPEED_MPS * t), distance_area_m=None, n_blobs=1)))
            out.append(("planner_cmd", PlannerCmd(stamp=stamp, seq=seq, vx_mps=SPEED_MPS)))
            self._last_bbox, self._last_frame_seq = bbox, seq
        if k % EVERY["vision_debug"] == 0:
            out.append(("vision_debug", self.debug(stamp, seq)))
        if k % EVERY["teleop_cmd"] == 0:           # a person watching, not driving: released
            out.append(("teleop_cmd", TeleopCmd(stamp=stamp, seq=k // EVERY["teleop_cmd"] + 1, active=False,
                                                session="synthetic", device="command_line")))
        if k % EVERY["servo_status"] == 0:
            out.append(("servo_status", ServoStatus(stamp=stamp, seq=seq, state="ok", port="loop://", connected=True,
                                                    baud=115200, link_use=0.4, frames_sent=k, frames_coalesced=0)))
        return out

    def frame(self, t: float) -> tuple[np.ndarray, tuple[int, int, int, int]]:
        """A gray floor with a dark box that grows as the robot walks toward it."""
        img = self._floor.copy()
        w = int(min(FRAME_W - 20, 80 + 200 * SPEED_MPS * t))
        h = int(min(FRAME_H - 20, 0.8 * w))
        x = (FRAME_W - w) // 2
        y = FRAME_H // 3
        img[y:y + h, x:x + w] = 25
        return img, (x, y, w, h)

    def debug(self, stamp: float, seq: int) -> VisionDebug:
        import cv2

        x, y, w, h = getattr(self, "_last_bbox", (300, 160, 40, 32))
        s = 0.25
        mask = np.zeros((int(FRAME_H * s), int(FRAME_W * s)), dtype=np.uint8)
        xs, ys, ws, hs = int(x * s), int(y * s), max(1, int(w * s)), max(1, int(h * s))
        mask[ys:ys + hs, xs:xs + ws] = 255
        edges = cv2.Canny(mask, 50, 150)
        gray = np.full_like(mask, 185)
        gray[mask > 0] = 25
        png = {name: cv2.imencode(".png", a)[1].tobytes() for name, a in
               (("gray", gray), ("binary", mask), ("mask", mask), ("edges", edges), ("filled", mask))}
        contour = np.array([[0, x, y], [0, x + w, y], [0, x + w, y + h], [0, x, y + h]], dtype=float)
        return VisionDebug(stamp=stamp, seq=seq, frame_seq=getattr(self, "_last_frame_seq", seq), width=FRAME_W,
                           height=FRAME_H, gray_png=png["gray"], binary_png=png["binary"], mask_png=png["mask"],
                           edges_png=png["edges"], filled_png=png["filled"], contours=contour)


def _edge_distance(p, a, b) -> float:
    ab, ap = b - a, p - a
    L = float(np.hypot(*ab))
    if L == 0.0:
        return float(np.hypot(*ap))
    return abs(float(ab[0] * ap[1] - ab[1] * ap[0])) / L


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m services.dashboard.synthetic", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--duration", type=float, default=10.0, help="seconds to publish (default 10)")
    p.add_argument("--robot-id", default=DEFAULT_ROBOT_ID, help=f"robot id (default {DEFAULT_ROBOT_ID})")
    p.add_argument("--clock", choices=("real", "sim"), default="real",
                   help="stamps: wall clock (real) or simulated seconds from 0 (sim)")
    p.add_argument("--wait-for", metavar="SERVICE", choices=SERVICES, default=None,
                   help="wait (up to 30 s) for this service's liveliness token before publishing")
    p.add_argument("--skip", metavar="TOPIC", action="append", default=[], choices=sorted(TOPICS.values()),
                   help="do not publish this topic (repeatable), e.g. the gait's gait/joints, gait/feet and "
                        "state/odometry when a real `hexapod gait` runs beside it")
    ZenohOptions.add_arguments(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    keys = Keys(args.robot_id)
    bus = ZenohBus.open(ZenohOptions.from_args(args))
    stop = stop_on_signals()
    if args.wait_for:
        seen = threading.Event()
        watch = bus.watch_liveliness(keys.alive(args.wait_for), lambda _k, alive: alive and seen.set())
        if not wait_for(seen.is_set, 30.0):
            print(f"error: no liveliness token from {args.wait_for} within 30 s", file=sys.stderr)
            return 1
        watch.close()
    gen = SyntheticRobot()
    skip = {name for name, path in TOPICS.items() if path in args.skip}
    counts = {name: 0 for name in EVERY if name not in skip} | {"safety_estop": 0}
    t0_wall, t0_mono = time.time(), time.monotonic()
    bus.publish(keys.safety_estop, EStop(stamp=0.0 if args.clock == "sim" else t0_wall, engaged=False,
                                         source="synthetic", reason="start"))
    counts["safety_estop"] += 1
    n_ticks = int(round(args.duration * TICK_HZ))
    k = 0
    while k < n_ticks and not stop.is_set():
        t = k / TICK_HZ
        delay = t0_mono + t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        stamp = t if args.clock == "sim" else t0_wall + t
        for topic, msg in gen.tick(k, t, stamp):
            if topic in skip:
                continue
            bus.publish(keys.topic(topic), msg)
            counts[topic] += 1
        k += 1
    elapsed = time.monotonic() - t0_mono
    time.sleep(0.2)       # let the last samples leave before the session closes
    bus.close()
    print(json.dumps({"published": counts, "duration_s": elapsed, "ticks": k}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
