"""The lockstep handshake (services/sim/lockstep.py) with stand-in services on an in-memory bus:
who waits for what, the determinism check, and the loud timeout."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pydrake")

from drake_model.world import standing_q
from services.sim.config import LockstepConfig, SimConfig
from services.sim.lockstep import LockstepMaster, LockstepTimeout
from services.sim.robot import SimRobot
from shared.bus import InMemoryBus
from shared.keys import Keys
from shared.messages import (CameraImage, Clock, DynamicsVerdict, GaitJoints, ObstacleDetection, Odometry, PlannerCmd,
                             decode)
from shared.scenario import Goal, Obstacle, RobotStart, Scenario

KEYS = Keys("lock")
Q0 = standing_q()


class StandIns:
    """Gait, planner, dynamics check and vision reduced to their lockstep answers."""

    def __init__(self, bus: InMemoryBus, *, gait_uses_stale_cmd: bool = False, silent: str = "",
                 deaf_images: frozenset[int] = frozenset()):
        self.bus = bus
        self.deaf_images = deaf_images       # camera puts (1-based) this vision misses: subscription not yet routed
        self.images_seen = 0
        self.cmd_seq = 0
        self.seq = 0
        self.stale = gait_uses_stale_cmd
        self.silent = silent
        self.prev_cmd_seq = 0
        bus.subscribe(KEYS.sim_clock, self.on_clock)
        bus.subscribe(KEYS.state_odometry, self.on_odometry)
        bus.subscribe(KEYS.gait_joints, self.on_joints)
        bus.subscribe(KEYS.camera_image, self.on_image)
        self.log: list[tuple[str, float]] = []    # (what, stamp) in the order the bus carried it

    def on_clock(self, _k, payload):
        if self.silent == "gait":
            return
        clk = decode(payload, Clock)
        self.log.append(("clock", clk.stamp))
        self.seq += 1
        used = self.prev_cmd_seq if self.stale else self.cmd_seq
        self.prev_cmd_seq = self.cmd_seq
        self.bus.publish(KEYS.gait_joints, GaitJoints(stamp=clk.stamp, seq=self.seq, q_rad=Q0, qd_radps=np.zeros(18),
                                                      stance=np.ones(6, dtype=bool), cmd_seq=used))
        self.bus.publish(KEYS.state_odometry, Odometry(stamp=clk.stamp, seq=self.seq))

    def on_odometry(self, _k, payload):
        if self.silent == "planner":
            return
        odo = decode(payload, Odometry)
        self.cmd_seq += 1
        self.bus.publish(KEYS.planner_cmd, PlannerCmd(stamp=odo.stamp, seq=self.cmd_seq, stop=True))

    def on_joints(self, _k, payload):
        if self.silent == "dynamics_check":
            return
        j = decode(payload, GaitJoints)
        self.bus.publish(KEYS.dynamics_verdict, DynamicsVerdict(stamp=j.stamp, seq=j.seq, joints_seq=j.seq,
                                                                verdict="ok", scale=1.0))

    def on_image(self, _k, payload):
        if self.silent == "vision":
            return
        self.images_seen += 1
        if self.images_seen in self.deaf_images:
            return
        img = decode(payload, CameraImage)
        self.log.append(("image", img.stamp))
        self.bus.publish(KEYS.vision_obstacle, ObstacleDetection(stamp=img.stamp, seq=img.seq, frame_seq=img.seq,
                                                                 frame_stamp=img.stamp))


def make(camera: bool = False, timeout_s: float = 1.0, resend_after_s: float = 10.0, latency_s: float = 0.0, **kw):
    master, sim, _ = make_with_stand_ins(camera, timeout_s, resend_after_s, latency_s, **kw)
    return master, sim


def make_with_stand_ins(camera: bool = False, timeout_s: float = 1.0, resend_after_s: float = 10.0,
                        latency_s: float = 0.0, **kw):
    cfg = SimConfig(camera=camera, camera_latency_s=latency_s,
                    lockstep=LockstepConfig(start_timeout_s=timeout_s, step_timeout_s=timeout_s,
                                            resend_after_s=resend_after_s))
    scn = Scenario(name="t", duration_s=5.0, robot=RobotStart(), goal=Goal(position=(1.0, 0.0)))
    sim = SimRobot(scn, cfg)
    bus = InMemoryBus()
    stand_ins = StandIns(InMemoryBus(bus.hub), **kw)
    return LockstepMaster(sim, bus, KEYS, cfg), sim, stand_ins


def test_each_period_waits_for_joints_command_and_verdict_then_steps_the_physics():
    master, sim = make()
    for _ in range(10):
        master.step()
    assert master.stats.steps == 10 and sim.t == pytest.approx(0.2)
    assert master.last_joints.seq == 10 and master.last_verdict.joints_seq == 10
    assert master.last_cmd.stamp == pytest.approx(master.t - 0.02)
    assert master.stats.violations == 0


def test_a_frame_is_rendered_every_fifth_period_and_its_detection_awaited():
    master, _sim = make(camera=True)
    for _ in range(11):
        master.step()
    assert master.stats.frames == 3 and master.last_obstacle.frame_seq == 3


def test_a_gait_tick_on_an_older_command_counts_as_a_lockstep_violation():
    master, _sim = make(gait_uses_stale_cmd=True)
    for _ in range(6):
        master.step()
    assert master.stats.violations >= 4


@pytest.mark.parametrize("silent", ["gait", "planner", "dynamics_check", "vision"])
def test_a_silent_service_fails_the_step_loudly_and_is_named(silent):
    master, _sim = make(camera=True, timeout_s=0.3, silent=silent)
    with pytest.raises(LockstepTimeout) as e:
        master.step()
    assert e.value.service == silent and silent in str(e.value)


def test_waiting_for_services_names_the_missing_ones():
    master, _sim = make(timeout_s=0.2)
    with pytest.raises(LockstepTimeout) as e:
        master.wait_services(0.2)
    assert "gait" in str(e.value) and "liveliness" in str(e.value)


def test_the_first_frame_is_re_published_until_a_late_joining_vision_answers():
    """A vision on another host can show its liveliness before its subscription reaches the router:
    the first frame is re-published every resend_after_s until it answers (later steps: once)."""
    master, _sim = make(camera=True, timeout_s=5.0, resend_after_s=0.1, deaf_images=frozenset({1, 2}))
    master.step()
    assert master.last_obstacle.frame_seq == 1
    assert master.stats.resends == 2 and master.stats.frames == 1


def test_a_later_step_re_publishes_once_and_then_times_out_loudly():
    master, _sim = make(camera=True, timeout_s=0.5, resend_after_s=0.1, deaf_images=frozenset(range(2, 100)))
    for _ in range(5):
        master.step()                          # frame 1 answered
    with pytest.raises(LockstepTimeout) as e:
        master.step()                          # frame 2: missed, re-published once, missed again
    assert e.value.service == "vision" and master.stats.resends == 1


def test_with_a_camera_latency_the_frame_of_t_is_published_before_the_clock_of_t_plus_the_latency():
    """camera_latency_s 0.04 (two periods): the frame captured at 0.00 s renders while the gait and
    the physics run, and is delivered after the clock of 0.02 s and before that of 0.04 s; the
    frame of 0.10 s between the clocks of 0.12 s and 0.14 s."""
    master, sim, stand_ins = make_with_stand_ins(camera=True, latency_s=0.04)
    for _ in range(8):
        master.step()
    log = [(what, round(stamp, 3)) for what, stamp in stand_ins.log]
    assert log[:4] == [("clock", 0.0), ("clock", 0.02), ("image", 0.0), ("clock", 0.04)]
    i = log.index(("image", 0.1))
    assert log[i - 1] == ("clock", 0.12) and log[i + 1] == ("clock", 0.14)
    assert master.stats.frames == 2 and master.last_obstacle.frame_seq == 2
    assert master.stats.violations == 0
    sim.close()


@pytest.mark.parametrize("latency_s", [0.0, 0.04])
def test_a_silent_vision_fails_at_the_frames_delivery_and_is_named(latency_s):
    master, sim = make(camera=True, timeout_s=0.3, silent="vision", latency_s=latency_s)
    steps = 0
    with pytest.raises(LockstepTimeout) as e:
        for _ in range(5):
            master.step()
            steps += 1
    assert e.value.service == "vision" and steps == round(latency_s / 0.02) - (1 if latency_s else 0)
    sim.close()


def test_a_captured_frame_is_the_state_at_the_capture_not_at_its_delivery():
    """The frame rendered in the camera process while the physics steps on equals the frame
    rendered there and then, and differs from one rendered at the delivery."""
    scn = Scenario(name="t", duration_s=5.0, robot=RobotStart(), goal=Goal(position=(1.0, 0.0)),
                   obstacles=(Obstacle(center=(0.7, 0.0), size=(0.25, 0.25, 0.25)),))
    q_walk = Q0.copy()
    q_walk[1::3] += 0.25                          # every femur up: the body sinks, the view moves

    def run(capture_at: int, take_at: int) -> np.ndarray:
        sim = SimRobot(scn, SimConfig())
        img = None
        for k in range(take_at + 1):
            if k == capture_at:
                sim.capture()
            if k == take_at:
                img = sim.frame()
            sim.set_targets(q_walk, np.zeros(18))
            sim.advance()
        sim.close()
        return img

    late = run(capture_at=3, take_at=8)
    assert np.array_equal(late, run(capture_at=3, take_at=3))
    assert not np.array_equal(late, run(capture_at=8, take_at=8))


def test_the_next_clock_goes_out_while_the_physics_steps_and_step_returns_it_settled():
    """Step k sends the clock of k + 1 once every answer of k is in (the gait's next tick overlaps
    the plant's steps); step() still returns with the physics at t + 20 ms. The last step of a run
    (ahead=False) sends no clock past the run's end."""
    master, sim, stand_ins = make_with_stand_ins()
    master.step()
    assert [(w, round(s, 3)) for w, s in stand_ins.log] == [("clock", 0.0), ("clock", 0.02)]
    assert sim.t == pytest.approx(0.02)
    master.step(ahead=False)
    assert [round(s, 3) for _w, s in stand_ins.log] == [0.0, 0.02]
    assert sim.t == pytest.approx(0.04) and master.stats.violations == 0
    master.step()                              # a clock not sent ahead is sent by its own step
    assert [round(s, 3) for _w, s in stand_ins.log] == [0.0, 0.02, 0.04, 0.06]


def test_the_physics_on_its_thread_gives_the_states_of_stepping_in_order():
    """Twenty lockstep periods (each period's physics overlapping the next clock) end in the same
    state, to the bit, as a SimRobot stepped by hand with the same targets."""
    master, sim = make()
    for _ in range(20):
        master.step()
    scn = Scenario(name="t", duration_s=5.0, robot=RobotStart(), goal=Goal(position=(1.0, 0.0)))
    by_hand = SimRobot(scn, SimConfig(camera=False))
    for _ in range(20):
        by_hand.set_targets(Q0, np.zeros(18))
        by_hand.advance()
    a, b = sim.truth(), by_hand.truth()
    assert by_hand.t == pytest.approx(sim.t)
    for key in ("pose", "twist", "p_WF_W"):
        assert np.array_equal(a[key], b[key]), key


def test_with_no_camera_latency_a_frame_still_goes_out_before_the_clock_of_its_period():
    master, sim, stand_ins = make_with_stand_ins(camera=True, latency_s=0.0)
    for _ in range(7):
        master.step()
    log = [(what, round(stamp, 3)) for what, stamp in stand_ins.log]
    assert log[:2] == [("image", 0.0), ("clock", 0.0)]
    i = log.index(("image", 0.1))
    assert log[i - 1] == ("clock", 0.08) and log[i + 1] == ("clock", 0.1)
    sim.close()


def test_a_fault_of_the_physics_thread_is_raised_where_the_period_is_waited_for():
    scn = Scenario(name="t", duration_s=5.0, robot=RobotStart(), goal=Goal(position=(1.0, 0.0)))
    sim = SimRobot(scn, SimConfig(camera=False))
    sim.on_step = lambda _sim, _tau: (_ for _ in ()).throw(FloatingPointError("a NaN in the step"))
    sim.set_targets(Q0, np.zeros(18))
    sim.advance_async()
    with pytest.raises(FloatingPointError, match="a NaN in the step"):
        sim.truth()
    sim.on_step = None
    sim.advance_async()                        # the next period runs (the failed one is not waited for twice)
    sim.settle()
    sim.close()
