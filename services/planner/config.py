"""The planner's settings (deploy/planner.toml) and its mission from a scenario file.

SI units; other units are in the names. Every number the planner's modules act on is a field
here: `hexapod planner --set FIELD=VALUE` (or the config file) changes it, and a bad value is a
one-line error naming the field. The camera is not described here: its mount (where a sighting
is measured from) comes from the camera file (`camera_file`, deploy/camera.toml by default).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from services.planner.avoid import DetourParams
from shared.config import FieldError
from shared.messages import GAITS


@dataclass(frozen=True)
class PlannerConfig:
    """Planner settings (deploy/planner.toml). SI units; other units are in the names."""

    robot_id: str = "hexapod"
    camera_file: str = ""                 # the camera file (its mount_x_m); "" = deploy/camera.toml
    # -- the mission (a scenario file may set these four: its start, goal and waypoints only)
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)      # x, y (m), yaw (rad) in W
    goal: tuple[float, float] = (3.0, 0.0)
    goal_tolerance_m: float = 0.2
    waypoints: tuple[tuple[float, float], ...] = ()
    odometry_frame: Literal["world", "start"] = "world"      # "start": odometry begins at (0, 0, 0)
    # Dead-reckoning calibration (measure with `python -m services.sim.calibrate`). The gait
    # integrates its commanded (kinematic) stride and turn; the foot spheres roll as the tibias
    # turn and lifting feet drag a little, so the real stride is longer and a turn a little
    # shorter. The planner re-integrates the odometry's increments: each displacement scaled by
    # `odometry_scale` and turned into its corrected heading, each turn scaled by
    # `odometry_yaw_scale`. 1.0 and 1.0: the odometry as it comes.
    odometry_scale: float = 1.0
    odometry_yaw_scale: float = 1.0
    odometry_period_s: float = 0.02       # the gait's tick: an odometry message (and so a command) every 20 ms
    pose_history_len: int = 200           # odometry poses kept to place a sighting at its frame's time (4 s)
    # -- motion
    speed_mps: float = 0.08               # cruise speed along the path
    min_speed_mps: float = 0.004          # creep speed near the end (so the goal is reached)
    path_accel_mps2: float = 0.04         # deceleration planned before the goal and corners
    lateral_accel_mps2: float = 0.03      # speed limit on bends: v^2 * curvature <= this
    corner_rad: float = 0.2               # a vertex that turns the path more than this is a corner: stop there
    sidestep_max_mps: float = 0.08        # |vy| limit
    yaw_rate_max_radps: float = 0.25      # slow turns slip less: the heading is dead-reckoned too
    cmd_accel_mps2: float = 0.25          # slew limit of vx, vy
    cmd_yaw_accel_radps2: float = 1.0     # slew limit of the yaw rate
    slew_dt_max_s: float = 0.1            # a longer gap between two commands slews as if it were this long
    k_cross_track_per_s: float = 1.2      # sideways correction per metre of cross-track error
    cross_track_max_mps: float = 0.03
    k_heading_per_s: float = 1.5
    turn_in_place_rad: float = 0.15       # heading error above which the robot turns on the spot
    # Which way the camera looks: "tangent" along the path followed (a little ahead), "path"
    # along the default path (side-steps round obstacles), "blend" `heading_blend` of the way
    # from the default path's direction to the tangent (half the turning, the direction of
    # motion still well inside the camera's field of view).
    heading_mode: Literal["tangent", "path", "blend"] = "tangent"
    heading_blend: float = 0.5
    heading_lead_m: float = 0.08          # the heading target is the tangent this far ahead
    heading_base_ahead_m: float = 0.005   # the default path's direction is taken this far past the robot's station
    heading_rate_step_m: float = 0.02     # the path's turn rate: heading differences this far either side
    heading_corner_rad: float = 0.2       # ... none (no feed-forward) where the heading turns more than this
    heading_deadband_rad: float = 0.0     # no turning for heading errors within this (side-steps instead)
    yaw_smooth_s: float = 0.5             # the yaw-rate command is averaged over this (see PathFollower)
    lookahead_s: float = 0.25             # tangent taken this far ahead (the gait's lag)
    goal_stop_m: float = 0.01
    gait: str = "tripod"
    step_height_m: float = 0.03
    body_height_m: float = 0.09
    # -- following a path: where the robot is on it
    path_step_m: float = 0.02             # vertex spacing of the path followed
    track_back_m: float = 0.10            # each step the robot is looked for on the path this far back ...
    track_ahead_m: float = 0.30           # ... to this far ahead of where it was (progress: no jumps across)
    switch_window_m: float = 0.15         # on a new offset path, within this of the old station
    switch_free_ahead_m: float = 0.3      # on a new searched path, within this of its start
    station_back_m: float = 0.3           # the robot's station on the default path (off it: a searched
    station_ahead_m: float = 0.6          #   path) is looked for this far back / ahead of the last one
    # -- vision and avoidance
    image_period_s: float = 0.1           # the look of Fig. 17 (the paper: every 3 s)
    answer_sightings: bool = True         # real time: a command right after each look (not in lockstep)
    distance_source: Literal["ground", "area"] = "ground"   # which vision distance steers
    max_range_m: float = 2.2              # sightings farther than this are not used
    default_width_m: float = 0.25         # width assumed when vision gives none
    min_depth_m: float = 0.25             # the box's unseen depth is assumed max(width, this)
    robot_half_width_m: float = 0.22      # body centre to the outermost foot, plus the swing
    margin_m: float = 0.08                # clearance kept beyond that
    goal_aim_within_m: float = 0.12       # the goal itself inside a keep-out disc: a searched path ends at the
                                          #   free point nearest it within this (at most goal_tolerance_m)
    goal_free_m: float = 0.05             # a keep-out disc that would cover the goal leaves this much round it
                                          #   uncovered (down to the obstacle's radius + robot_half_width_m)
    stop_distance_m: float = 0.12         # nearer than this (camera ground point), in the corridor: stop
    confirm_frames: int = 2               # sightings before an obstacle counts
    obstacle_gate_m: float = 0.10         # a sighting within gate_m + gate_per_m * range of a remembered
    obstacle_gate_per_m: float = 0.10     #   obstacle refines it; farther, it is a new one
    obstacle_expire_s: float = 1.0        # an unconfirmed obstacle not seen again for this long is dropped
                                          #   (at least 1.5 image_period_s: until the next look)
    obstacle_max_items: int = 32          # obstacles remembered at most (the oldest sighting goes first)
    # A confirmed obstacle whose whole base the camera sees, and which vision does not report
    # (vision reports the nearest obstacle: nothing, or one farther by the tolerance), misses a
    # frame; this many misses with no sighting between them and it is forgotten (0: never).
    forget_unseen_frames: int = 10
    forget_unseen_range_m: float = 1.6    # ... only while its near edge is this near (vision is sure there)
    forget_unseen_tolerance_m: float = 0.15   # ... and nearer by this than what vision reported
    forget_view_margin: float = 0.08      # its base in from the image's sides and bottom by this share
    too_close_hold_s: float = 1.0
    blocked_hold_s: float = 1.0           # no path at all: stand this long, then look for one again
    back_up_m: float = 0.3                # how far to back up along the path when no detour clears
    back_up_speed_mps: float = 0.05
    back_up_min_m: float = 0.02           # less room than this to back up (or less path behind): blocked
    back_up_tolerance_m: float = 0.001    # backed up to within this of the target: plan again
    forget_behind_m: float = 0.6          # obstacles this far behind the robot are forgotten
    stop_lag_s: float = 0.3               # the robot goes on this long at its speed when told to stop
    rejoin_past_m: float = 0.02           # a detour is left behind this far past its end
    rejoin_distance_m: float = 0.005      # a searched path is left once the robot is this near the default
    rejoin_heading_rad: float = 0.1       #   path, headed along it within this, and the default path is clear
    rejoin_window_m: float = 0.05         #   (the robot's station on it looked for within this)
    path_shown_extra_m: float = 0.05      # planner/path shows a detour from back_up_m + this behind the robot
    detour: DetourParams = DetourParams()
    # when no normal detour clears: a sharper, shorter one before the grid search
    detour_emergency: DetourParams = DetourParams(slope_max=1.5, smooth_sigma_m=0.04, lead_m=0.02,
                                                  blend_m=0.1, inflate_steps=(0.0, 0.02))
    # -- loop
    tick_s: float = 0.1                   # stale-odometry tick (commands keep coming at >= 10 Hz)
    odometry_stale_s: float = 0.2
    path_republish_s: float = 1.0

    def __post_init__(self):
        checks = [
            ("speed_mps", self.speed_mps > 0.0), ("path_accel_mps2", self.path_accel_mps2 > 0.0),
            ("lateral_accel_mps2", self.lateral_accel_mps2 > 0.0), ("image_period_s", self.image_period_s >= 0.0),
            ("goal_tolerance_m", self.goal_tolerance_m > 0.0), ("tick_s", 0.0 < self.tick_s <= 0.1),
            ("confirm_frames", self.confirm_frames >= 1), ("turn_in_place_rad", 0.0 < self.turn_in_place_rad < math.pi),
            ("robot_half_width_m", self.robot_half_width_m > 0.0), ("margin_m", self.margin_m >= 0.0),
            ("goal_free_m", self.goal_free_m >= 0.0), ("goal_aim_within_m", self.goal_aim_within_m >= 0.0),
            ("gait", self.gait in GAITS), ("detour.slope_max", self.detour.slope_max > 0.0),
            ("odometry_scale", 0.5 <= self.odometry_scale <= 2.0),
            ("odometry_yaw_scale", 0.5 <= self.odometry_yaw_scale <= 2.0),
            ("odometry_period_s", 0.0 < self.odometry_period_s <= 0.1),
            ("slew_dt_max_s", self.slew_dt_max_s > 0.0),
            ("pose_history_len", self.pose_history_len >= 2),
            ("heading_deadband_rad", 0.0 <= self.heading_deadband_rad < 0.5),
            ("heading_rate_step_m", self.heading_rate_step_m > 0.0),
            ("yaw_smooth_s", 0.0 <= self.yaw_smooth_s <= 2.0),
            ("path_step_m", 0.001 <= self.path_step_m <= 0.5),
            ("obstacle_max_items", self.obstacle_max_items >= 1),
            ("forget_unseen_frames", self.forget_unseen_frames >= 0),
            ("forget_unseen_range_m", self.forget_unseen_range_m > 0.0),
            ("forget_unseen_tolerance_m", self.forget_unseen_tolerance_m >= 0.0),
            ("forget_view_margin", 0.0 <= self.forget_view_margin < 0.5),
            ("blocked_hold_s", self.blocked_hold_s >= 0.0), ("too_close_hold_s", self.too_close_hold_s >= 0.0),
        ]
        for name, ok in checks:
            if not ok:
                value = self
                for part in name.split("."):
                    value = getattr(value, part)
                raise FieldError(name, f"invalid value {value!r}")

    @property
    def clearance_m(self) -> float:
        """Keep-out radius added to an obstacle's own radius (for the body centre)."""
        return self.robot_half_width_m + self.margin_m


def mission_from_scenario(cfg: PlannerConfig, path: str | Path) -> PlannerConfig:
    """The config with the start, goal, tolerance and waypoints of a scenario file (never its
    obstacles: those come from vision). ConfigError for a bad file."""
    from shared.scenario import load_scenario

    sc = load_scenario(path)
    return dataclasses.replace(cfg, start=tuple(sc.robot.start), goal=tuple(sc.goal.position),
                               goal_tolerance_m=sc.goal.tolerance_m,
                               waypoints=tuple(tuple(w) for w in sc.waypoints))
