"""Lockstep: the simulated time drives every service, so a run is repeatable and as fast as the
machine allows.

Every service of a lockstep run is started with `--clock sim` (it ticks on `sim/clock` through
shared.service.NodeRunner) and as a Zenoh *client* of one router, so that everything a service
receives comes in over one link, in the order the router got it. The sim (`LockstepMaster`)
then runs each control period k (t = k * 20 ms) as one handshake:

  1. camera frame due at t: capture it (the state at t). It renders in the sim's camera process
     (services.sim.camera_process) while steps 2-4 run, and is delivered `camera_latency_s` later (a whole number L of
     control periods): at the end of period k + L - 1 the sim publishes `camera/image` (stamp
     t, seq f) and waits for the `vision/obstacle` of frame f. The detection reaches the planner
     before the next clock does: the router forwarded it to the planner in the same pass in
     which it forwarded it to the sim. With L = 0 the frame is rendered, published and answered
     here, before the clock at t (nothing overlaps the render).
  2. publish `state/truth` (at its rate) and `sim/clock` (stamp t): the gait ticks at t with the
     last command it has, publishes `gait/joints` and `state/odometry` stamped t.
  3. wait for `gait/joints` stamped t, apply them to the simulated servos and start the physics
     to t + 20 ms (on the sim's physics thread: SimRobot.advance_async);
  4. meanwhile the planner answers odometry(t) with a `planner/cmd` (stamped t; it answers
     every odometry message) and the dynamics check answers the joints with a
     `dynamics/verdict` (its joints_seq): wait for both. All the answers are in before the
     next clock, so the gait's tick at t + 20 ms sees exactly this command and this verdict,
     and the planner's answer to odometry(t + L 20 ms) the detection of the frame of t,
     whatever the machine's load.
  5. publish the clock of t + 20 ms at once, while the physics still steps to it: the services
     never see the physics (only the frame capture and the truth need it, and both wait for
     it), so the gait's tick at t + 20 ms overlaps the plant's steps. Then wait for the physics
     and score the period. (With L = 0 the clock of a period with a frame waits for its frame,
     as in 1.)

The camera's latency is a real camera's (exposure, readout and transfer take tens of
milliseconds): the planner places each sighting with its pose at the frame's stamp, not at
its arrival.

Determinism is checked, not assumed: every gait/joints says which command it used (cmd_seq); a
tick that used another than the one answered in the previous period counts as a lockstep
violation (reported). Every wait has a timeout that fails loudly naming the service and what
it did not send; the step's message is re-published once if an answer is slow (a re-published
clock is idempotent: NodeRunner ticks once per period boundary).
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

from services.sim.config import SimConfig
from services.sim.frames import camera_message, truth_message
from shared.keys import Keys
from shared.messages import (Clock, DropLog, DynamicsVerdict, GaitJoints, Message, ObstacleDetection,
                             Odometry, PlannerCmd, PlannerPath, decode, max_payload_bytes)

log = logging.getLogger("sim")

STAMP_TOL_S = 1e-6


class LockstepTimeout(RuntimeError):
    """A service did not answer within the lockstep timeout."""

    def __init__(self, service: str, what: str, t: float, waited_s: float, last: str = ""):
        self.service, self.what, self.t, self.waited_s = service, what, t, waited_s
        super().__init__(f"lockstep: no {what} from {service} for sim time {t:.3f} s after {waited_s:.1f} s"
                         + (f" (last received: {last})" if last else ""))


class Mailbox:
    """Transport callbacks only append (name, payload); the lockstep loop drains and decodes."""

    def __init__(self):
        self._cond = threading.Condition()
        self._items: collections.deque = collections.deque()

    def handler(self, name: str):
        def put(_key: str, payload: bytes) -> None:
            with self._cond:
                self._items.append((name, payload))
                self._cond.notify()
        return put

    def put(self, name: str, payload: bytes) -> None:
        self.handler(name)("", payload)

    def wait(self, timeout_s: float) -> None:
        with self._cond:
            if not self._items:
                self._cond.wait(timeout_s)

    def drain(self) -> list[tuple[str, bytes]]:
        with self._cond:
            items = list(self._items)
            self._items.clear()
        return items


_TOPICS = {
    "joints": ("gait_joints", GaitJoints),
    "cmd": ("planner_cmd", PlannerCmd),
    "path": ("planner_path", PlannerPath),
    "verdict": ("dynamics_verdict", DynamicsVerdict),
    "obstacle": ("vision_obstacle", ObstacleDetection),
    "odometry": ("state_odometry", Odometry),
}


@dataclass
class LockstepStats:
    steps: int = 0
    frames: int = 0
    resends: int = 0
    violations: int = 0
    dropped: int = 0                 # payloads that did not decode
    callback_errors: int = 0         # exceptions of on_message (scoring, progress): counted, logged, go on
    max_wait_s: float = 0.0
    waits: collections.Counter = field(default_factory=collections.Counter)   # seconds: waiting per service, physics, render


class LockstepMaster:
    """Drives one closed loop in lockstep (see the module docstring).

    `sim`: a services.sim.robot.SimRobot. `bus`: an open Bus (Zenoh client of the run's router).
    `on_message(name, msg)`: called in order for every decoded input (scoring, progress).
    `check`: called while waiting; raise from it to abort (e.g. a child process died).
    `on_period(t, truth)`: called once the period's answers are in, with the true state at t
    (taken before the physics step): scoring.
    """

    def __init__(self, sim, bus, keys: Keys, cfg: SimConfig, *, on_message: Callable[[str, Message], None] | None = None,
                 check: Callable[[], None] | None = None, reliable: Callable[[str], None] | None = None,
                 on_period: Callable[[float, dict], None] | None = None):
        self.sim, self.bus, self.keys, self.cfg = sim, bus, keys, cfg
        self.on_message = on_message
        self.on_period = on_period
        self.check = check
        self.mail = Mailbox()
        self.stats = LockstepStats()
        self._drops = DropLog(log, "sim: bad payloads")
        self._callback_errors = DropLog(log, "sim: on_message errors", event="error", traceback=True)
        self._oversize_lock = threading.Lock()
        self._oversize = 0                     # payloads over their type's cap, dropped on the transport thread
        self.handles = [bus.subscribe(keys.topic(topic), self.mail.handler(name), max_bytes=max_payload_bytes(mtype),
                                      on_oversize=self._on_oversize)
                        for name, (topic, mtype) in _TOPICS.items()]
        self.alive: set[str] = set()
        self._alive_lock = threading.Lock()
        for service in cfg.lockstep.services:
            self.handles.append(bus.watch_liveliness(keys.alive(service), self._liveliness(service)))
        if reliable is not None:
            for key in (keys.camera_image, keys.sim_clock, keys.state_truth):
                reliable(key)
        self.k = 0
        self.frame_seq = 0
        self.truth_seq = 0
        self.last_joints: GaitJoints | None = None
        self.last_cmd: PlannerCmd | None = None
        self.last_verdict: DynamicsVerdict | None = None
        self.last_obstacle: ObstacleDetection | None = None
        self.last_odometry: Odometry | None = None
        self.last_path: PlannerPath | None = None
        self._first = True
        self._latency_periods = cfg.camera_latency_periods
        self._pending: tuple[int, int, float] | None = None     # a captured frame: (delivery period, seq, stamp)
        self._clock_sent: tuple[int, bytes, int] | None = None  # the clock sent ahead: (period, payload, cmd seq then)

    def _on_oversize(self, key: str, n: int) -> None:
        with self._oversize_lock:
            self._oversize += 1

    def _liveliness(self, service: str):
        def cb(_key: str, alive: bool) -> None:
            with self._alive_lock:
                (self.alive.add if alive else self.alive.discard)(service)
        return cb

    def close(self) -> None:
        for h in self.handles:
            try:
                h.close()
            except Exception as exc:  # noqa: BLE001 - the session may be closing already
                log.debug("closing a subscription: %s", exc)

    # ------------------------------------------------------------------ input
    def pump(self) -> None:
        if self._oversize:
            with self._oversize_lock:
                n, self._oversize = self._oversize, 0
            self.stats.dropped += n
            self._drops.drop("(a subscribed key)", ValueError(f"{n} payload(s) over their type's cap, dropped unread"))
        for name, payload in self.mail.drain():
            topic, mtype = _TOPICS[name]
            try:
                msg = decode(payload, mtype)
            except Exception as exc:  # noqa: BLE001 - decode raises only MessageError; anything else counts the same
                self.stats.dropped += 1
                self._drops.drop(topic, exc)
                continue
            setattr(self, f"last_{name}", msg)
            if self.on_message is not None:
                try:
                    self.on_message(name, msg)
                except Exception as exc:  # noqa: BLE001 - one message's scoring must not end the run
                    self.stats.callback_errors += 1
                    self._callback_errors.drop(topic, exc)

    def _wait(self, ready: Callable[[], bool], service: str, what: str, resend: Callable[[], None] | None,
              first: bool | None = None) -> None:
        first = self._first if first is None else first
        t0 = time.monotonic()
        limit = self.cfg.lockstep.start_timeout_s if first else self.cfg.lockstep.step_timeout_s
        resent = 0
        while True:
            self.pump()
            if ready():
                waited = time.monotonic() - t0
                if not first:
                    self.stats.max_wait_s = max(self.stats.max_wait_s, waited)
                self.stats.waits[service] += waited
                return
            waited = time.monotonic() - t0
            if waited > limit:
                raise LockstepTimeout(service, what, self.t, waited, self._last_seen(service))
            # A step's message is re-published once if its answer is late. In the first step it is
            # re-published every resend_after_s: a service on another host can show its liveliness
            # token before its subscriptions have reached the router, and would never see the first
            # frame or clock (every service treats a repeated message as the same one).
            due = self.cfg.lockstep.resend_after_s * (resent + 1)
            if resend is not None and waited > due and (first or not resent):
                log.warning("lockstep: %s slow to send %s at t=%.3f s, re-publishing", service, what, self.t)
                resend()
                resent += 1
                self.stats.resends += 1
            if self.check is not None:
                self.check()
            self.mail.wait(0.05)

    def _last_seen(self, service: str) -> str:
        name = {"gait": "joints", "planner": "cmd", "dynamics_check": "verdict", "vision": "obstacle"}.get(service)
        msg = getattr(self, f"last_{name}", None) if name else None
        if msg is None:
            return "nothing"
        extra = {"verdict": lambda m: f", joints_seq {m.joints_seq}", "obstacle": lambda m: f", frame_seq {m.frame_seq}"}
        return f"seq {msg.seq} stamped {msg.stamp:.3f}" + extra.get(name, lambda m: "")(msg)

    def wait_services(self, timeout_s: float | None = None) -> None:
        """Block until every lockstep service's liveliness token is seen."""
        timeout_s = self.cfg.lockstep.start_timeout_s if timeout_s is None else timeout_s
        t0 = time.monotonic()
        want = set(self.cfg.lockstep.services)
        while True:
            with self._alive_lock:
                missing = want - self.alive
            if not missing:
                return
            if time.monotonic() - t0 > timeout_s:
                raise LockstepTimeout(", ".join(sorted(missing)), "liveliness token", 0.0, timeout_s)
            if self.check is not None:
                self.check()
            time.sleep(0.05)

    # ------------------------------------------------------------------ one control period
    @property
    def t(self) -> float:
        return self.k * self.cfg.control_period_s

    def step(self, *, ahead: bool = True) -> None:
        """Run control period k (see the module docstring). `ahead=False`: the last period of a
        run, whose next clock is not sent (no service ticks past the run's end)."""
        cfg, keys, sim = self.cfg, self.keys, self.sim
        t = self.t
        ls = cfg.lockstep
        # 1. camera: capture the state at t; the frame renders in the camera process meanwhile
        if cfg.camera and cfg.controls_per_frame and self.k % cfg.controls_per_frame == 0:
            self.frame_seq += 1
            sim.capture()
            self._pending = (self.k + self._latency_periods, self.frame_seq, t)
            if self._latency_periods == 0:
                self._deliver()
        # 2. truth and clock (the true state at t: published at its rate, and scored below)
        truth_t = sim.truth() if (self.on_period is not None or self.k % cfg.controls_per_truth == 0) else None
        if self.k % cfg.controls_per_truth == 0:
            self.truth_seq += 1
            self.bus.publish(keys.state_truth, truth_message(truth_t, t, self.truth_seq, sim.meas.contact_events))
        if self._clock_sent is not None and self._clock_sent[0] == self.k:
            _k, clock_payload, cmd_before = self._clock_sent          # sent at the end of the last step
        else:
            cmd_before, clock_payload = self._send_clock(self.k)
        self._clock_sent = None
        # 3. the gait's answer; 4. the physics, while the planner and the dynamics check answer
        #    (they run on the other core; the next clock still waits for both)
        resend_clock = lambda: self.bus.put(keys.sim_clock, clock_payload)  # noqa: E731
        self._wait(lambda: self.last_joints is not None and abs(self.last_joints.stamp - t) < STAMP_TOL_S,
                   "gait", f"gait/joints stamped {t:.3f}", resend_clock)
        joints = self.last_joints
        t0 = time.perf_counter()
        sim.set_targets(joints.q_rad, joints.qd_radps)
        sim.advance_async()
        self.stats.waits["physics"] += time.perf_counter() - t0
        if ls.wait_planner:
            self._wait(lambda: self.last_cmd is not None and self.last_cmd.stamp >= t - STAMP_TOL_S,
                       "planner", f"planner/cmd answering odometry {t:.3f}", resend_clock)
        if ls.wait_verdict:
            self._wait(lambda: self.last_verdict is not None and self.last_verdict.joints_seq >= joints.seq,
                       "dynamics_check", f"dynamics/verdict for gait/joints {joints.seq}", resend_clock)
        if not self._first and joints.cmd_seq and cmd_before and joints.cmd_seq != cmd_before:
            self.stats.violations += 1
            log.warning("lockstep: gait used command %d at t=%.3f s, expected %d", joints.cmd_seq, t, cmd_before)
        if self._pending is not None and self._pending[0] == self.k + 1:
            self._deliver()                      # the frame is due before the next clock
        # 5. the next clock, while the physics steps to it (with L = 0 a period with a frame
        #    sends its clock after the frame, in step 1)
        nxt = self.k + 1
        frame_first = (self._latency_periods == 0 and cfg.camera and cfg.controls_per_frame
                       and nxt % cfg.controls_per_frame == 0)
        if ahead and not frame_first:
            cmd_next, payload_next = self._send_clock(nxt)
            self._clock_sent = (nxt, payload_next, cmd_next)
        t0 = time.perf_counter()
        sim.settle()
        self.stats.waits["physics"] += time.perf_counter() - t0
        self._first = False
        if self.on_period is not None:
            self.on_period(t, truth_t)
        self.k += 1
        self.stats.steps += 1

    def _send_clock(self, k: int) -> tuple[int, bytes]:
        """Publish the clock of period k; returns (the last planner/cmd seq then, its payload)."""
        cmd_before = self.last_cmd.seq if self.last_cmd is not None else 0
        cfg = self.cfg
        payload = _encode(Clock(stamp=k * cfg.control_period_s, seq=k, step=k, dt_s=cfg.control_period_s))
        self.bus.put(self.keys.sim_clock, payload)
        return cmd_before, payload

    def _deliver(self) -> None:
        """Publish the captured frame (stamped at its capture) and wait for its detection."""
        assert self._pending is not None
        _due, f, stamp = self._pending
        self._pending = None
        cfg, keys = self.cfg, self.keys
        t0 = time.perf_counter()
        img = camera_message(self.sim.frame(), stamp, f, cfg.camera_encoding, cfg.jpeg_quality)
        payload = _encode(img)
        self.stats.waits["render"] += time.perf_counter() - t0
        self.bus.put(keys.camera_image, payload)
        self.stats.frames += 1
        if cfg.lockstep.wait_vision:
            # the first frame may meet a subscription still on its way to the router: it is
            # re-published every resend_after_s, with the start timeout
            self._wait(lambda: self.last_obstacle is not None and self.last_obstacle.frame_seq >= f,
                       "vision", f"vision/obstacle for frame {f}", lambda: self.bus.put(keys.camera_image, payload),
                       first=(f == 1))


def _encode(msg: Message) -> bytes:
    from shared.messages import encode
    return encode(msg)


def make_reliable(bus) -> Callable[[str], None]:
    """For a ZenohBus: declare a key's publisher with congestion control BLOCK (never dropped),
    before the bus's default (DROP, express) would be declared on first use."""
    def declare(key: str) -> None:
        session = getattr(bus, "session", None)
        if session is None:
            return
        import zenoh
        bus._publishers[key] = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                                         express=True)
    return declare
