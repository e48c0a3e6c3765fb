"""The sim service: the Drake robot with its simulated servos and camera, the real-time node and
the lockstep handshake (services/sim), driven in-process."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pydrake")

from drake_model.world import standing_q
from services.sim.config import ServoConfig, SimConfig
from services.sim.frames import camera_message, truth_message
from services.sim.robot import SimRobot
from shared.config import ConfigError, from_dict
from shared.messages import CameraImage, Truth, decode, encode
from shared.robot import default_robot, joint_index
from shared.scenario import Goal, Obstacle, RobotStart, Scenario

R = default_robot()


def scenario(*obstacles, start=(0.0, 0.0, 0.0)) -> Scenario:
    return Scenario(name="t", duration_s=10.0, robot=RobotStart(start), goal=Goal(position=(3.0, 0.0)),
                    obstacles=tuple(obstacles))


def hold(sim: SimRobot, seconds: float, q=None) -> None:
    q = standing_q(R) if q is None else q
    for _ in range(int(round(seconds / sim.cfg.control_period_s))):
        sim.set_targets(q, np.zeros(18))
        sim.advance()


@pytest.fixture(scope="module")
def standing():
    sim = SimRobot(scenario(), SimConfig(camera=False))
    hold(sim, 1.0)
    return sim


def test_the_robot_stands_on_its_servos(standing):
    pose = standing.truth()["pose"]
    assert pose[2] == pytest.approx(R.stance.body_height_m, abs=0.003)
    assert abs(pose[3]) < 0.01 and abs(pose[4]) < 0.01
    assert not standing.meas.fell
    # standing on six legs needs well under half the femur servos' stall torque
    assert 0.05 < standing.meas.max_torque_ratio < 0.6


def test_truth_has_every_foot_on_the_floor_and_round_trips(standing):
    truth = standing.truth()
    z = truth["p_WF_W"][:, 2]
    np.testing.assert_allclose(z, R.body.foot_radius_m, atol=0.002)
    msg = decode(encode(truth_message(truth, 1.0, 3, 0)), Truth)
    np.testing.assert_allclose(msg.pose, truth["pose"])


def test_servo_reference_moves_no_faster_than_the_servo():
    sim = SimRobot(scenario(), SimConfig(camera=False))
    q = standing_q(R)
    j = joint_index(1, "femur")
    target = q.copy()
    target[j] -= 0.4                                   # a 0.4 rad step: the servo takes ~76 ms
    sim.set_targets(target, np.zeros(18))
    sim.advance()                                      # 20 ms
    moved = q[j] - sim.q_ref[j]
    assert moved == pytest.approx(R.max_speed_radps[j] * sim.cfg.control_period_s, rel=1e-6)
    peak_speed = 0.0
    for _ in range(10):
        sim.advance()
        peak_speed = max(peak_speed, abs(sim.joint_state()[1][j]))
    assert sim.q_ref[j] == pytest.approx(target[j])
    assert peak_speed <= 1.1 * R.max_speed_radps[j]


def test_torque_is_clamped_at_stall_whatever_the_command():
    sim = SimRobot(scenario(), SimConfig(camera=False))
    q = standing_q(R)
    bad = q + np.where(np.arange(18) % 3 == 1, 1.2, 0.0)     # every femur far off: saturates
    for _ in range(5):
        sim.set_targets(bad, np.zeros(18))
        sim.advance()
    assert sim.meas.max_torque_ratio == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("controller", ["pid", "fuzzy_pid"])
def test_the_papers_controllers_hold_the_stance(controller):
    cfg = SimConfig(camera=False, servo=ServoConfig(controller=controller))
    sim = SimRobot(scenario(), cfg)
    hold(sim, 1.0)
    pose = sim.truth()["pose"]
    assert pose[2] == pytest.approx(R.stance.body_height_m, abs=0.004)
    assert not sim.meas.fell and sim.meas.max_torque_ratio < 0.9


@pytest.mark.parametrize("controller", ["pid", "fuzzy_pid"])
def test_the_papers_controllers_walk_the_tripod_below_stall(controller):
    """The gait (in-process) walks the robot 4 s at the planner's 0.06 m/s: the swing legs'
    reference is re-anchored every tick, which once kicked the D term into the stall clamp."""
    from shared.gait import Command, Gait

    sim = SimRobot(scenario(), SimConfig(camera=False, servo=ServoConfig(controller=controller)))
    gait = Gait()
    for k in range(200):
        out = gait.step(Command(min(0.06, 0.06 * k / 50), 0.0, 0.0)) if k else gait.last
        sim.set_targets(out.q, out.qd)
        sim.advance()
    assert sim.truth()["pose"][0] > 0.15 and not sim.meas.fell
    assert sim.meas.max_torque_ratio < 0.95


def test_a_box_touching_a_leg_is_one_contact_event_and_negative_clearance():
    # a box where leg 1's foot stands (x = l_p + reach = 0.1975 m)
    sim = SimRobot(scenario(Obstacle(center=(0.25, 0.0), size=(0.1, 0.1, 0.1))), SimConfig(camera=False))
    hold(sim, 0.2)
    assert sim.meas.contact_events >= 1 and sim.meas.min_clearance_m < 0.0


def test_clearance_to_a_box_ahead_is_its_distance_to_the_nearest_foot():
    sim = SimRobot(scenario(Obstacle(center=(0.6, 0.0), size=(0.2, 0.2, 0.2))), SimConfig(camera=False))
    hold(sim, 0.1)
    # box face at x = 0.5; leg 1's foot sphere reaches x = 0.1975 + 0.010
    assert sim.meas.min_clearance_m == pytest.approx(0.5 - 0.2075, abs=0.01)
    assert sim.meas.contact_events == 0


def test_the_camera_sees_a_dark_box_ahead_where_vision_finds_it():
    import cv2

    from services.vision.pipeline import Pipeline, PipelineConfig
    from shared.bus import DEPLOY_DIR
    from shared.camera import CameraModel, load_camera_file

    cam = load_camera_file(DEPLOY_DIR / "camera.toml")
    box = Obstacle(center=(1.2, 0.0), size=(0.25, 0.25, 0.25), color=(0.1, 0.1, 0.1))
    sim = SimRobot(scenario(box), SimConfig(), camera_file=cam)
    hold(sim, 0.2)
    img = sim.render_bgr()
    assert img.shape == (cam.height, cam.width, 3) and img.dtype == np.uint8
    det = Pipeline(CameraModel(cam), PipelineConfig()).process(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    assert det.obstacle
    # the box's near face: x = 1.2 - 0.125 = 1.075 in W, the camera's ground point at mount_x_m
    expected = 1.075 - cam.mount_x_m - sim.truth()["pose"][0]
    assert det.blob.distance_m == pytest.approx(expected, rel=0.1)
    assert abs(det.blob.bearing_rad) < 0.05
    msg = decode(encode(camera_message(img, 0.5, 7)), CameraImage)
    assert (msg.width, msg.height, msg.encoding, msg.seq) == (cam.width, cam.height, "bgr8", 7)


def test_the_real_time_node_publishes_truth_each_tick_and_a_frame_every_fifth():
    from services.sim.node import SimNode
    cfg = SimConfig()
    sim = SimRobot(scenario(), cfg)
    node = SimNode(sim, cfg)
    topics = [topic for k in range(10) for topic, _m in node.on_tick(0.02 * k)]
    assert topics.count("state_truth") == 10 and topics.count("camera_image") == 2
    assert sim.t == pytest.approx(10 * cfg.control_period_s)


def test_config_checks_name_the_field():
    with pytest.raises(ConfigError) as e:
        from_dict(SimConfig, {"control_period_s": 0.005, "time_step_s": 0.002})
    assert "control_period_s" in str(e.value)
    with pytest.raises(ConfigError) as e:
        from_dict(SimConfig, {"servo": {"controller": "bang_bang"}})
    assert "servo.controller" in str(e.value)


def test_the_robots_bounding_radius_holds_every_collision_geometry_in_any_joint_configuration():
    from services.sim.robot import robot_bounding_radius, shape_radius

    sim = SimRobot(scenario(Obstacle(center=(0.6, 0.0), size=(0.2, 0.2, 0.2))), SimConfig(camera=False))
    plant, w = sim.plant, sim.world
    R_bound = robot_bounding_radius(plant, w)
    inspector = w.scene_graph.model_inspector()
    ctx = plant.CreateDefaultContext()
    body = plant.GetBodyByName("body", w.robot)
    rng = np.random.default_rng(4)
    worst = 0.0
    for _ in range(200):
        q = plant.GetPositions(ctx)
        q[sim.qi] = rng.uniform(R.joint_lower_rad, R.joint_upper_rad)
        plant.SetPositions(ctx, q)
        p_WB = plant.EvalBodyPoseInWorld(ctx, body).translation()
        for g in w.robot_geometries:
            frame_body = plant.GetBodyFromFrameId(inspector.GetFrameId(g))
            p_WG = plant.EvalBodyPoseInWorld(ctx, frame_body).multiply(inspector.GetPoseInFrame(g).translation())
            worst = max(worst, float(np.linalg.norm(p_WG - p_WB)) + shape_radius(inspector.GetShape(g)))
    assert worst <= R_bound + 1e-9
    assert R_bound < worst + 0.08                  # a bound, not a wild one


def test_skipping_the_geometry_queries_by_the_bounding_spheres_measures_what_every_period_queries_would():
    """The robot is carried past two boxes (its body set period by period, its legs walking in
    place): a SimRobot that skips the queries when the bounding spheres are apart measures the same
    contacts and least clearance, period by period, as one that queries every period."""
    from pydrake.math import RigidTransform

    boxes = (Obstacle(center=(0.0, 0.30), size=(0.2, 0.2, 0.2)), Obstacle(center=(0.2, -0.75), size=(0.3, 0.2, 0.25)))
    sims = [SimRobot(scenario(*boxes, start=(-1.2, 0.0, 0.0)), SimConfig(camera=False)) for _ in range(2)]
    sims[1]._robot_radius = float("inf")           # never skips
    q0 = standing_q(R)
    traces: list[list] = [[], []]
    for k, x in enumerate(np.linspace(-1.2, 1.2, 80)):
        q = q0.copy()
        q[0::3] += 0.2 * np.sin(0.5 * k)
        for sim, trace in zip(sims, traces):
            body = sim.plant.GetBodyByName("body", sim.world.robot)
            sim.plant.SetFreeBodyPose(sim.pctx, body, RigidTransform([x, 0.05 * np.sin(0.3 * k), 0.09]))
            sim.set_targets(q, np.zeros(18))
            sim.advance()
            m = sim.meas
            trace.append((m.contact_events, m.contact_steps, m.min_clearance_m))
    assert traces[0] == traces[1]
    assert traces[0][-1][0] >= 1 and traces[0][-1][2] < 0.0      # it did touch the near box


def varied(**kw) -> Scenario:
    import dataclasses

    from shared.scenario import Variation
    return dataclasses.replace(scenario(Obstacle(center=(0.8, 0.0), size=(0.25, 0.25, 0.25))), variation=Variation(**kw))


def test_a_scenarios_variation_changes_the_robots_masses_and_its_servos_supply():
    from shared.robot import vary_robot

    nominal = SimRobot(scenario(), SimConfig(camera=False))
    sim = SimRobot(varied(link_mass_scale=1.2, payload_kg=0.3, supply_voltage_V=4.8), SimConfig(camera=False))
    mass = lambda s: sum(s.plant.get_body(i).default_mass() for i in s.plant.GetBodyIndices(s.world.robot))  # noqa: E731
    want = vary_robot(R, link_mass_scale=1.2, payload_kg=0.3)
    assert mass(sim) == pytest.approx(want.mass.total_kg, rel=1e-6)
    assert mass(sim) == pytest.approx(mass(nominal) + 0.3 + 6 * 0.2 * R.mass.leg_kg, rel=1e-6)
    assert np.all(sim.stall < nominal.stall) and np.all(sim.w_max < nominal.w_max)      # 4.8 V against 6 V


def test_a_servo_latency_applies_each_target_that_many_periods_later():
    sim = SimRobot(varied(servo_latency_s=0.04), SimConfig(camera=False))
    q0 = sim.q_target.copy()
    q1 = standing_q(R)
    q1[joint_index(1, "coxa")] += 0.2
    sim.set_targets(q1)
    sim.advance()
    sim.set_targets(q1)
    assert np.allclose(sim.q_target, q0)          # two periods later, not one
    sim.advance()
    sim.set_targets(q1)
    assert np.allclose(sim.q_target, np.clip(q1, R.joint_lower_rad, R.joint_upper_rad))


def test_camera_exposure_and_noise_are_applied_to_every_frame_repeatably():
    frames = {}
    for name, kw in (("nominal", {}), ("dark", {"camera_exposure": 0.5}),
                     ("noisy", {"camera_noise_sigma": 8.0, "seed": 3}), ("noisy_again", {"camera_noise_sigma": 8.0, "seed": 3})):
        sim = SimRobot(varied(**kw), SimConfig())
        frames[name] = sim.render_bgr().astype(float)
        sim.close()
    assert frames["dark"].mean() == pytest.approx(0.5 * frames["nominal"].mean(), rel=0.02)
    noise = frames["noisy"] - frames["nominal"]
    assert 6.0 < noise.std() < 9.0 and abs(noise.mean()) < 1.0     # the sky clips at 255
    assert np.array_equal(frames["noisy"], frames["noisy_again"])
