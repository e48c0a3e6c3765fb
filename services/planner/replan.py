"""Which path to follow next: the decisions that drive the mission's transitions.

Each planner step, `Replanner.step(pose, now, last_cmd)` asks the mission what is due
(`Mission.replan_due`) and, when it is:

1. "check": nothing new (no obstacle the current plan was not made for, and the rest of the
   path clears every keep-out disc) -> only see whether a detour is behind the robot (back on
   the default path: "rejoined");
2. otherwise plan from the robot's station: a detour (`plan_detour`, then its sharper emergency
   variant) when the active path is the default path or an offset of it; failing that, a grid
   search (`plan_grid`) from where the robot will have stopped (it keeps going `stop_lag_s` at
   its speed); failing that, back up along the path (at most `back_up_m` since the last plan
   that cleared), or, with no room left, stand "blocked" for `blocked_hold_s`.

The obstacles come from the tracker, the paths go to the follower. Pure logic: no bus, no clock.
"""

from __future__ import annotations

import numpy as np

from services.planner.avoid import KeepOut, OffsetProfile, clearance_along, plan_detour
from services.planner.config import PlannerConfig
from services.planner.dead_reckoning import Pose2
from services.planner.follower import PathFollower
from services.planner.grid import plan_grid
from services.planner.mission import Mission, MissionState
from services.planner.tracker import ObstacleTracker
from shared.geometry import rot2, wrap_angle
from shared.messages import PlannerCmd


class Replanner:
    """See the module docstring."""

    def __init__(self, cfg: PlannerConfig, mission: Mission, follower: PathFollower, tracker: ObstacleTracker,
                 default_points: np.ndarray):
        self.cfg = cfg
        self.mission = mission
        self.follower = follower
        self.tracker = tracker
        self.default_points = default_points

    def step(self, pose: Pose2, now: float, last_cmd: PlannerCmd) -> None:
        due = self.mission.replan_due(now, lambda: self.follower.robot_station(pose), self.cfg.back_up_tolerance_m)
        if due != "none":
            self._replan(pose, now, last_cmd, force=(due == "force"))

    def _replan(self, pose: Pose2, now: float, last_cmd: PlannerCmd, force: bool) -> None:
        cfg, mission, fol, tracker = self.cfg, self.mission, self.follower, self.tracker
        discs = tracker.discs(fol.base)
        ids = {d.ident for d in discs}
        new = bool(ids - mission.planned_ids)
        if not force and not new and fol.path_clear(discs, pose, tracker.disc_arrays):
            self._maybe_rejoin(pose, now, discs)
            return
        mission.n_replans += 1
        s_robot = fol.robot_station(pose)
        if fol.active.profile is not None:
            plan = plan_detour(fol.active.profile, s_robot, discs, cfg.detour) or \
                plan_detour(fol.active.profile, s_robot, discs, cfg.detour_emergency)
            if plan is not None:
                mission.planned(ids)
                for it in tracker.confirmed():
                    it.side = plan.sides.get(it.ident, it.side)
                kind = "offset" if not plan.profile.is_zero(0.0) else "default"
                fol.set_active(fol.make_offset(plan.profile, kind), pose)
                mission.to(MissionState.AVOID if kind == "offset" else MissionState.FOLLOW, now)
                return
        centres, radii = tracker.disc_arrays()
        # the search starts where the robot will have stopped: it keeps moving the way it goes
        # while it slows down, so the new path begins with that bit of its current motion
        v_B = np.zeros(2) if last_cmd.stop else np.array([last_cmd.vx_mps, last_cmd.vy_mps])
        p_stop = pose.p + rot2(pose.yaw) @ v_B * cfg.stop_lag_s
        free = plan_grid(p_stop, cfg.goal, centres, radii, self.default_points,
                         goal_within_m=min(cfg.goal_aim_within_m, cfg.goal_tolerance_m))
        if free is not None and np.linalg.norm(p_stop - pose.p) > 1e-3:
            free = np.vstack([pose.p, free])
        if free is not None and len(free) >= 2:
            mission.planned(ids)
            fol.set_active(fol.make_free(free), pose)
            mission.to(MissionState.AVOID, now, "search")
            return
        room = cfg.back_up_m - mission.backed_up_m
        if room > cfg.back_up_min_m and fol.s_active > cfg.back_up_min_m:
            step = min(room, s_robot)
            mission.back_up(now, s_robot - step, step)
        else:
            mission.blocked(now, cfg.blocked_hold_s)

    def _maybe_rejoin(self, pose: Pose2, now: float, discs: list[KeepOut]) -> None:
        """Back on the default path once the detour is behind the robot."""
        cfg, fol = self.cfg, self.follower
        act = fol.active
        if act.kind == "default":
            return
        s_robot = fol.robot_station(pose)
        if act.kind == "offset":
            done = act.profile.rejoin_s() < s_robot - cfg.rejoin_past_m
        else:
            _s, dist, _l = fol.base.project(pose.p, s_robot, back=cfg.rejoin_window_m, ahead=cfg.rejoin_window_m)
            zero = OffsetProfile(fol.base, cfg.detour.grid_m)
            aligned = abs(wrap_angle(act.poly.heading_at(fol.s_active) - fol.base.heading_at(s_robot))) \
                < cfg.rejoin_heading_rad
            done = dist < cfg.rejoin_distance_m and aligned and clearance_along(zero, s_robot, discs) >= 0.0
        if done:
            fol.set_active(fol.make_offset(fol.zero_profile(), "default"), pose)
            self.mission.to(MissionState.FOLLOW, now, "rejoined")
