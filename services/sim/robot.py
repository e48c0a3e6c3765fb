"""The simulated robot: a Drake world of a scenario with the robot model, simulated servos and the
camera. No transport here: the sim service and the scenario runner drive it.

`SimRobot(scenario, cfg)` builds the world (drake_model.world.build_world: floating robot, floor,
the scenario's boxes; lagged point contact, `time_step_s`, 4 ms), the camera (drake_model.camera.add_camera,
RenderEngineVtk, the camera file's geometry) and the servos of `cfg.servo`:

* the reference. Each `gait/joints` message sets a joint target q_k and rate qd_k; between two
  gait ticks the reference follows q_k + qd_k (t - t_k) (`reference_hold = "extrapolate"`; the
  gait's own first-order prediction, so a smooth trajectory stays smooth at the plant step) or
  holds q_k (`"zero_order"`, what a servo fed at 50 Hz sees), and it is rate-limited to each
  servo's no-load speed (shared.control.rate_limit) and clipped to the joint limits. Its rate
  v_ref (what a D term differentiates against) is the gait's joint rate, or the slew rate while
  the reference slews to a goal more than a gait tick's travel away (shared.control.
  reference_step), never the finite difference of the reference, which spikes at every tick.
* the torque, every plant step: `pd` uses Drake's PD-controlled actuators (implicit in the
  discrete solver: tau = clip(Kp (q_ref - q) + Kd (v_ref - v), +-stall) with v_ref = 0 unless
  `velocity_feedforward`), `pid` / `fuzzy_pid` compute the paper's laws (shared.control) from
  the state and apply them through the actuation port, clamped to stall.

`advance()` runs one control period (the gait's 20 ms) and updates the run's measurements: peak
|tau| / stall per joint, robot-obstacle contact events and the least robot-obstacle distance,
and whether the robot fell. `advance_async()` runs the same period on the physics thread and
returns at once (the lockstep master has the services answer meanwhile); `settle()` waits for
it, and every method that reads or changes the state (`truth`, `capture`, `joint_state`,
`set_targets`, `advance`, the time `t`) settles first, so none ever sees a period half stepped.

The scenario's `[variation]` (shared.scenario.Variation) is simulated here and nowhere else:
foot friction, leg link masses and a payload, the servos' supply (stall torque and no-load speed,
shared.robot.vary_robot), the camera's exposure and noise (on every frame), and a servo latency
(each target applied whole control periods later).

The camera renders in a process of its own (services.sim.camera_process: `capture()` sends the
positions at t, `frame()` takes the frame): a frame of the state at t renders while the physics
steps on from t. pydrake holds Python's lock through a render, so a render on a thread of this
process would stop the physics loop for as long; the physics world here has no renderer.
"""

from __future__ import annotations

import collections
import math
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from services.sim.config import SimConfig
from shared import control
from shared.camera import CameraFile, default_camera
from shared.robot import N_JOINTS, Robot, default_robot, vary_robot
from shared.scenario import Scenario


CONTACT_BOUND_MARGIN_M = 0.005     # the contact query runs once the bounding spheres are this close


def shape_radius(shape) -> float:
    """Radius of a sphere about the shape's origin that holds the whole shape (m); inf for a
    shape this does not know."""
    from pydrake.geometry import Box, Capsule, Cylinder, Ellipsoid, Sphere

    if isinstance(shape, Sphere):
        return shape.radius()
    if isinstance(shape, Box):
        return 0.5 * float(np.linalg.norm(shape.size()))
    if isinstance(shape, Cylinder):
        return math.hypot(shape.radius(), 0.5 * shape.length())
    if isinstance(shape, Capsule):
        return shape.radius() + 0.5 * shape.length()
    if isinstance(shape, Ellipsoid):
        return max(shape.a(), shape.b(), shape.c())
    return math.inf


def robot_bounding_radius(plant, world) -> float:
    """A radius about the body origin that holds every robot collision geometry in every joint
    configuration (m): along each leg's chain of revolute joints, the distances between link
    origins add up (each is the same in every configuration: the child's origin lies on its
    joint's axis), and each geometry adds its distance from its link's origin plus its shape's
    radius. inf when a shape is not known (the queries then run every period)."""
    inspector = world.scene_graph.model_inspector()
    ctx = plant.CreateDefaultContext()
    base = plant.GetBodyByName("body", world.robot)
    parent_of = {}
    for ji in plant.GetJointIndices(world.robot):
        joint = plant.get_joint(ji)
        parent_of[joint.child_body().index()] = joint.parent_body()
    reach: dict = {base.index(): 0.0}

    def reach_of(body) -> float:
        if body.index() not in reach:
            parent = parent_of.get(body.index())
            if parent is None:
                return math.inf
            p_PL = plant.CalcRelativeTransform(ctx, parent.body_frame(), body.body_frame()).translation()
            reach[body.index()] = reach_of(parent) + float(np.linalg.norm(p_PL))
        return reach[body.index()]

    radius = 0.0
    for g in world.robot_geometries:
        body = plant.GetBodyFromFrameId(inspector.GetFrameId(g))
        p_LG = inspector.GetPoseInFrame(g).translation()
        radius = max(radius, reach_of(body) + float(np.linalg.norm(p_LG)) + shape_radius(inspector.GetShape(g)))
    return radius


@dataclass
class Measurements:
    """What a run measures on the true state (for scoring; never sent to the planner)."""

    peak_torque_ratio: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS))
    contact_events: int = 0            # robot-obstacle geometry pairs that came into contact
    contact_steps: int = 0             # control periods with any robot-obstacle contact
    min_clearance_m: float = math.inf  # least robot-obstacle distance (negative: penetration)
    fell: bool = False
    fell_at_s: float | None = None

    @property
    def max_torque_ratio(self) -> float:
        return float(np.max(self.peak_torque_ratio))


class SimRobot:
    """See the module docstring."""

    def __init__(self, scenario: Scenario, cfg: SimConfig = SimConfig(), *, camera_file: CameraFile | None = None,
                 robot: Robot | None = None, render: bool | None = None, mu_foot_floor: float | None = None):
        render = cfg.camera if render is None else render
        var = scenario.variation
        if robot is None:
            robot = vary_robot(default_robot(), link_mass_scale=var.link_mass_scale, payload_kg=var.payload_kg,
                               supply_voltage_V=var.supply_voltage_V or None)
        if mu_foot_floor is None and var.foot_friction > 0.0:
            mu_foot_floor = var.foot_friction
        camera_file = camera_file if camera_file is not None else default_camera()
        self._camera = None
        if render:             # the camera process builds its world while this one builds the physics
            from services.sim.camera_process import CameraProcess, RenderScene
            self._camera = CameraProcess(RenderScene(scenario=scenario, robot=robot, camera_file=camera_file,
                                                     time_step_s=cfg.time_step_s,
                                                     contact_approximation=cfg.contact_approximation,
                                                     mu_foot_floor=mu_foot_floor,
                                                     renderer=cfg.camera_renderer))
        self._capturing = False
        self._physics: ThreadPoolExecutor | None = None      # advance_async's thread (started on first use)
        self._period: Future | None = None                   # the period it is stepping
        self._physics_ident: int | None = None               # that thread's id while it steps
        try:
            self._build(scenario, cfg, camera_file, robot, mu_foot_floor)
            if self._camera is not None:
                self._camera.wait_ready()
        except BaseException:
            self.close()
            raise

    def _build(self, scenario: Scenario, cfg: SimConfig, camera_file: CameraFile, robot: Robot,
               mu_foot_floor: float | None) -> None:
        from pydrake.multibody.tree import PdControllerGains
        from pydrake.systems.analysis import Simulator
        from pydrake.systems.framework import DiagramBuilder

        from drake_model.model import actuator_indices
        from drake_model.world import build_world, set_robot_pose, standing_q

        self.cfg = cfg
        self.scenario = scenario
        var = scenario.variation
        self.robot = r = robot
        self.camera_file = camera_file
        self._servo_delay = int(round(var.servo_latency_s / cfg.control_period_s))
        self._delayed: collections.deque = collections.deque()
        builder = DiagramBuilder()
        self.world = w = build_world(builder, scenario, r, time_step=cfg.time_step_s,
                                     contact_approximation=cfg.contact_approximation, camera=self.camera_file,
                                     mu_foot_floor=mu_foot_floor)
        self.plant = plant = w.plant
        sc = cfg.servo
        self.stall = r.stall_torque_Nm.copy()
        self.w_max = r.max_speed_radps.copy()
        self.kp = self.stall / math.radians(sc.band_deg)
        self.kd = sc.damping_scale * self.stall / self.w_max
        self.q_lo, self.q_hi = r.joint_lower_rad, r.joint_upper_rad
        if sc.controller == "pd":
            for j, name in enumerate(self._joint_names()):
                plant.GetJointActuatorByName(name, w.robot).set_controller_gains(
                    PdControllerGains(p=float(self.kp[j]), d=float(self.kd[j])))
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self.pctx = plant.GetMyMutableContextFromRoot(self.context)
        inertia = np.tile(np.asarray(sc.reflected_inertia_kgm2, dtype=float), 6)
        self._u_index = actuator_indices(plant, w.robot)
        for j, name in enumerate(self._joint_names()):
            act = plant.GetJointActuatorByName(name, w.robot)
            act.SetGearRatio(self.pctx, 1.0)
            act.SetRotorInertia(self.pctx, float(inertia[j]))
        self.qi = w.q_indices()
        self.vi = w.v_indices()
        start = scenario.robot.start
        q0 = standing_q(r)
        set_robot_pose(plant, self.pctx, start, q0, r.stance.body_height_m + cfg.start_height_offset_m,
                       instance=w.robot, robot=r)
        self._desired = plant.get_desired_state_input_port(w.robot)
        self._actuation = plant.get_actuation_input_port(w.robot)
        self._net = plant.get_net_actuation_output_port(w.robot)
        self._actuation.FixValue(self.pctx, np.zeros(N_JOINTS))
        self.q_target = q0.copy()
        self.qd_target = np.zeros(N_JOINTS)
        self.t_target = 0.0
        self.q_ref = q0.copy()
        self.v_ref = np.zeros(N_JOINTS)
        if sc.controller == "pd":
            self._desired.FixValue(self.pctx, np.concatenate([self.q_ref, self.v_ref]))
        self.pid = control.PidState.zeros(N_JOINTS)
        self.fuzzy = None
        if sc.controller == "fuzzy_pid":
            ki, kd = sc.pid_ki_ratio * self.kp, sc.pid_kd_ratio * self.kp
            centres = control.default_centres(self.kp, ki, kd, boost=sc.fuzzy_boost)
            nominal = np.stack([self.kp, ki, kd], axis=-1)[:, None, :]
            self.fuzzy = control.FuzzyPidState(np.zeros(N_JOINTS), centres, 0.25 * nominal,
                                               (2.0 + 2.0 * sc.fuzzy_boost) * nominal)
        self.meas = Measurements()
        self.on_step = None                  # called as on_step(self, tau_applied) after every plant step
        self.period_peak = np.zeros(N_JOINTS)
        self._touching: set = set()
        self._body = plant.GetBodyByName("body", w.robot)
        self._tibias = [plant.GetBodyByName(f"leg{i}_tibia", w.robot) for i in range(1, 7)]
        self._robot_ids = set(w.robot_geometries)
        self._obstacle_ids = set(w.obstacle_geometries)
        self._robot_radius = robot_bounding_radius(plant, w)
        self._obstacle_centres = np.array([(o.center[0], o.center[1], 0.5 * o.size[2]) for o in scenario.obstacles],
                                          dtype=float).reshape(-1, 3)
        self._obstacle_radii = np.array([0.5 * math.sqrt(sum(v * v for v in o.size)) for o in scenario.obstacles])
        self.simulator.Initialize()

    @staticmethod
    def _joint_names():
        from shared.robot import JOINT_NAMES
        return JOINT_NAMES

    # ------------------------------------------------------------------ time and commands
    @property
    def t(self) -> float:
        self.settle()
        return float(self.context.get_time())

    def set_targets(self, q_rad: np.ndarray, qd_radps: np.ndarray | None = None) -> None:
        """The servos' new targets (a gait/joints message), from now on; with the scenario's
        `variation.servo_latency_s` (in whole control periods, one call a period), the targets
        given that many calls ago, and the servos keep their last ones until then."""
        self.settle()
        if self._servo_delay:
            self._delayed.append((q_rad, qd_radps))
            if len(self._delayed) <= self._servo_delay:
                return
            q_rad, qd_radps = self._delayed.popleft()
        self.q_target = np.clip(np.asarray(q_rad, dtype=float), self.q_lo, self.q_hi)
        self.qd_target = np.zeros(N_JOINTS) if qd_radps is None else np.asarray(qd_radps, dtype=float)
        self.t_target = self.t

    def _reference(self, t: float, dt: float) -> None:
        if self.cfg.servo.reference_hold == "extrapolate":
            goal = self.q_target + self.qd_target * (t + dt - self.t_target)
            rate = self.qd_target
        else:                                   # a staircase of held targets: no rate to follow
            goal = self.q_target
            rate = np.zeros(N_JOINTS)
        clipped = np.clip(goal, self.q_lo, self.q_hi)
        rate = np.where(clipped == goal, rate, 0.0)
        # a goal more than one gait tick's travel away is a step: the reference slews to it
        self.q_ref, self.v_ref = control.reference_step(self.q_ref, clipped, rate, self.w_max, dt,
                                                        self.w_max * self.cfg.control_period_s)

    # ------------------------------------------------------------------ stepping
    def advance(self) -> None:
        """One control period: the servos track the reference for cfg.steps_per_control steps."""
        self.settle()
        self._step_period()

    def advance_async(self) -> None:
        """Start one control period (`advance()`) on the physics thread and return; `settle()`
        waits for it (pydrake lets go of Python's lock while the plant steps)."""
        self.settle()
        if self._physics is None:
            self._physics = ThreadPoolExecutor(max_workers=1, thread_name_prefix="physics")
        self._period = self._physics.submit(self._step_period)

    def settle(self) -> None:
        """Wait for the period `advance_async()` started (re-raising what it raised); at once
        when none is running, or when called from the physics thread itself (an on_step hook)."""
        period = self._period
        if period is None or self._physics_ident == threading.get_ident():
            return
        self._period = None
        period.result()

    def _step_period(self) -> None:
        self._physics_ident = threading.get_ident()
        try:
            self._stepping()
        finally:
            self._physics_ident = None

    def _stepping(self) -> None:
        cfg = self.cfg
        dt = cfg.time_step_s
        sc = cfg.servo
        t = float(self.context.get_time())
        peak = self.meas.peak_torque_ratio
        self.period_peak = period = np.zeros(N_JOINTS)   # peak |tau| / stall of this period, per joint
        for _ in range(cfg.steps_per_control):
            self._reference(t, dt)
            if sc.controller == "pd":
                v_d = self.v_ref if sc.velocity_feedforward else np.zeros(N_JOINTS)
                self._desired.FixValue(self.pctx, np.concatenate([self.q_ref, v_d]))
            else:
                x = self.plant.GetPositions(self.pctx)
                v = self.plant.GetVelocities(self.pctx)
                e = self.q_ref - x[self.qi]
                e_dot = self.v_ref - v[self.vi]
                if sc.controller == "pid":
                    tau = control.pid_torque(self.pid, e, e_dot, dt, self.kp, sc.pid_ki_ratio * self.kp,
                                             sc.pid_kd_ratio * self.kp, self.stall, sc.pid_i_max)
                else:
                    tau = control.fuzzy_pid_torque(self.fuzzy, e, e_dot, dt, sc.fuzzy_eps, self.stall,
                                                   gamma=np.asarray(sc.fuzzy_gamma), lam=sc.fuzzy_lambda_s,
                                                   sigma=sc.fuzzy_sigma_per_s, i_max=sc.pid_i_max)
                u = np.zeros(N_JOINTS)
                u[self._u_index] = tau
                self._actuation.FixValue(self.pctx, u)
            t += dt
            self.simulator.AdvanceTo(t, interruptible=False)
            tau_applied = np.asarray(self._net.Eval(self.pctx))[self._u_index]
            np.maximum(period, np.abs(tau_applied) / self.stall, out=period)
            np.maximum(peak, period, out=peak)
            if self.on_step is not None:
                self.on_step(self, tau_applied)
        self._measure()

    def _measure(self) -> None:
        m = self.meas
        X = self.plant.EvalBodyPoseInWorld(self.pctx, self._body)
        z = X.translation()[2]
        from pydrake.math import RollPitchYaw
        rpy = RollPitchYaw(X.rotation()).vector()
        if not m.fell and (z < self.cfg.fall_height_m or abs(rpy[0]) > self.cfg.fall_tilt_rad
                           or abs(rpy[1]) > self.cfg.fall_tilt_rad):
            m.fell = True
            m.fell_at_s = self.t
        if not self._obstacle_ids:
            return
        # A lower bound on every robot-obstacle distance: bounding spheres of the whole robot (about
        # the body origin) and of each box. The geometry queries only run when the bound says a
        # contact or a new least distance is possible, so the measurements are those of a query
        # every period.
        d_lb = float(np.min(np.linalg.norm(self._obstacle_centres - X.translation(), axis=1)
                            - self._obstacle_radii)) - self._robot_radius
        may_touch = d_lb <= CONTACT_BOUND_MARGIN_M
        may_be_nearer = d_lb < m.min_clearance_m and d_lb <= self.cfg.clearance_query_m
        if not (may_touch or may_be_nearer):
            self._touching = set()
            return
        query = self.plant.get_geometry_query_input_port().Eval(self.pctx)
        touching = set()
        if may_touch:
            for pair in query.ComputePointPairPenetration():
                a, b = pair.id_A, pair.id_B
                if (a in self._robot_ids and b in self._obstacle_ids) or (b in self._robot_ids and a in self._obstacle_ids):
                    touching.add((a, b) if a < b else (b, a))
        m.contact_events += len(touching - self._touching)
        m.contact_steps += bool(touching)
        self._touching = touching
        if may_be_nearer:
            # only a pair nearer than the least distance so far can change it: the query's bound
            bound = max(0.0, min(self.cfg.clearance_query_m, m.min_clearance_m))
            for sd in query.ComputeSignedDistancePairwiseClosestPoints(bound):
                a, b = sd.id_A, sd.id_B
                if (a in self._robot_ids and b in self._obstacle_ids) or (b in self._robot_ids and a in self._obstacle_ids):
                    m.min_clearance_m = min(m.min_clearance_m, float(sd.distance))

    # ------------------------------------------------------------------ sensing (truth and camera)
    def truth(self) -> dict:
        """The true state: pose (x, y, z, roll, pitch, yaw) and twist in W, feet in W (6, 3)."""
        from pydrake.math import RollPitchYaw

        self.settle()
        X = self.plant.EvalBodyPoseInWorld(self.pctx, self._body)
        V = self.plant.EvalBodySpatialVelocityInWorld(self.pctx, self._body)
        rpy = RollPitchYaw(X.rotation()).vector()
        l3 = self.robot.leg.l3
        feet = np.array([self.plant.EvalBodyPoseInWorld(self.pctx, b).multiply(np.array([l3, 0.0, 0.0]))
                         for b in self._tibias])
        return {"pose": np.concatenate([X.translation(), rpy]),
                "twist": np.concatenate([V.translational(), V.rotational()]),
                "p_WF_W": feet}

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        self.settle()
        x = self.plant.GetPositions(self.pctx)
        v = self.plant.GetVelocities(self.pctx)
        return x[self.qi].copy(), v[self.vi].copy()

    @property
    def render_time_s(self) -> float:
        """Seconds spent rendering, in the camera process."""
        return self._camera.render_time_s if self._camera is not None else 0.0

    def capture(self) -> None:
        """Start rendering the camera's frame of the state now, in the camera process; `frame()`
        returns it. One capture at a time."""
        if self._camera is None:
            raise RuntimeError("the camera is off (SimConfig.camera = false)")
        if self._capturing:
            raise RuntimeError("capture(): the previous frame was not taken with frame()")
        self.settle()
        self._camera.submit(self.plant.GetPositions(self.pctx))
        self._capturing = True

    def frame(self) -> np.ndarray:
        """The frame of the last `capture()`, (H, W, 3) uint8 in OpenCV's BGR order (waits for it)."""
        if not self._capturing:
            raise RuntimeError("frame(): no capture() in progress")
        self._capturing = False
        return self._camera.result()

    def render_bgr(self) -> np.ndarray:
        """The camera's colour frame now, (H, W, 3) uint8 in OpenCV's BGR order."""
        self.capture()
        return self.frame()

    def close(self) -> None:
        """Stop the camera process (after the period in progress, if any). The SimRobot can still
        step, but no longer render."""
        if self._physics is not None:
            try:
                self.settle()
            finally:
                self._physics.shutdown(wait=True)
                self._physics = None
        if self._camera is not None:
            self._camera.close()
            self._camera = None
