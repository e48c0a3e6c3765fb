"""Closed-loop figures: `frame_to_serial_ms_p99` and `sim_realtime_factor`.

- `frame_to_serial_ms_p99`: a camera frame published -> the first servo bytes written that
  carry its consequence, every service its own process over Zenoh, real time, the servo bridge
  on the Maestro emulator's pty at 115200 baud. This process publishes a 640 x 480 bgr8 frame of
  a box ahead at 10 Hz (the sim's camera, rendered once) and follows the chain by its messages:
  the frame's `vision/obstacle` (frame_seq) -> the planner's first `planner/cmd` after it (the
  planner answers each sighting at once) -> the first `gait/joints` that used that command
  (cmd_seq) -> that joints message's write in the bridge's --trace (the same monotonic clock).
  The gait ticks at 50 Hz, so the figure includes the wait for the gait's next tick (0-20 ms);
  `frame_to_cmd_ms_p99` is the part before it (vision + planner), `gait_tick_wait_ms_p99` that wait.
- `sim_realtime_factor`: the closed loop of `hexapod sim --scenario ... --json` (camera at 10 Hz,
  every service a process, lockstep) on the paper's scenario for 20 s of simulated time (10 s
  with --quick): simulated seconds per wall second of the loop. The sim camera draws its frames
  with drake_model.vtk_camera (deploy/sim.toml's `camera_renderer`); the same run with
  `camera_renderer = "drake"` (Drake's RenderEngineVtk, its FXAA pass on llvmpipe) follows it as the
  baseline, `sim_realtime_factor_drake_renderer`.
"""

from __future__ import annotations

import collections
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]


def _frame_bgr() -> np.ndarray:
    """The sim camera's view of a dark box 1.2 m ahead (rendered by Drake, once)."""
    from services.sim.config import SimConfig
    from services.sim.robot import SimRobot
    from shared.bus import DEPLOY_DIR
    from shared.camera import load_camera_file
    from shared.scenario import Goal, Obstacle, RobotStart, Scenario

    scn = Scenario(name="bench", duration_s=1.0, robot=RobotStart(), goal=Goal(position=(3.0, 0.0)),
                   obstacles=(Obstacle(center=(1.3, 0.0), size=(0.25, 0.25, 0.25)),))
    sim = SimRobot(scn, SimConfig(), camera_file=load_camera_file(DEPLOY_DIR / "camera.toml"))
    try:
        return sim.render_bgr()
    finally:
        sim.close()


def frame_to_serial(seconds: float) -> dict[str, float]:
    from services.sim.frames import camera_message
    from shared.bus import DEPLOY_DIR, ZenohBus, ZenohOptions
    from shared.keys import Keys
    from shared.messages import GaitJoints, ObstacleDetection, PlannerCmd, decode, encode
    from shared.procs import Children, free_port, wait_port

    img = _frame_bgr()
    tmp = Path(tempfile.mkdtemp(prefix="loop-bench-"))
    kids = Children(tmp)
    keys = Keys("bench-loop")
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    common = ["--connect", ep, "--robot-id", keys.robot_id, "--log-level", "ERROR"]
    trace = tmp / "bridge.trace"
    bus = None
    try:
        router = kids.python("router", "services.router", ["--listen", ep])
        wait_port(port, router)
        emu = kids.start("maestro-emulator", [sys.executable, "-m", "services.cli", "maestro-emulator", "--baud", "115200"],
                         stdout=subprocess.PIPE)
        pty = emu.proc.stdout.readline().decode().split("pty ", 1)[1].strip()
        kids.python("servo_bridge", "services.servo_bridge", [*common, "--port", pty, "--baud", "115200",
                                                              "--trace", str(trace)])
        kids.python("vision", "services.vision", [*common, "--camera", str(DEPLOY_DIR / "camera.toml")])
        # a far goal: the planner walks on, seeing the box, for the whole measurement
        kids.python("planner", "services.planner", [*common, "--config", str(DEPLOY_DIR / "planner.toml"),
                                                    "--set", "goal=[30.0, 0.0]"])
        kids.python("gait", "services.gait", [*common, "--start", "stand"])
        bus = ZenohBus.open(ZenohOptions(connect=(ep,)))
        lock = threading.Lock()
        obstacles: dict[int, float] = {}
        cmds: list[tuple[float, int]] = []
        joints: list[tuple[int, int]] = []

        def on_obstacle(_k, p):
            t = time.monotonic()
            with lock:
                obstacles.setdefault(decode(p, ObstacleDetection).frame_seq, t)

        def on_cmd(_k, p):
            t = time.monotonic()
            with lock:
                cmds.append((t, decode(p, PlannerCmd).seq))

        def on_joints(_k, p):
            j = decode(p, GaitJoints)
            with lock:
                joints.append((j.cmd_seq, j.seq))

        subs = [bus.subscribe(keys.vision_obstacle, on_obstacle), bus.subscribe(keys.planner_cmd, on_cmd),
                bus.subscribe(keys.gait_joints, on_joints)]
        # warm up: everything connected and flowing (gait joints arriving, vision answering)
        t_end = time.monotonic() + 30.0
        seq = 0
        while time.monotonic() < t_end:
            seq += 1
            bus.put(keys.camera_image, encode(camera_message(img, time.time(), seq)))
            time.sleep(0.1)
            with lock:
                if seq in obstacles and joints and cmds:
                    break
        sent: dict[int, float] = {}
        period = 0.1
        t0 = time.monotonic()
        t_next = t0
        while time.monotonic() - t0 < seconds:
            seq += 1
            payload = encode(camera_message(img, time.time(), seq))
            sent[seq] = time.monotonic()
            bus.put(keys.camera_image, payload)
            t_next += period
            time.sleep(max(0.0, t_next - time.monotonic()))
        time.sleep(0.5)
        for s in subs:
            s.close()
        kids.stop(grace_s=5.0)
        writes = {}
        for line in trace.read_text().splitlines():
            s, kind, _t_sub, t_wr, _n = line.split()
            if kind == "targets":
                writes.setdefault(int(s), float(t_wr))
        joints_by_cmd = collections.OrderedDict()
        for cmd_seq, j_seq in joints:
            joints_by_cmd.setdefault(cmd_seq, j_seq)
        cmd_seqs = sorted(joints_by_cmd)
        end_to_end, to_cmd, tick_wait = [], [], []
        cmds.sort()
        for f, t_pub in sent.items():
            t_obs = obstacles.get(f)
            if t_obs is None:
                continue
            nxt = next(((t, c) for t, c in cmds if t >= t_obs), None)
            if nxt is None:
                continue
            t_cmd, c = nxt
            used = next((cs for cs in cmd_seqs if cs >= c), None)
            if used is None or joints_by_cmd[used] not in writes:
                continue
            t_w = writes[joints_by_cmd[used]]
            end_to_end.append((t_w - t_pub) * 1e3)
            to_cmd.append((t_cmd - t_pub) * 1e3)
            tick_wait.append((t_w - t_cmd) * 1e3)
        if len(end_to_end) < 5:
            raise RuntimeError(f"loop bench: only {len(end_to_end)} frames traced to servo bytes (logs in {tmp})")
        return {"frame_to_serial_ms_p99": round(float(np.percentile(end_to_end, 99)), 3),
                "frame_to_serial_ms_median": round(float(np.median(end_to_end)), 3),
                "frame_to_cmd_ms_p99": round(float(np.percentile(to_cmd, 99)), 3),
                "gait_tick_wait_ms_p99": round(float(np.percentile(tick_wait, 99)), 3),
                "frame_to_serial_frames": float(len(end_to_end))}
    finally:
        if bus is not None:
            bus.close()
        kids.stop(grace_s=3.0)


def sim_realtime_factor(sim_seconds: float, overrides: tuple[str, ...] = ()) -> float:
    from services.sim.config import load_sim_config
    from services.sim.runner import RunOptions, run_closed_loop

    text = (ROOT / "drake_model" / "scenarios" / "paper_one_box.toml").read_text()
    text = text.replace("duration_s = 150.0", f"duration_s = {sim_seconds}")
    with tempfile.TemporaryDirectory(prefix="loop-bench-") as d:
        path = Path(d) / "bench.toml"
        path.write_text(text)
        result = run_closed_loop(RunOptions(scenario_path=path, sim_config=load_sim_config(None, list(overrides)),
                                            progress_every_s=0.0), progress=lambda _m: None)
    return float(result["realtime_factor"])


def figures(quick: bool) -> dict[str, float]:
    out = frame_to_serial(4.0 if quick else 8.0)
    seconds = 10.0 if quick else 20.0
    out["sim_realtime_factor"] = round(sim_realtime_factor(seconds), 3)
    out["sim_realtime_factor_drake_renderer"] = round(sim_realtime_factor(seconds, ("camera_renderer=drake",)), 3)
    return out


if __name__ == "__main__":
    import json
    print(json.dumps(figures("--quick" in sys.argv)))
