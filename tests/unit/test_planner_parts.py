"""The planner's parts, each alone: dead reckoning, the obstacle tracker, the mission state machine
(transition by transition), the path follower and the replanner. The node's behaviour as a
whole (against the kinematic robot) is tests/unit/test_planner.py's."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from services.planner.avoid import clearance_along
from services.planner.config import PlannerConfig
from services.planner.dead_reckoning import DeadReckoning, Pose2
from services.planner.follower import AtGoal, PathFollower
from services.planner.geometry import Polyline
from services.planner.mission import STOPPED, TRANSITIONS, IllegalTransition, Mission, MissionState
from services.planner.replan import Replanner
from services.planner.tracker import ObstacleTracker, sighting_of
from shared.camera import default_camera
from shared.config import ConfigError, from_dict
from shared.messages import ObstacleDetection, Odometry, PlannerCmd

S = MissionState
CAM = dataclasses.replace(default_camera(), mount_x_m=0.11)
STOP = PlannerCmd(stop=True)


def odo(t, x, y, yaw=0.0) -> Odometry:
    return Odometry(stamp=t, pose=np.array([x, y, 0.09, 0.0, 0.0, yaw]), twist=np.zeros(6))


def det(distance, bearing=0.0, width=0.25, seq=1, stamp=0.0) -> ObstacleDetection:
    return ObstacleDetection(stamp=stamp, seq=seq, frame_seq=seq, frame_stamp=stamp, obstacle=True, area_px=1000.0,
                             bearing_rad=bearing, distance_m=distance, width_m=width, n_blobs=1)


# ------------------------------------------------------------------ dead reckoning

def test_first_odometry_pose_is_taken_as_it_is():
    dr = DeadReckoning(PlannerConfig(odometry_scale=1.5, odometry_yaw_scale=1.5))
    p = dr.update(odo(1.0, 0.3, -0.2, 0.4))
    assert (p.stamp, p.x, p.y, p.yaw) == (1.0, 0.3, -0.2, 0.4)


def test_increments_are_scaled_by_the_stride_and_turn_calibration():
    dr = DeadReckoning(PlannerConfig(odometry_scale=1.1, odometry_yaw_scale=0.5))
    dr.update(odo(0.0, 0.0, 0.0, 0.0))
    p = dr.update(odo(0.02, 1.0, 0.0, 0.0))
    assert (p.x, p.y) == pytest.approx((1.1, 0.0))
    p = dr.update(odo(0.04, 1.0, 0.0, 0.2))                 # a turn on the spot: half of it counts
    assert p.yaw == pytest.approx(0.1) and p.x == pytest.approx(1.1)
    p = dr.update(odo(0.06, 1.0 + math.cos(0.2), math.sin(0.2), 0.2))   # 1 m along the odometry's heading
    # ... walked along the corrected heading (0.1 rad), 1.1 m long
    assert (p.x, p.y) == pytest.approx((1.1 + 1.1 * math.cos(0.1), 1.1 * math.sin(0.1)))


def test_start_frame_odometry_is_placed_at_the_mission_start():
    dr = DeadReckoning(PlannerConfig(odometry_frame="start", start=(1.0, 2.0, math.pi / 2)))
    p = dr.update(odo(0.0, 0.5, 0.0, 0.0))                  # 0.5 m ahead of a start facing +y
    assert (p.x, p.y, p.yaw) == pytest.approx((1.0, 2.5, math.pi / 2))


def test_pose_at_interpolates_in_the_history_and_clamps_at_its_ends():
    dr = DeadReckoning(PlannerConfig(pose_history_len=3))
    for k, x in enumerate((0.0, 0.1, 0.2, 0.3)):
        dr.record(Pose2(0.1 * k, x, 0.0, 0.0))
    assert len(dr.history) == 3                              # the oldest went
    assert dr.pose_at(0.25).x == pytest.approx(0.25)
    assert dr.pose_at(5.0).x == 0.3                          # newer than all: the latest
    assert dr.pose_at(0.0).x == 0.1                          # older than all: the oldest kept


# ------------------------------------------------------------------ the obstacle tracker

def test_a_sighting_becomes_a_disc_in_W_placed_with_the_pose_of_its_frame():
    cfg = PlannerConfig(min_depth_m=0.25)
    tr = ObstacleTracker(cfg, CAM)
    poses = {0.5: Pose2(0.5, 1.0, 0.0, math.pi / 2)}        # at the frame's time: at (1, 0) facing +y
    seen = tr.look(det(1.0, width=0.25, stamp=0.5), 0.7, lambda t: poses[t])
    assert seen is not None
    (item,) = tr.memory.items
    # nearest edge 0.11 + 1.0 ahead; the box's centre half its assumed depth beyond it
    np.testing.assert_allclose(item.p_W, [1.0, 0.11 + 1.0 + 0.125], atol=1e-12)
    assert item.radius_m == pytest.approx(0.5 * math.hypot(0.25, 0.25))
    assert tr.confirmed() == []                             # one sighting is not yet an obstacle


def test_the_same_frame_and_far_sightings_are_not_used():
    tr = ObstacleTracker(PlannerConfig(max_range_m=2.0), CAM)
    here = lambda _t: Pose2(0.0, 0.0, 0.0, 0.0)            # noqa: E731
    assert tr.look(det(1.0, seq=4), 0.0, here) is not None
    assert tr.look(det(1.0, seq=4), 0.1, here) is None      # frame 4 again
    assert tr.look(det(2.5, seq=5), 0.2, here) is None      # beyond max_range_m
    assert len(tr.memory.items) == 1 and tr.memory.items[0].n_seen == 1


def test_sighting_uses_the_area_distance_and_a_default_width_when_told():
    cfg = PlannerConfig(distance_source="area", default_width_m=0.3)
    d = dataclasses.replace(det(1.0, width=None), distance_area_m=1.5)
    seen = sighting_of(d, CAM, cfg)
    assert seen.p_E_B[0] == pytest.approx(0.11 + 1.5) and seen.width_m == 0.3


@pytest.mark.parametrize("distance, bearing, expected", [
    (0.10, 0.0, True),                      # near, straight ahead
    (0.10, math.atan2(0.4, 0.10), False),   # near but 0.4 m to the side: outside the corridor
    (0.50, 0.0, False),                     # in the corridor but far enough
])
def test_too_close_means_near_and_in_the_corridor(distance, bearing, expected):
    tr = ObstacleTracker(PlannerConfig(stop_distance_m=0.12), CAM)
    assert tr.too_close(sighting_of(det(distance, bearing), CAM, tr.cfg)) is expected


def test_obstacles_left_behind_are_forgotten_and_discs_are_in_path_coordinates():
    cfg = PlannerConfig(forget_behind_m=0.6, goal=(4.0, 1.0))
    tr = ObstacleTracker(cfg, CAM)
    base = Polyline([(0.0, 0.0), (4.0, 0.0)])
    for it in ((1.0, 0.1), (3.0, -0.2)):
        for k in range(2):
            tr.memory.add(it, 0.15, 1.0, 0.1 * k)
    discs = sorted(tr.discs(base), key=lambda d: d.s)
    np.testing.assert_allclose([(d.s, d.l) for d in discs], [(1.0, 0.1), (3.0, -0.2)], atol=1e-12)
    assert discs[0].R == pytest.approx(0.15 + cfg.clearance_m)
    centres, radii = tr.disc_arrays()
    assert centres.shape == (2, 2) and radii == pytest.approx([0.15 + cfg.clearance_m] * 2)
    tr.forget_passed(base, s_robot=2.5)        # the first is 1.5 m behind, the second ahead
    (left,) = tr.confirmed()
    np.testing.assert_allclose(left.p_W, [3.0, -0.2], atol=1e-12)


def test_a_keep_out_disc_leaves_the_goal_free_but_never_shrinks_to_touching():
    cfg = PlannerConfig(goal=(3.0, 0.0), robot_half_width_m=0.22, margin_m=0.08, goal_free_m=0.05)
    tr = ObstacleTracker(cfg, CAM)
    for centre in ((1.0, 0.0), (2.5, 0.0), (2.8, 0.0)):     # far from the goal, near it, nearer still
        for k in range(2):
            tr.memory.add(centre, 0.15, 1.0, 0.1 * k)
    _centres, radii = tr.disc_arrays()
    # 0.45 as it is; 0.5 - 0.05 = 0.45 from the goal would cover it by nothing: 0.45 still;
    # 0.2 - 0.05 = 0.15 would leave the robot touching: its radius + half width, 0.37
    assert radii == pytest.approx([0.45, 0.45, 0.37])
    tr.memory.items[1].p_W = np.array([2.6, 0.0])          # 0.4 from the goal: cut to 0.35 ...
    tr.memory.items[1].radius_m = 0.12                      # ... which is more than 0.12 + 0.22
    assert tr.disc_arrays()[1][1] == pytest.approx(0.35)
    assert [d.R for d in tr.discs(Polyline([(0.0, 0.0), (3.0, 0.0)]))] == pytest.approx(list(tr.disc_arrays()[1]))


def _no_obstacle(seq: int, stamp: float) -> ObstacleDetection:
    return ObstacleDetection(stamp=stamp, seq=seq, frame_seq=seq, frame_stamp=stamp, obstacle=False)


def _remembered(tr: ObstacleTracker, *centres) -> None:
    for c in centres:
        for k in range(2):                                   # seen twice: confirmed
            tr.memory.add(c, 0.15, 1.0, 0.1 * k)


def test_an_obstacle_in_plain_view_that_vision_does_not_report_is_forgotten():
    cfg = PlannerConfig(forget_unseen_frames=3, forget_unseen_range_m=1.6, forget_unseen_tolerance_m=0.15)
    tr = ObstacleTracker(cfg, CAM)
    here = lambda _t: Pose2(0.0, 0.0, 0.0, 0.0)            # noqa: E731  facing +x
    # ahead (in view), behind the robot, and ahead but beyond forget_unseen_range_m
    _remembered(tr, (1.2, 0.0), (-1.0, 0.0), (2.6, 0.0))
    for seq in (1, 2):
        tr.look(_no_obstacle(seq, 0.1 * seq), 0.1 * seq, here)
    assert [it.n_missed for it in tr.confirmed()] == [2, 0, 0]
    tr.look(_no_obstacle(3, 0.3), 0.3, here)                  # the third miss in a row
    assert sorted(tuple(it.p_W) for it in tr.confirmed()) == [(-1.0, 0.0), (2.6, 0.0)]


def test_an_obstacle_behind_the_one_reported_or_seen_again_is_kept():
    cfg = PlannerConfig(forget_unseen_frames=2)
    tr = ObstacleTracker(cfg, CAM)
    here = lambda _t: Pose2(0.0, 0.0, 0.0, 0.0)            # noqa: E731
    _remembered(tr, (1.3, 0.0))                              # its near edge 1.3 - 0.15 - 0.11 = 1.04 ahead of the camera
    for seq in range(1, 6):                                  # vision reports one nearer: it may hide this one
        tr.look(det(0.5, seq=seq, stamp=0.1 * seq), 0.1 * seq, here)
    far = [it for it in tr.confirmed() if it.p_W[0] > 1.0]
    assert len(far) == 1 and far[0].n_missed == 0
    tr.look(_no_obstacle(6, 0.6), 0.6, here)                 # one miss, then it is seen again
    assert far[0].n_missed == 1
    tr.look(det(1.04, seq=7, stamp=0.7), 0.7, here)
    assert far[0].n_missed == 0 and far[0] in tr.confirmed()
    tr.look(_no_obstacle(8, 0.8), 0.8, here)                 # so two more misses are needed
    assert far[0] in tr.confirmed()


def test_an_obstacle_at_the_image_side_is_not_in_plain_view():
    tr = ObstacleTracker(PlannerConfig(), CAM)
    _remembered(tr, (1.0, 0.0), (1.0, 0.55), (0.3, 0.0))   # ahead; half out of the left side; under the bottom row
    here = Pose2(0.0, 0.0, 0.0, 0.0)
    ahead, side, under = tr.confirmed()
    assert tr.in_plain_view(ahead, here) == pytest.approx(1.0 - 0.11 - 0.15)
    assert tr.in_plain_view(side, here) is None
    assert tr.in_plain_view(under, here) is None
    turned = Pose2(0.0, 0.0, 0.0, math.atan2(0.55, 1.0))     # facing it, it is in view
    assert tr.in_plain_view(side, turned) is not None


def test_the_grid_search_ends_near_a_goal_that_a_disc_covers_only_when_told_it_may():
    from services.planner.grid import plan_grid, segment_clear

    centres, radii = np.array([[1.0, 0.0], [2.1, 0.05]]), np.array([0.3, 0.13])   # the second covers the goal
    straight = np.array([[0.0, 0.0], [2.0, 0.0]])
    assert plan_grid((0.0, 0.0), (2.0, 0.0), centres, radii, straight) is None
    path = plan_grid((0.0, 0.0), (2.0, 0.0), centres, radii, straight, goal_within_m=0.15)
    assert path is not None
    end = path[-1]
    assert 0.0 < np.linalg.norm(end - (2.0, 0.0)) <= 0.15
    assert np.all(np.linalg.norm(centres - end, axis=1) >= radii)
    assert all(segment_clear(a, b, centres, radii) for a, b in zip(path[:-1], path[1:]))
    # nothing free that near the goal: no path
    assert plan_grid((0.0, 0.0), (2.0, 0.0), centres, np.array([0.3, 0.4]), straight, goal_within_m=0.15) is None


def test_clearance_round_a_corner_is_measured_in_W_where_the_centre_is_known():
    """Inside a waypoint's corner an offset larger than the corner folds the path over: a disc
    that (s, l) say is 0.1 m clear is crossed in W."""
    from services.planner.avoid import KeepOut, OffsetProfile, path_coords

    base = Polyline([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)])         # a left turn of 90 deg
    zero = OffsetProfile(base, 0.01)
    inner = zero.copy_with(np.full(len(zero.s), 0.5))               # 0.5 m to the left all along
    c = np.array([0.6, 0.3])
    s, l = path_coords(base, c)
    assert clearance_along(inner, 0.0, [KeepOut(s, l, 0.1)]) == pytest.approx(0.1, abs=1e-3)
    assert clearance_along(inner, 0.0, [KeepOut(s, l, 0.1, p_W=(0.6, 0.3))]) < -0.05
    pts = inner.points(0.0, step_m=0.01)
    assert np.min(np.linalg.norm(pts - c, axis=1)) < 0.1            # the path does cross it


# ------------------------------------------------------------------ the mission state machine

def test_states_are_the_strings_planner_path_carries():
    assert [s.value for s in S] == ["follow", "avoid", "too_close", "backing", "blocked", "goal"]
    assert set(TRANSITIONS) == set(S)


def _mission_in(state: MissionState) -> Mission:
    m = Mission()
    m.state = state
    return m


@pytest.mark.parametrize("old, new", list(itertools.product(S, S)), ids=lambda s: s.value)
def test_each_transition_is_taken_or_refused_as_the_table_says(old, new):
    m = _mission_in(old)
    m.changed = False
    if new in TRANSITIONS[old]:
        m.to(new, 3.0)
        assert m.state == new and m.changed and m.events == [(3.0, new.value)]
    else:
        with pytest.raises(IllegalTransition):
            m.to(new, 3.0)
        assert m.state == old and not m.changed and m.events == []


def test_the_table_says_what_the_robot_can_and_cannot_do():
    assert TRANSITIONS[S.GOAL] == frozenset()                               # the end
    for stopped_or_backing in (S.TOO_CLOSE, S.BACKING, S.BLOCKED):
        assert S.GOAL not in TRANSITIONS[stopped_or_backing]                # never reaches the goal standing
    assert S.TOO_CLOSE not in TRANSITIONS[S.TOO_CLOSE] | TRANSITIONS[S.BACKING]
    for walking in (S.FOLLOW, S.AVOID):
        assert TRANSITIONS[walking] == frozenset(S)                         # walking, anything can happen
    assert STOPPED == {S.TOO_CLOSE, S.BLOCKED, S.GOAL}


def test_events_name_the_reason_when_given():
    m = Mission()
    m.to(S.AVOID, 1.0, "search")
    m.to(S.FOLLOW, 2.0, "rejoined")
    assert m.events == [(1.0, "search"), (2.0, "rejoined")]


def test_holds_backing_and_planning_bookkeeping():
    m = Mission()
    m.too_close(1.0, hold_s=0.5)
    assert m.state == S.TOO_CLOSE and m.hold_until == 1.5
    m.back_up(2.0, target_s=0.7, step_m=0.3)
    m.back_up(3.0, target_s=0.6, step_m=0.1)
    assert m.state == S.BACKING and m.back_target == 0.6 and m.backed_up_m == pytest.approx(0.4)
    m.planned({3, 4})
    assert m.planned_ids == {3, 4} and m.back_target is None and m.backed_up_m == 0.0
    m.blocked(4.0, hold_s=1.0)
    assert m.state == S.BLOCKED and m.hold_until == 5.0


def test_replan_due_by_state():
    def never():
        raise AssertionError("the station is asked for while backing up only")

    assert _mission_in(S.GOAL).replan_due(9.0, never, 1e-3) == "none"
    for st in (S.FOLLOW, S.AVOID):
        assert _mission_in(st).replan_due(0.0, never, 1e-3) == "check"
    for st in (S.TOO_CLOSE, S.BLOCKED):
        m = _mission_in(st)
        m.hold_until = 2.0
        assert m.replan_due(1.9, never, 1e-3) == "none" and m.replan_due(2.0, never, 1e-3) == "force"
    m = _mission_in(S.BACKING)
    m.back_target = 1.0
    assert m.replan_due(0.0, lambda: 1.2, 1e-3) == "none"
    assert m.replan_due(0.0, lambda: 1.0005, 1e-3) == "force"
    m.back_target = None
    assert m.replan_due(0.0, lambda: 5.0, 1e-3) == "force"


# ------------------------------------------------------------------ the path follower

def _follower(**cfg) -> PathFollower:
    c = PlannerConfig(start=(0.0, 0.0, 0.0), goal=(3.0, 0.0), **cfg)
    return PathFollower(c, Polyline([(0.0, 0.0), (3.0, 0.0)]))


def test_walks_along_the_path_within_the_slew_limit():
    f = _follower(cmd_accel_mps2=0.25)
    last, stamp = STOP, None
    for k in range(50):
        t = 0.02 * k
        vx, vy, wz = f.control(Pose2(t, 0.0, 0.0, 0.0), t, backing=False, last_cmd=last, last_cmd_stamp=stamp)
        lvx = 0.0 if last.stop else last.vx_mps
        assert vx - lvx <= 0.25 * 0.02 + 1e-12                 # at most accel * one tick faster
        last, stamp = PlannerCmd(stamp=t, vx_mps=vx, vy_mps=vy, yaw_rate_radps=wz), t
    assert vx == pytest.approx(f.cfg.speed_mps) and abs(vy) < 1e-9 and abs(wz) < 1e-9


def test_corrects_a_cross_track_error_sideways():
    f = _follower(cmd_accel_mps2=100.0, k_cross_track_per_s=1.2, cross_track_max_mps=0.03)
    _vx, vy, _wz = f.control(Pose2(0.0, 0.5, 0.01, 0.0), 0.0, backing=False, last_cmd=STOP, last_cmd_stamp=None)
    assert vy == pytest.approx(-1.2 * 0.01)                     # back towards the path (right)
    _vx, vy, _wz = f.control(Pose2(0.02, 0.5, -0.2, 0.0), 0.02, backing=False, last_cmd=STOP, last_cmd_stamp=0.0)
    assert vy == pytest.approx(0.03)                            # clipped at cross_track_max_mps


def test_turns_on_the_spot_when_facing_away_and_backs_up_when_told():
    f = _follower()
    vx, vy, wz = f.control(Pose2(0.0, 0.2, 0.0, math.pi), 0.0, backing=False, last_cmd=STOP, last_cmd_stamp=None)
    assert math.hypot(vx, vy) < 1e-9 and wz != 0.0
    f = _follower(cmd_accel_mps2=100.0, yaw_smooth_s=0.0)
    vx, _vy, _wz = f.control(Pose2(0.0, 1.0, 0.0, 0.0), 0.0, backing=True, last_cmd=STOP, last_cmd_stamp=None)
    assert vx == pytest.approx(-f.cfg.back_up_speed_mps)


def test_reports_the_goal_at_the_end_of_the_path():
    f = _follower()
    f.control(Pose2(0.0, 2.8, 0.0, 0.0), 0.0, backing=False, last_cmd=STOP, last_cmd_stamp=None)
    assert isinstance(f.control(Pose2(0.02, 3.0, 0.0, 0.0), 0.02, backing=False, last_cmd=STOP,
                                last_cmd_stamp=0.0), AtGoal)
    # backing up, it never stops "at the goal"
    assert not isinstance(f.control(Pose2(0.04, 3.0, 0.0, 0.0), 0.04, backing=True, last_cmd=STOP,
                                    last_cmd_stamp=0.02), AtGoal)


def test_yaw_rate_is_averaged_over_yaw_smooth_s_from_rest():
    f = _follower(yaw_smooth_s=0.1, odometry_period_s=0.02)      # a 5-command window
    assert [f._smooth_yaw_rate(1.0) for _ in range(6)] == pytest.approx([0.2, 0.4, 0.6, 0.8, 1.0, 1.0])
    f.halt()
    assert f._smooth_yaw_rate(1.0) == pytest.approx(0.2)          # from zeros again after a stop


def test_a_new_offset_path_is_joined_where_the_robot_is():
    f = _follower()
    pose = Pose2(0.0, 1.0, 0.0, 0.0)
    f.control(pose, 0.0, backing=False, last_cmd=STOP, last_cmd_stamp=None)
    prof = f.zero_profile()
    d = np.where((prof.s > 1.5) & (prof.s < 2.5), 0.3, 0.0)
    f.path_changed = False
    f.set_active(f.make_offset(prof.copy_with(d), "offset"), pose)
    assert f.path_changed and f.active.kind == "offset" and f.active.avoiding
    assert f.robot_station(pose) == pytest.approx(1.0, abs=0.02)
    shown = f.current_path(np.array([[0.0, 0.0], [3.0, 0.0]]))
    assert shown[0, 0] <= 1.0 - f.cfg.back_up_m and shown[:, 1].max() == pytest.approx(0.3)


def test_new_config_fields_are_checked_naming_the_field():
    for name, value in (("odometry_period_s", 0.0), ("pose_history_len", 1), ("path_step_m", 0.0),
                        ("blocked_hold_s", -1.0)):
        with pytest.raises(ConfigError) as e:
            from_dict(PlannerConfig, {name: value}, "planner.toml")
        assert e.value.field == name


# ------------------------------------------------------------------ the replanner

def _replanner(**cfg):
    c = PlannerConfig(start=(0.0, 0.0, 0.0), goal=(3.0, 0.0), **cfg)
    base = Polyline([(0.0, 0.0), (3.0, 0.0)])
    mission, follower, tracker = Mission(), PathFollower(c, base), ObstacleTracker(c, CAM)
    return Replanner(c, mission, follower, tracker, np.array([[0.0, 0.0], [3.0, 0.0]])), mission, follower, tracker


def test_an_obstacle_on_the_path_makes_a_detour_that_clears_it():
    rp, mission, follower, tracker = _replanner()
    for k in range(2):
        tracker.memory.add((1.3, 0.0), 0.18, 1.2, 0.1 * k)
    pose = Pose2(0.2, 0.0, 0.0, 0.0)
    rp.step(pose, 0.2, STOP)
    assert mission.state == S.AVOID and mission.events == [(0.2, "avoid")] and mission.n_replans == 1
    assert follower.active.kind == "offset"
    assert clearance_along(follower.active.profile, 0.0, tracker.discs(follower.base)) >= 0.0
    # nothing new, the path clears: no second plan
    rp.step(pose, 0.3, STOP)
    assert mission.n_replans == 1


def test_the_detour_behind_the_robot_is_left_for_the_default_path():
    rp, mission, follower, _tracker = _replanner()
    prof = follower.zero_profile()
    follower.set_active(follower.make_offset(prof.copy_with(np.where(prof.s < 1.0, 0.2, 0.0)), "offset"), None)
    mission.to(S.AVOID, 0.0)
    rp.step(Pose2(1.0, 1.5, 0.0, 0.0), 1.0, STOP)
    follower.control(Pose2(1.0, 1.5, 0.0, 0.0), 1.0, backing=False, last_cmd=STOP, last_cmd_stamp=None)
    rp.step(Pose2(1.02, 1.5, 0.0, 0.0), 1.02, STOP)
    assert mission.state == S.FOLLOW and mission.events[-1] == (1.02, "rejoined")
    assert follower.active.kind == "default"


def test_a_goal_walled_in_makes_it_back_up_then_stand_blocked():
    rp, mission, follower, tracker = _replanner(back_up_m=0.3)
    for a in np.linspace(0.0, 2.0 * math.pi, 24, endpoint=False):    # a ring of boxes round the goal
        for k in range(2):
            tracker.memory.add((3.0 + 0.8 * math.cos(a), 0.8 * math.sin(a)), 0.2, 1.0, 0.1 * k)
    assert len(tracker.confirmed()) == 24
    pose = Pose2(0.0, 1.0, 0.0, 0.0)
    follower.control(pose, 0.0, backing=False, last_cmd=STOP, last_cmd_stamp=None)
    rp.step(pose, 0.0, STOP)
    assert mission.state == S.BACKING and mission.back_target == pytest.approx(0.7, abs=0.02)
    assert mission.backed_up_m == pytest.approx(0.3)
    mission.back_target = 2.0                                 # backed up "far enough": plan again
    rp.step(pose, 1.0, STOP)
    assert mission.state == S.BLOCKED and mission.hold_until == pytest.approx(1.0 + rp.cfg.blocked_hold_s)
    assert [e for _t, e in mission.events] == ["backing", "blocked"]

