"""What the planner knows about obstacles: sightings turned into discs in W and remembered.

A sighting (`vision/obstacle`) gives the forward ground distance of an obstacle's nearest base
edge from the camera's ground point, its bearing, its seen width, and its bounding box's
extent on the floor at its lowest row (a box seen corner on has a corner for a base edge, and
spans about its diagonal). `sighting_of(det, camera,
cfg)` places that edge in B (`shared.camera.sighting_in_body`: the camera's mount comes from the
camera file) and `ObstacleTracker.look` turns it into a disc in W: the box's unseen depth is
assumed max(width, `min_depth_m`, the bounding box's extent), the disc's centre half that depth
beyond the edge (away from the camera), its radius half the base's diagonal, placed with the pose the robot had when the
frame was taken. `ObstacleMemory` merges the discs: nearer sightings weigh more in the centre, the radius is
the largest seen, an obstacle
counts once seen `confirm_frames` times, an unconfirmed one is forgotten after
`obstacle_expire_s`, and obstacles left `forget_behind_m` behind on the default path are dropped.
A confirmed obstacle that `forget_unseen_frames` frames in plain view did not show (vision saw
nothing, or something farther: it reports the nearest) is forgotten too (`unseen`).

The tracker answers the planner's questions in path coordinates: the keep-out discs (radius +
robot half width + margin) of the confirmed obstacles, and whether a sighting is too close to
walk on (`too_close`). Pure logic: no bus, no clock.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from services.planner.avoid import KeepOut, path_coords
from services.planner.config import PlannerConfig
from services.planner.dead_reckoning import Pose2
from services.planner.geometry import Polyline
from shared.camera import CameraFile, CameraModel, sighting_in_body
from shared.geometry import rot2
from shared.messages import ObstacleDetection


@dataclass
class ObstacleEstimate:
    """One remembered obstacle: a disc in W, refined by every sighting (nearer ones weigh more)."""

    ident: int
    p_W: np.ndarray                  # centre (x, y) in W, m
    radius_m: float                  # the obstacle's own radius (not inflated)
    n_seen: int = 1
    weight: float = 0.0
    first_seen: float = 0.0
    last_seen: float = 0.0
    side: int = 0                    # side it is planned to be passed on: +1 left, -1 right, 0 none yet
    n_missed: int = 0                # frames in a row that should have shown it and did not


@dataclass
class ObstacleMemory:
    """Sightings merged into a small set of obstacle discs.

    A sighting within `gate_m + gate_per_m * range` of a remembered centre refines it (the centre:
    weighted mean, weight 1 / (range^2 + weight_floor_m2); the radius: the largest seen, since a
    seen width is at most the obstacle's); otherwise it starts a new entry. An entry is
    `confirmed` once seen `confirm` times; an unconfirmed one not seen again within `expire_s`
    is dropped (a false positive of one frame never makes the robot swerve).
    """

    gate_m: float = 0.10
    gate_per_m: float = 0.10
    confirm: int = 2
    expire_s: float = 1.0
    max_items: int = 32
    weight_floor_m2: float = 0.05    # keeps a sighting from right in front from weighing without bound
    items: list[ObstacleEstimate] = field(default_factory=list)
    _next_id: int = 1

    def add(self, p_W, radius_m: float, range_m: float, now: float) -> ObstacleEstimate:
        p_W = np.asarray(p_W, dtype=float)
        w = 1.0 / (range_m * range_m + self.weight_floor_m2)
        gate = self.gate_m + self.gate_per_m * range_m
        best, best_d = None, math.inf
        for it in self.items:
            d = float(np.linalg.norm(it.p_W - p_W))
            if d < gate + 0.5 * abs(it.radius_m - radius_m) and d < best_d:
                best, best_d = it, d
        if best is None:
            best = ObstacleEstimate(self._next_id, p_W.copy(), float(radius_m), 1, w, now, now)
            self._next_id += 1
            self.items.append(best)
            if len(self.items) > self.max_items:
                self.items.sort(key=lambda it: it.last_seen)
                self.items.pop(0)
            return best
        total = best.weight + w
        best.p_W = (best.p_W * best.weight + p_W * w) / total
        # the largest radius seen: a seen width is at most the obstacle's (a box cut by the image's
        # side, or seen face on, looks narrower than it is), never more than its base's diagonal
        best.radius_m = max(best.radius_m, float(radius_m))
        best.weight = total
        best.n_seen += 1
        best.last_seen = now
        best.n_missed = 0
        return best

    def expire(self, now: float) -> None:
        self.items = [it for it in self.items if it.n_seen >= self.confirm or now - it.last_seen <= self.expire_s]

    def confirmed(self) -> list[ObstacleEstimate]:
        return [it for it in self.items if it.n_seen >= self.confirm]

    def forget(self, keep) -> None:
        """Keep only the entries for which `keep(entry)` is true."""
        self.items = [it for it in self.items if keep(it)]


@dataclass(frozen=True)
class Sighting:
    """One detection placed in B: the obstacle's nearest base edge `p_E_B` (x, y; m), its range
    from the camera's ground point (m) and its seen width (m)."""

    p_E_B: np.ndarray
    range_m: float
    width_m: float
    extent_m: float = 0.0        # the bounding box's lateral extent on the floor (bbox_width_m)


def sighting_of(det: ObstacleDetection, camera: CameraFile, cfg: PlannerConfig) -> Sighting | None:
    """A detection -> a Sighting; None without an obstacle or a usable distance.

    Vision's `distance_m` is the forward ground distance X from the camera's ground point to the
    obstacle's nearest base edge and `bearing_rad` its direction (left positive), so the edge
    lies at lateral Y = X tan(bearing); `distance_source = "area"` steers on the area distance."""
    dist = det.distance_m if cfg.distance_source == "ground" else det.distance_area_m
    if not det.obstacle or dist is None or not math.isfinite(dist):
        return None
    p_E_B = sighting_in_body(dist, det.bearing_rad, camera)
    x, y = float(dist), float(p_E_B[1])
    width = float(det.width_m) if det.width_m is not None and det.width_m > 0.0 else cfg.default_width_m
    return Sighting(p_E_B, math.hypot(x, y), width, bbox_width_m(det, camera))


# a bounding box this near (px) the image's left or right side is cut by it
BBOX_SIDE_PX = 1.0


def bbox_width_m(det: ObstacleDetection, camera: CameraFile) -> float:
    """The lateral extent on the floor of the detection's bounding box at its lowest row (m).
    Vision's `width_m` is the width of the base edge it found; a box seen corner on shows a
    corner there, a few centimetres, while the whole box spans about its diagonal across the
    image: the obstacle's radius is at least half this. 0 for an empty bbox, and for one cut by
    the image's left or right side: that box measures the image, not the obstacle (a box beside
    another, or its shadow, one blob running out of view, measured 0.83 m for a 0.25 m box)."""
    x, y, w, h = (float(v) for v in det.bbox)
    if w <= 0.0 or h <= 0.0:
        return 0.0
    model = _camera_model(camera)
    if x <= BBOX_SIDE_PX or x + w >= model.width - BBOX_SIDE_PX:
        return 0.0
    v = y + h                                              # the lower edge of the lowest row
    _xl, y_left = model.ground_point_of(x - 0.5, v)
    _xr, y_right = model.ground_point_of(x + w - 0.5, v)
    extent = abs(y_left - y_right)
    return extent if math.isfinite(extent) else 0.0


@functools.lru_cache(maxsize=8)
def _camera_model(camera: CameraFile) -> CameraModel:
    return CameraModel(camera)


class ObstacleTracker:
    """Sightings in, keep-out discs out (see the module docstring)."""

    def __init__(self, cfg: PlannerConfig, camera: CameraFile):
        self.cfg = cfg
        self.camera = camera
        # an unconfirmed sighting lives at least until the next look: with the paper's one look
        # every 3 s, a 1 s expiry dropped every first sighting before the second could confirm it
        self.memory = ObstacleMemory(gate_m=cfg.obstacle_gate_m, gate_per_m=cfg.obstacle_gate_per_m,
                                     confirm=cfg.confirm_frames,
                                     expire_s=max(cfg.obstacle_expire_s, 1.5 * cfg.image_period_s),
                                     max_items=cfg.obstacle_max_items)
        self.last_frame_seq = -1

    def look(self, det: ObstacleDetection, now: float, pose_at: Callable[[float], Pose2]) -> Sighting | None:
        """Take one detection: remember the obstacle it shows, and count a miss against each
        remembered one it should have shown (`unseen`); returns its Sighting, or None for a
        frame already seen, no obstacle, or one beyond `max_range_m`."""
        if det.frame_seq == self.last_frame_seq:
            return None
        self.last_frame_seq = det.frame_seq
        pose = pose_at(det.frame_stamp if det.frame_stamp > 0 else now)
        seen = sighting_of(det, self.camera, self.cfg)
        # vision reports the obstacle nearest the camera: nothing nearer than its edge was seen
        x_seen = math.inf if seen is None else float(seen.p_E_B[0]) - self.camera.mount_x_m
        hit = None
        if seen is not None and seen.range_m <= self.cfg.max_range_m:
            p_E_B = seen.p_E_B
            u = p_E_B - np.array([self.camera.mount_x_m, 0.0])      # from the camera's ground point
            u = u / max(float(np.linalg.norm(u)), 1e-9)
            depth = max(seen.width_m, self.cfg.min_depth_m, seen.extent_m)
            p_O_B = p_E_B + u * (0.5 * depth)
            radius = 0.5 * math.hypot(seen.width_m, depth)
            p_O_W = pose.p + rot2(pose.yaw) @ p_O_B
            hit = self.memory.add(p_O_W, radius, seen.range_m, now)
        self.unseen(x_seen, pose, hit)
        return seen if hit is not None else None

    def in_plain_view(self, it: ObstacleEstimate, pose: Pose2) -> float | None:
        """The forward ground distance (m, from the camera's ground point) of the near edge of
        obstacle `it`'s disc when the camera at `pose` sees all of its base: the disc's near,
        left and right edge points on the floor inside the image, `forget_view_margin` of its
        width (and height) in from the sides (and the bottom), the near edge within
        `forget_unseen_range_m`. None when it does not."""
        cfg = self.cfg
        model = _camera_model(self.camera)
        c = rot2(-pose.yaw) @ (it.p_W - pose.p) - np.array([self.camera.mount_x_m, 0.0])   # centre in G
        dist = float(np.linalg.norm(c))
        x_near = float(c[0]) - it.radius_m
        if dist <= it.radius_m or x_near <= 0.0 or x_near > cfg.forget_unseen_range_m:
            return None
        e = c / dist
        n = np.array([-e[1], e[0]])
        pts = np.array([c - it.radius_m * e, c + it.radius_m * n, c - it.radius_m * n])
        u, v, z = model.project(np.column_stack([pts, np.zeros(3)]))
        mu, mv = cfg.forget_view_margin * model.width, cfg.forget_view_margin * model.height
        inside = (z > 0.0) & (u >= mu) & (u <= model.width - 1 - mu) & (v <= model.height - 1 - mv)
        return x_near if bool(np.all(inside)) else None

    def unseen(self, x_seen: float, pose: Pose2, hit: ObstacleEstimate | None) -> None:
        """Negative evidence from one frame. A confirmed obstacle in plain view of it
        (`in_plain_view`) whose near edge is more than `forget_unseen_tolerance_m` nearer than
        what vision reported (`x_seen`, the nearest obstacle's edge; inf for none) should have
        been the one reported: a miss. `forget_unseen_frames` misses with no sighting between
        them and it is forgotten: a false sighting, or one the odometry has since carried off
        the box, would otherwise block the way for ever. 0 frames: never."""
        cfg = self.cfg
        if cfg.forget_unseen_frames <= 0:
            return
        for it in self.memory.items:
            if it is hit or it.n_seen < self.memory.confirm:
                continue
            x_near = self.in_plain_view(it, pose)
            if x_near is not None and x_near + cfg.forget_unseen_tolerance_m < x_seen:
                it.n_missed += 1
        self.memory.forget(lambda it: it.n_missed < cfg.forget_unseen_frames)

    def too_close(self, seen: Sighting) -> bool:
        """Is the sighting nearer than `stop_distance_m` to the camera's ground point, in the
        robot's corridor (within the keep-out clearance of its centre line)?"""
        x_cam = seen.p_E_B[0] - self.camera.mount_x_m
        return bool(x_cam < self.cfg.stop_distance_m and abs(seen.p_E_B[1]) < self.cfg.clearance_m)

    def expire(self, now: float) -> None:
        self.memory.expire(now)

    def forget_passed(self, base: Polyline, s_robot: float) -> None:
        """Drop the obstacles left `forget_behind_m` behind the robot's station on the default path."""
        def keep(it) -> bool:
            s, _l = path_coords(base, it.p_W)
            return s + it.radius_m + self.cfg.clearance_m > s_robot - self.cfg.forget_behind_m
        self.memory.forget(keep)

    def confirmed(self) -> list[ObstacleEstimate]:
        return self.memory.confirmed()

    def keep_out_m(self, it: ObstacleEstimate) -> float:
        """The keep-out radius of obstacle `it` for the body centre: its radius plus
        `clearance_m`, less what leaves `goal_free_m` round the goal uncovered (the mission says
        the goal is free; an estimate made from afar is often too large, and a goal inside a
        keep-out disc can never be reached), but never less than its radius plus
        `robot_half_width_m` (no touching)."""
        cfg = self.cfg
        R = it.radius_m + cfg.clearance_m
        to_goal = float(np.linalg.norm(it.p_W - np.asarray(cfg.goal, dtype=float))) - cfg.goal_free_m
        return max(min(R, to_goal), it.radius_m + cfg.robot_half_width_m)

    def discs(self, base: Polyline) -> list[KeepOut]:
        """The keep-out discs of the confirmed obstacles, in the default path's coordinates."""
        out = []
        for it in self.memory.confirmed():
            s, l = path_coords(base, it.p_W)
            out.append(KeepOut(s, l, self.keep_out_m(it), it.ident, it.side, (float(it.p_W[0]), float(it.p_W[1]))))
        return out

    def disc_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres (N, 2) in W and keep-out radii (N,) of the confirmed obstacles."""
        items = self.memory.confirmed()
        centres = np.array([it.p_W for it in items]).reshape(-1, 2)
        radii = np.array([self.keep_out_m(it) for it in items])
        return centres, radii
