"""The planner's logic (services/planner), driven without transport.

Behaviours of the paper's Fig. 17 loop: follow the default path, look, obstacle ahead -> avoid
with a margin, rejoin, stop at the goal, stop when an obstacle is too close; it steers on
odometry and vision only, never on state/truth. Most cases run the planner against the
kinematic robot and ideal camera of services.planner.kinematic (first-order velocity lag).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from services.planner.avoid import DetourParams, KeepOut, OffsetProfile, plan_detour
from services.planner.config import PlannerConfig
from services.planner.follower import velocity_profile
from services.planner.geometry import Polyline
from services.planner.kinematic import Box, IdealCamera, detect, simulate
from services.planner.node import PlannerNode
from services.planner.tracker import ObstacleMemory, sighting_of
from shared.bus import InMemoryBus
from shared.camera import default_camera
from shared.geometry import wrap_angle
from shared.keys import Keys
from shared.messages import ObstacleDetection, Odometry, PlannerCmd, Truth
from shared.service import NodeRunner
from tests.conftest import ROOT

ROBOT_R = 0.21     # body centre to the outermost foot (the kinematic check's robot radius)


def odo(t, x, y, yaw=0.0, seq=0) -> Odometry:
    return Odometry(stamp=t, seq=seq, pose=np.array([x, y, 0.09, 0.0, 0.0, yaw]), twist=np.zeros(6))


def cmd_of(outputs) -> PlannerCmd:
    cmds = [m for topic, m in outputs if topic == "planner_cmd"]
    assert len(cmds) == 1
    return cmds[0]


def sighting(t, distance, bearing=0.0, width=0.25, seq=1) -> ObstacleDetection:
    return ObstacleDetection(stamp=t, seq=seq, frame_seq=seq, frame_stamp=t, obstacle=True, area_px=1000.0,
                             bearing_rad=bearing, distance_m=distance, width_m=width, n_blobs=1)


# ------------------------------------------------------------------ geometry and detour planning

def test_polyline_projection_signs_the_lateral_offset_left_positive():
    line = Polyline([(0.0, 0.0), (2.0, 0.0)])
    s, d, lat = line.project((0.5, 0.3))
    assert s == pytest.approx(0.5) and d == pytest.approx(0.3) and lat == pytest.approx(0.3)
    assert line.project((1.5, -0.2))[2] == pytest.approx(-0.2)


def test_polyline_projection_respects_the_progress_window():
    # a U-shaped path: the point is near both legs; the window keeps the leg the robot is on
    u = Polyline([(0.0, 0.0), (1.0, 0.0), (1.0, 0.2), (0.0, 0.2)])
    s_far, *_ = u.project((0.5, 0.12))
    s_near, *_ = u.project((0.5, 0.12), s_hint=0.5, back=0.1, ahead=0.3)
    assert s_far > 1.2 and s_near == pytest.approx(0.5)


def test_wrap_angle_keeps_angles_in_minus_pi_to_pi():
    for a in (-7.0, -math.pi, 0.0, 3.5, 10.0):
        w = wrap_angle(a)
        assert -math.pi <= w < math.pi and math.isclose(math.cos(w), math.cos(a), abs_tol=1e-12)


@pytest.mark.parametrize("lateral", [0.0, 0.12, -0.2])
def test_detour_keeps_the_body_centre_outside_the_keep_out_disc(lateral):
    base = Polyline([(0.0, 0.0), (3.0, 0.0)])
    prof = OffsetProfile(base, 0.01)
    disc = KeepOut(s=1.3, l=lateral, R=0.48)
    plan = plan_detour(prof, 0.0, [disc])
    assert plan is not None
    pts = plan.profile.points(0.0, 0.01)
    dist = np.hypot(pts[:, 0] - 1.3, pts[:, 1] - lateral)
    assert dist.min() >= disc.R - 1e-6
    # it passes on the side away from the obstacle's offset (the shorter way round)
    side = np.sign(plan.profile.d[np.argmin(np.abs(plan.profile.s - 1.3))])
    assert side == (-1.0 if lateral > 0 else 1.0) or lateral == 0.0


def test_detour_is_smooth_and_no_steeper_than_its_slope_limit():
    base = Polyline([(0.0, 0.0), (3.0, 0.0)])
    params = DetourParams(slope_max=0.9)
    plan = plan_detour(OffsetProfile(base, 0.01), 0.0, [KeepOut(1.3, 0.0, 0.48)], params)
    d, h = plan.profile.d, plan.profile.h
    slope = np.diff(d) / h
    curvature = np.diff(slope) / h
    assert np.abs(slope).max() <= params.slope_max + 1e-6
    assert np.abs(curvature).max() < 12.0             # radius of curvature above ~8 cm everywhere


def test_detour_rejoins_the_default_path_and_ends_on_the_goal():
    base = Polyline([(0.0, 0.0), (3.0, 0.0)])
    plan = plan_detour(OffsetProfile(base, 0.01), 0.0, [KeepOut(1.3, 0.0, 0.48)])
    assert plan.profile.rejoin_s() < 2.6
    assert abs(plan.profile.d[-1]) < 1e-9


def test_detour_never_moves_the_path_under_the_robot():
    base = Polyline([(0.0, 0.0), (3.0, 0.0)])
    first = plan_detour(OffsetProfile(base, 0.01), 0.0, [KeepOut(1.3, 0.1, 0.48)])
    s_robot = 0.9
    second = plan_detour(first.profile, s_robot, [KeepOut(1.3, 0.1, 0.48), KeepOut(2.4, -0.3, 0.5)])
    assert second is not None
    here = second.profile.s <= s_robot + DetourParams().lead_m
    np.testing.assert_allclose(second.profile.d[here], first.profile.d[here], atol=1e-12)


def test_no_detour_when_obstacles_block_every_way_from_here():
    base = Polyline([(0.0, 0.0), (3.0, 0.0)])
    wall = [KeepOut(0.5, l, 0.3) for l in np.linspace(-3.0, 3.0, 21)]
    assert plan_detour(OffsetProfile(base, 0.01), 0.0, wall) is None


def test_obstacle_memory_merges_sightings_and_confirms_after_two():
    mem = ObstacleMemory(confirm=2)
    a = mem.add((1.30, 0.02), 0.18, 1.2, 0.0)
    assert mem.confirmed() == []
    b = mem.add((1.27, -0.01), 0.18, 1.1, 0.1)
    assert a is b and mem.confirmed() == [a]
    assert a.p_W[0] == pytest.approx(1.285, abs=0.01)
    other = mem.add((2.5, 0.6), 0.2, 1.5, 0.2)
    assert other is not a and len(mem.items) == 2


def test_a_narrower_nearer_sighting_does_not_shrink_a_remembered_obstacle():
    """A box seen whole from 1.2 m, then near and cut by the image's side (its seen width a part
    of it): the nearer sighting moves the centre most, but the radius stays the largest seen."""
    mem = ObstacleMemory(confirm=2)
    a = mem.add((1.30, 0.02), 0.21, 1.2, 0.0)
    mem.add((1.28, 0.00), 0.09, 0.5, 0.1)
    assert a.radius_m == pytest.approx(0.21)
    assert a.p_W[0] == pytest.approx(1.28, abs=0.005)         # weight 1/(r^2 + 0.05): the near one counts most
    mem.add((1.29, 0.01), 0.24, 0.9, 0.2)                     # seen on its diagonal: wider
    assert a.radius_m == pytest.approx(0.24) and len(mem.items) == 1


def test_a_box_seen_corner_on_gets_the_depth_and_radius_of_its_bounding_box():
    """Vision's base width of a box seen corner on is its corner, a few centimetres; the box spans
    about its diagonal across the image. The disc's depth and radius come from that extent."""
    import dataclasses as dc

    from services.planner.dead_reckoning import Pose2
    from services.planner.tracker import ObstacleTracker, bbox_width_m
    from shared.camera import CameraModel

    cam = default_camera()
    model = CameraModel(cam)
    diag = 0.30 * math.sqrt(2.0)                                   # a 0.30 m box, 45 deg to the view
    x_g = 0.8                                                      # its near corner 0.8 m ahead
    v_row = model.project(np.array([x_g, 0.0, 0.0]))[1]            # the corner's row
    u_l = model.project(np.array([x_g, diag / 2, 0.0]))[0]
    u_r = model.project(np.array([x_g, -diag / 2, 0.0]))[0]
    det = ObstacleDetection(stamp=1.0, seq=1, frame_seq=1, frame_stamp=1.0, obstacle=True, area_px=5000.0,
                            bbox=np.array([u_l + 0.5, v_row - 60.0, u_r - u_l, 60.0]), distance_m=x_g,
                            bearing_rad=0.0, width_m=0.03)
    assert bbox_width_m(det, cam) == pytest.approx(diag, rel=0.05)
    tracker = ObstacleTracker(PlannerConfig(), cam)
    tracker.look(det, 1.0, lambda t: Pose2(t, 0.0, 0.0, 0.0))
    (item,) = tracker.memory.items
    assert item.radius_m == pytest.approx(0.5 * math.hypot(0.03, diag), rel=0.06)       # 0.21 m: not 0.13
    p_C = item.p_W[0] - cam.mount_x_m                                # the disc's centre ahead of the camera
    assert p_C == pytest.approx(x_g + diag / 2, abs=0.03)          # half the diagonal beyond the corner
    face_on = dc.replace(det, bbox=np.array([u_l + 0.5, v_row - 60.0, 1.0, 60.0]), width_m=0.30)
    assert bbox_width_m(face_on, cam) < 0.01                        # a narrow bbox changes nothing
    for cut in ([0.0, v_row - 60.0, u_r + 0.5, 60.0], [u_l + 0.5, v_row - 60.0, cam.width - u_l - 0.5, 60.0]):
        # a bbox cut by the image's side (a blob running out of view) measures the image: no extent
        assert bbox_width_m(dc.replace(det, bbox=np.array(cut)), cam) == 0.0


def test_obstacle_memory_forgets_an_unconfirmed_one_frame_sighting():
    mem = ObstacleMemory(confirm=2, expire_s=1.0)
    mem.add((1.0, 0.0), 0.2, 1.0, 0.0)
    mem.expire(2.0)
    assert mem.items == []


def test_velocity_profile_slows_into_corners_and_stops_at_the_end():
    poly = Polyline([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)])
    from services.planner.geometry import resample
    poly = Polyline(resample(poly.points, 0.02))
    v = velocity_profile(poly, 0.06, 0.04, 0.03)
    corner = int(np.argmin(np.abs(poly.s - 1.0)))
    assert v[-1] == 0.0 and v[corner] < 0.01 and v[corner // 2] == pytest.approx(0.06)


# ------------------------------------------------------------------ sightings -> obstacles

def test_sighting_to_body_uses_ground_distance_and_bearing_from_the_camera_file():
    cam = dataclasses.replace(default_camera(), mount_x_m=0.11)
    seen = sighting_of(sighting(0.0, 1.0, bearing=math.atan2(0.2, 1.0), width=0.3), cam, PlannerConfig())
    assert seen.p_E_B == pytest.approx([1.11, 0.2])
    assert seen.range_m == pytest.approx(math.hypot(1.0, 0.2)) and seen.width_m == 0.3


def test_no_sighting_without_an_obstacle_or_a_distance():
    cfg, cam = PlannerConfig(), default_camera()
    empty = ObstacleDetection(stamp=0.0, obstacle=False)
    assert sighting_of(empty, cam, cfg) is None
    assert sighting_of(dataclasses.replace(sighting(0.0, 1.0), distance_m=None), cam, cfg) is None


# ------------------------------------------------------------------ the node's behaviours

def test_follows_the_straight_default_path_and_stops_at_the_goal():
    cfg = PlannerConfig(start=(0.0, 0.0, 0.0), goal=(2.0, 0.0), speed_mps=0.06)
    r = simulate(cfg, [], duration_s=80.0)
    assert r.goal_reached and r.state == "goal"
    assert r.path_error_mm_max < 0.5
    assert math.hypot(r.final[0] - 2.0, r.final[1]) < 0.02


def test_stops_at_the_goal_with_zero_velocity():
    cfg = PlannerConfig(start=(0.0, 0.0, 0.0), goal=(1.0, 0.0))
    n = PlannerNode(cfg)
    out = n.on_message("odometry", odo(10.0, 1.0 - 0.002, 0.0), 10.0)
    c = cmd_of(out)
    assert n.state == "goal" and c.stop and (c.vx_mps, c.vy_mps, c.yaw_rate_radps) == (0.0, 0.0, 0.0)
    path = [m for t, m in out if t == "planner_path"]
    assert path and path[-1].state == "goal"
    # and it stays stopped
    assert cmd_of(n.on_message("odometry", odo(10.02, 0.99, 0.05), 10.02)).stop


def test_sees_a_box_ahead_walks_around_it_with_margin_and_rejoins():
    cfg = PlannerConfig(start=(0.0, 0.0, 0.0), goal=(3.0, 0.0), speed_mps=0.06)
    r = simulate(cfg, [Box((1.3, 0.0), (0.25, 0.25))], duration_s=150.0)
    kinds = [e for _t, e in r.events]
    assert "avoid" in kinds and kinds.index("avoid") < kinds.index("rejoined") < kinds.index("goal")
    assert r.goal_reached and r.collisions == 0
    assert r.min_clearance_m > 0.05                     # body clear of the box beyond its half width
    assert r.path_error_mm_max_3s < 5.0                 # it walks the path it publishes


def test_one_look_every_3s_as_in_the_paper_still_confirms_and_passes_the_box():
    """Fig. 17's look every 3 s: a first sighting must live until the second look confirms it
    (a 1 s expiry dropped it every time, and the robot walked through the box)."""
    cfg = PlannerConfig(start=(0.0, 0.0, 0.0), goal=(3.0, 0.0), speed_mps=0.06, image_period_s=3.0)
    assert cfg.obstacle_expire_s < cfg.image_period_s
    r = simulate(cfg, [Box((1.3, 0.0), (0.25, 0.25))], duration_s=150.0, frame_period_s=3.0)
    kinds = [e for _t, e in r.events]
    assert "avoid" in kinds and r.goal_reached and r.collisions == 0
    assert r.min_clearance_m > 0.05


def test_publishes_the_avoidance_path_it_follows_then_clears_it():
    cfg = PlannerConfig(start=(0.0, 0.0, 0.0), goal=(3.0, 0.0))
    n = PlannerNode(cfg)
    box = [Box((1.3, 0.0), (0.25, 0.25))]
    paths = []
    for k in range(3):
        t = 0.1 * k
        n.on_message("obstacle", detect((0.0, 0.0, 0.0), box, n.camera.mount_x_m, IdealCamera.of(n.camera), k + 1, t), t)
        paths += [m for topic, m in n.on_message("odometry", odo(t, 0.0, 0.0), t) if topic == "planner_path"]
    avoiding = [p for p in paths if len(p.avoid_path)]
    assert avoiding and avoiding[-1].state == "avoid"
    ap = avoiding[-1].avoid_path
    assert np.hypot(ap[:, 0] - 1.3, ap[:, 1]).min() > 0.125 + cfg.clearance_m - 1e-3
    np.testing.assert_allclose(avoiding[-1].default_path, [[0.0, 0.0], [3.0, 0.0]])


def test_passes_an_offset_box_on_its_free_side():
    cfg = PlannerConfig(start=(0.0, 0.0, 0.0), goal=(3.0, 0.0), speed_mps=0.06)
    r = simulate(cfg, [Box((1.4, 0.18), (0.3, 0.3))], duration_s=150.0, keep_trajectory=True)
    traj = r.trajectory
    beside = traj[np.argmin(np.abs(traj[:, 1] - 1.4))]
    assert beside[2] < -0.2                              # went round on the right (y < 0)
    assert r.goal_reached and r.collisions == 0


def test_ignores_a_box_well_beside_the_path():
    cfg = PlannerConfig(start=(0.0, 0.0, 0.0), goal=(3.0, 0.0), speed_mps=0.06)
    r = simulate(cfg, [Box((1.5, 0.9), (0.25, 0.25))], duration_s=100.0)
    assert "avoid" not in [e for _t, e in r.events]
    assert r.goal_reached and r.path_error_mm_max < 0.5


def test_a_single_false_sighting_does_not_make_it_swerve():
    cfg = PlannerConfig(start=(0.0, 0.0, 0.0), goal=(3.0, 0.0))
    n = PlannerNode(cfg)
    n.on_message("obstacle", sighting(0.0, 0.8), 0.0)
    n.on_message("odometry", odo(0.0, 0.0, 0.0), 0.0)
    for k in range(1, 30):
        t = 0.1 * k
        n.on_message("obstacle", ObstacleDetection(stamp=t, seq=k + 1, frame_seq=k + 1, frame_stamp=t), t)
        n.on_message("odometry", odo(t, 0.0, 0.0), t)
    assert n.state == "follow" and not n.active.avoiding


def test_stops_when_an_obstacle_is_too_close():
    cfg = PlannerConfig(start=(0.0, 0.0, 0.0), goal=(3.0, 0.0), stop_distance_m=0.15)
    n = PlannerNode(cfg)
    assert not cmd_of(n.on_message("odometry", odo(0.0, 0.5, 0.0), 0.0)).stop
    n.on_message("obstacle", sighting(0.02, 0.10, width=0.2, seq=2), 0.02)
    c = cmd_of(n.on_message("odometry", odo(0.04, 0.5, 0.0), 0.04))
    assert n.state == "too_close" and c.stop and c.vx_mps == 0.0 and c.vy_mps == 0.0


def test_turns_on_the_spot_before_walking_when_facing_away():
    cfg = PlannerConfig(start=(0.0, 0.0, math.pi), goal=(3.0, 0.0))
    n = PlannerNode(cfg)
    c = None
    for k in range(50):
        c = cmd_of(n.on_message("odometry", odo(0.02 * k, 0.0, 0.0, math.pi), 0.02 * k))
        assert math.hypot(c.vx_mps, c.vy_mps) < 1e-3       # no translation while 180 deg off
    assert abs(c.yaw_rate_radps) == pytest.approx(cfg.yaw_rate_max_radps)
    r = simulate(cfg, [], duration_s=120.0)
    assert r.goal_reached and r.path_error_mm_max < 1.0


@pytest.mark.parametrize("boxes, goal", [
    ([Box((1.2, 0.12), (0.25, 0.25)), Box((2.6, -0.15), (0.28, 0.28), 0.4)], (3.8, 0.0)),
    ([Box((1.0, 0.05), (0.2, 0.2)), Box((1.9, 0.55), (0.3, 0.2), 0.3), Box((2.3, -0.35), (0.25, 0.35)),
      Box((3.1, 0.25), (0.22, 0.22), 0.7), Box((3.6, 1.0), (0.2, 0.2))], (4.2, 0.3)),
])
def test_clears_several_obstacles_found_one_after_the_other(boxes, goal):
    cfg = PlannerConfig(start=(0.0, 0.0, 0.0), goal=goal, speed_mps=0.06)
    r = simulate(cfg, boxes, duration_s=260.0)
    assert r.goal_reached and r.collisions == 0 and r.min_clearance_m > 0.03


def test_random_courses_are_crossed_without_touching_a_box():
    """Courses it has never seen: 1-4 boxes of 0.15-0.4 m, anywhere near a 3-4 m path."""
    rng = np.random.default_rng(17)
    failures = []
    for case in range(12):
        goal = (float(rng.uniform(3.0, 4.0)), float(rng.uniform(-0.5, 0.5)))
        boxes = []
        for _ in range(int(rng.integers(1, 5))):
            s = rng.uniform(0.9, goal[0] - 0.7)
            c = (float(s), float(goal[1] * s / goal[0] + rng.uniform(-0.45, 0.45)))
            if any(math.dist(c, b.center) < 0.55 for b in boxes):
                continue
            boxes.append(Box(c, (float(rng.uniform(0.15, 0.4)), float(rng.uniform(0.15, 0.4))), float(rng.uniform(0, 1.5))))
        cfg = PlannerConfig(start=(0.0, 0.0, 0.0), goal=goal, speed_mps=0.06)
        r = simulate(cfg, boxes, duration_s=300.0)
        if not (r.goal_reached and r.collisions == 0):
            failures.append((case, goal, boxes, r.state, r.collisions))
    assert not failures, failures


def test_follows_waypoints_stopping_to_turn_at_each_corner():
    cfg = PlannerConfig(start=(0.0, 0.0, 0.0), goal=(1.5, 1.0), waypoints=((1.0, 0.0),), speed_mps=0.06)
    r = simulate(cfg, [], duration_s=120.0, keep_trajectory=True)
    assert r.goal_reached and r.path_error_mm_max < 3.0
    corner = r.trajectory[np.argmin(np.hypot(r.trajectory[:, 1] - 1.0, r.trajectory[:, 2]))]
    assert math.hypot(corner[1] - 1.0, corner[2]) < 0.01


def test_odometry_scale_corrects_a_longer_true_stride():
    """The real stride is 4.5 % longer than the gait's dead reckoning says: with the stride
    calibration the planner still walks the path it publishes (the detour's sideways legs would
    otherwise be 4.5 % too wide)."""
    boxes = [Box((1.3, 0.0), (0.25, 0.25))]
    base = PlannerConfig(start=(0.0, 0.0, 0.0), goal=(3.0, 0.0), speed_mps=0.06)
    raw = simulate(base, boxes, duration_s=150.0, stride_scale=1.045)
    cal = simulate(dataclasses.replace(base, odometry_scale=1.045), boxes, duration_s=150.0, stride_scale=1.045)
    assert cal.path_error_mm_max_3s < 5.0 < raw.path_error_mm_max_3s


def test_publishes_a_command_for_every_odometry_and_on_ticks_when_odometry_is_stale():
    n = PlannerNode(PlannerConfig())
    for k in range(5):
        assert len([1 for t, _m in n.on_message("odometry", odo(0.02 * k, 0.0, 0.0), 0.02 * k) if t == "planner_cmd"]) == 1
    assert n.on_tick(0.1) == []                     # odometry fresh: the odometry drives the commands
    stale = n.on_tick(1.0)
    assert [t for t, _m in stale] == ["planner_cmd"] and stale[0][1].stop
    assert PlannerNode(PlannerConfig(), publish_on_stale=False).on_tick(5.0) == []   # lockstep: never from ticks


def test_command_stamp_is_the_odometry_stamp_it_answers():
    n = PlannerNode(PlannerConfig())
    assert cmd_of(n.on_message("odometry", odo(12.34, 0.0, 0.0), 99.0)).stamp == pytest.approx(12.34)


# ------------------------------------------------------------------ odometry and vision only

def test_never_subscribes_to_truth():
    topics = {spec.topic for spec in PlannerNode.inputs.values()}
    assert topics == {"state_odometry", "vision_obstacle"}
    for path in sorted((ROOT / "services" / "planner").glob("*.py")):
        text = path.read_text()
        assert "state_truth" not in text and "Truth" not in text, path.name


def test_truth_on_the_bus_changes_nothing():
    """Driven through a NodeRunner on an in-memory bus: a false truth message is not even received."""
    keys = Keys("r1")
    hub_bus = InMemoryBus()
    node = PlannerNode(PlannerConfig(start=(0.0, 0.0, 0.0), goal=(3.0, 0.0)))
    runner = NodeRunner(node, hub_bus, keys, clock="sim").start()
    other = InMemoryBus(hub_bus.hub)
    other.publish(keys.state_truth, Truth(stamp=0.0, pose=np.array([5.0, 5.0, 0.0, 0.0, 0.0, 2.0])))
    other.publish(keys.state_odometry, odo(0.0, 0.0, 0.0))
    runner.step(0.0)
    cmds = [m for k, m in ((k, p) for k, p in hub_bus.published if k == keys.planner_cmd)]
    assert cmds, "the planner answered the odometry"
    from shared.messages import decode
    c = decode(cmds[-1], PlannerCmd)
    assert c.vx_mps >= 0.0 and abs(c.vy_mps) < 1e-6 and abs(c.yaw_rate_radps) < 1e-6
    assert node.pose.x == 0.0 and node.pose.y == 0.0
    runner.close()


def test_scenario_mission_reads_start_goal_and_waypoints_only(tmp_path):
    from services.planner.config import mission_from_scenario
    f = tmp_path / "s.toml"
    f.write_text('name = "x"\nduration_s = 10.0\nwaypoints = [[1.0, 0.5]]\n[robot]\nstart = [0.1, 0.2, 0.3]\n'
                 '[goal]\nposition = [2.0, 1.0]\ntolerance_m = 0.15\n[[obstacles]]\ncenter = [1.0, 0.0]\nsize = [0.2, 0.2, 0.2]\n')
    cfg = mission_from_scenario(PlannerConfig(), str(f))
    assert cfg.start == (0.1, 0.2, 0.3) and cfg.goal == (2.0, 1.0) and cfg.goal_tolerance_m == 0.15
    assert cfg.waypoints == ((1.0, 0.5),)
    n = PlannerNode(cfg)
    assert n.memory.items == []                   # obstacles come from vision, never from the file


def test_config_rejects_bad_values_naming_the_field():
    from shared.config import ConfigError, from_dict
    with pytest.raises(ConfigError) as e:
        from_dict(PlannerConfig, {"speed_mps": -1.0})
    assert "speed_mps" in str(e.value)
