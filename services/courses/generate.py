"""Seeded obstacle courses in the scenario format (shared/scenario.py), with a documented
distribution and a feasibility guarantee (services/courses/feasible.py).

Course `i` of seed `S` is drawn from its own generator, `numpy.random.default_rng([S, i])`, so
it is the same whatever the number of courses asked for. One draw (CourseDistribution's fields,
uniform in each [lo, hi] range unless said otherwise):

- start: at (0, 0); the goal at `distance_m` along the bearing `goal_bearing_deg` (in W);
  the start heading is the first leg's bearing (towards the waypoint, else the goal) plus
  `start_heading_offset_deg`: the robot never starts facing more than that away from where it
  has to go first.
- waypoints: with probability `waypoint_probability` one waypoint, at a fraction
  `waypoint_station` of the way to the goal, `waypoint_offset_m` (either side) off the line.
- boxes: a count in `box_count` (integers, both ends included); each box's sides in
  `box_side_m`, its height in `box_height_m`, its yaw in `box_yaw_deg`; its centre on the
  default path at a station in [start_clear_m, length - goal_clear_m], `box_lateral_m` either side
  of it. A box nearer than `box_gap_m` to another (their circumscribed circles) is drawn again
  (at most 50 times, then dropped: the course's index entry has the boxes it got).
  Colour: a grey of level `box_grey`; with probability `box_tint_probability` one channel
  (red, green or blue, equally likely) is raised to `box_tint_level` instead.
- floor: a grey of level `floor_grey` (a wood floor is tinted brown, (1, 0.8, 0.6) times that);
  texture "", "tiles", "wood" with weights `floor_texture_weights`; the light "overhead",
  "lamp", "low_sun" with weights `light_weights`.
- duration_s = `duration_base_s` + `duration_per_m_s` * the default path's length.
- with `vary_world = true` (robustness runs), a `[variation]` table per course, each field
  uniform in its range: `foot_friction`, `link_mass_scale`, `payload_kg`, `supply_voltage_V`,
  `camera_noise_sigma`, `camera_exposure`, and a servo latency of a whole number of control
  periods in `servo_latency_periods` (both ends included; 20 ms each). The camera noise's seed
  is the course's index. Off by default: the courses are then the nominal world.

A draw whose course is not feasible (feasible.check_course with the robot's clearance) is
thrown away and drawn again from the same generator (at most `max_draws` times): every course
written has the passage. The index says how many draws each course took.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from services.courses.feasible import Feasibility, check_course
from shared.config import FieldError
from shared.scenario import Floor, Goal, Obstacle, RobotStart, Scenario, Variation

Range = tuple[float, float]


@dataclass(frozen=True)
class CourseDistribution:
    """What `hexapod courses` draws from (deploy-free: defaults here, `--set FIELD=VALUE` to change)."""

    distance_m: Range = (2.0, 4.5)
    goal_bearing_deg: Range = (-180.0, 180.0)
    start_heading_offset_deg: Range = (-90.0, 90.0)
    waypoint_probability: float = 0.3
    waypoint_station: Range = (0.3, 0.7)
    waypoint_offset_m: Range = (0.2, 0.6)
    box_count: tuple[int, int] = (0, 5)
    box_side_m: Range = (0.15, 0.35)
    box_height_m: Range = (0.15, 0.30)
    box_yaw_deg: Range = (0.0, 90.0)
    box_lateral_m: Range = (-0.6, 0.6)
    box_gap_m: float = 0.05
    start_clear_m: float = 0.8          # no box centre nearer the start than this along the path
    goal_clear_m: float = 0.5           # ... nor nearer the goal
    box_grey: Range = (0.05, 0.2)
    box_tint_probability: float = 0.2
    box_tint_level: Range = (0.3, 0.5)
    floor_grey: Range = (0.65, 0.9)
    floor_texture_weights: tuple[float, float, float] = (0.6, 0.2, 0.2)   # plain, tiles, wood
    light_weights: tuple[float, float, float] = (0.6, 0.2, 0.2)           # overhead, lamp, low_sun
    goal_tolerance_m: float = 0.2
    duration_base_s: float = 60.0
    duration_per_m_s: float = 30.0
    corridor_m: float = 1.0             # the feasibility check's corridor around the default path
    max_draws: int = 200
    vary_world: bool = False            # a [variation] table per course (the ranges below)
    foot_friction: Range = (0.5, 1.0)
    link_mass_scale: Range = (0.8, 1.2)
    payload_kg: Range = (0.0, 0.3)
    supply_voltage_V: Range = (4.8, 6.0)
    camera_noise_sigma: Range = (0.0, 6.0)
    camera_exposure: Range = (0.8, 1.2)
    servo_latency_periods: tuple[int, int] = (0, 2)

    def __post_init__(self):
        ranges = ("distance_m", "goal_bearing_deg", "start_heading_offset_deg", "waypoint_station", "waypoint_offset_m",
                  "box_count", "box_side_m", "box_height_m", "box_yaw_deg", "box_lateral_m", "box_grey",
                  "box_tint_level", "floor_grey", "foot_friction", "link_mass_scale", "payload_kg",
                  "supply_voltage_V", "camera_noise_sigma", "camera_exposure", "servo_latency_periods")
        for name in ranges:
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise FieldError(name, f"must be [lo, hi] with lo <= hi, got {[lo, hi]}")
        checks = [
            ("distance_m", self.distance_m[0] > 0.0), ("box_count", self.box_count[0] >= 0),
            ("box_side_m", self.box_side_m[0] > 0.0), ("box_height_m", self.box_height_m[0] > 0.0),
            ("waypoint_probability", 0.0 <= self.waypoint_probability <= 1.0),
            ("box_tint_probability", 0.0 <= self.box_tint_probability <= 1.0),
            ("box_grey", 0.0 <= self.box_grey[0] and self.box_grey[1] <= 1.0),
            ("box_tint_level", 0.0 <= self.box_tint_level[0] and self.box_tint_level[1] <= 1.0),
            ("floor_grey", 0.0 <= self.floor_grey[0] and self.floor_grey[1] <= 1.0),
            ("floor_texture_weights", min(self.floor_texture_weights) >= 0.0 and sum(self.floor_texture_weights) > 0),
            ("light_weights", min(self.light_weights) >= 0.0 and sum(self.light_weights) > 0),
            ("goal_tolerance_m", self.goal_tolerance_m > 0.0), ("duration_base_s", self.duration_base_s > 0.0),
            ("duration_per_m_s", self.duration_per_m_s >= 0.0), ("corridor_m", self.corridor_m > 0.0),
            ("max_draws", self.max_draws >= 1), ("box_gap_m", self.box_gap_m >= 0.0),
            ("servo_latency_periods", self.servo_latency_periods[0] >= 0),
        ]
        for name, ok in checks:
            if not ok:
                raise FieldError(name, f"invalid value {getattr(self, name)!r}")


TEXTURES = ("", "tiles", "wood")
LIGHTS = ("overhead", "lamp", "low_sun")


class CourseError(RuntimeError):
    """No feasible course in max_draws draws (the distribution leaves no passage)."""


@dataclass(frozen=True)
class Course:
    index: int
    seed: int
    scenario: Scenario
    feasibility: Feasibility
    draws: int                  # draws it took (1 = the first was feasible)
    boxes_dropped: int          # boxes that found no place (box_gap_m) in their 50 tries


def _u(rng, r: Range) -> float:
    return float(rng.uniform(r[0], r[1]))


def _choice(rng, names, weights) -> str:
    w = np.asarray(weights, dtype=float)
    return names[int(rng.choice(len(names), p=w / w.sum()))]


def _point_along(path: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """The point at arc length s on the polyline (clamped to its ends), and the unit tangent there."""
    n_seg = len(path) - 1
    for k in range(n_seg):
        a, b = path[k], path[k + 1]
        seg = float(np.hypot(*(b - a)))
        if s <= seg or k == n_seg - 1:
            t = (b - a) / max(seg, 1e-12)
            return a + t * min(max(s, 0.0), seg), t
        s -= seg
    raise ValueError("a path needs two points")


def _place_box(rng, dist: CourseDistribution, path: np.ndarray, s_range: Range,
               boxes: list[Obstacle]) -> Obstacle | None:
    """One box near the path, box_gap_m clear of the others (50 tries), or None."""
    if s_range[1] < s_range[0]:
        return None
    for _try in range(50):
        p, t = _point_along(path, _u(rng, s_range))
        c = p + _u(rng, dist.box_lateral_m) * np.array([-t[1], t[0]])
        size = (_u(rng, dist.box_side_m), _u(rng, dist.box_side_m), _u(rng, dist.box_height_m))
        r = math.hypot(size[0], size[1]) / 2.0
        if all(math.dist(c, o.center) >= r + math.hypot(*o.size[:2]) / 2.0 + dist.box_gap_m for o in boxes):
            grey = _u(rng, dist.box_grey)
            color = [grey, grey, grey]
            if rng.random() < dist.box_tint_probability:
                color[int(rng.integers(0, 3))] = _u(rng, dist.box_tint_level)
            return Obstacle(center=(round(float(c[0]), 3), round(float(c[1]), 3)),
                            size=(round(size[0], 3), round(size[1], 3), round(size[2], 3)),
                            yaw=round(math.radians(_u(rng, dist.box_yaw_deg)), 3),
                            color=(round(color[0], 3), round(color[1], 3), round(color[2], 3)))
    return None


def draw_once(rng, dist: CourseDistribution, name: str, noise_seed: int = 0) -> tuple[Scenario, int]:
    """One draw of the distribution (not checked); the scenario and the boxes dropped.
    `noise_seed`: the camera noise's seed of a drawn [variation]."""
    d = _u(rng, dist.distance_m)
    bearing = math.radians(_u(rng, dist.goal_bearing_deg))
    goal = np.array([d * math.cos(bearing), d * math.sin(bearing)])
    heading_offset = math.radians(_u(rng, dist.start_heading_offset_deg))
    waypoints: list[tuple[float, float]] = []
    if rng.random() < dist.waypoint_probability:
        along = _u(rng, dist.waypoint_station) * goal
        side = 1.0 if rng.random() < 0.5 else -1.0
        normal = np.array([-math.sin(bearing), math.cos(bearing)])
        w = along + side * _u(rng, dist.waypoint_offset_m) * normal
        waypoints.append((round(float(w[0]), 3), round(float(w[1]), 3)))
    path = np.array([(0.0, 0.0), *waypoints, (float(goal[0]), float(goal[1]))])
    yaw = math.atan2(path[1][1] - path[0][1], path[1][0] - path[0][0]) + heading_offset
    yaw = math.atan2(math.sin(yaw), math.cos(yaw))
    length = float(np.sum(np.hypot(*np.diff(path, axis=0).T)))
    n_boxes = int(rng.integers(dist.box_count[0], dist.box_count[1] + 1))
    boxes: list[Obstacle] = []
    dropped = 0
    s_range = (dist.start_clear_m, length - dist.goal_clear_m)
    for _ in range(n_boxes):
        box = _place_box(rng, dist, path, s_range, boxes)
        if box is None:
            dropped += 1
        else:
            boxes.append(box)
    grey = _u(rng, dist.floor_grey)
    texture = _choice(rng, TEXTURES, dist.floor_texture_weights)
    tint = (1.0, 0.8, 0.6) if texture == "wood" else (1.0, 1.0, 1.0)
    floor = Floor(color=tuple(round(grey * k, 3) for k in tint), texture=texture,
                  light=_choice(rng, LIGHTS, dist.light_weights))
    variation = draw_variation(rng, dist, seed=noise_seed) if dist.vary_world else Variation()
    scenario = Scenario(name=name, duration_s=round(dist.duration_base_s + dist.duration_per_m_s * length, 1),
                        robot=RobotStart(start=(0.0, 0.0, round(yaw, 4))),
                        goal=Goal(position=(round(float(goal[0]), 3), round(float(goal[1]), 3)),
                                  tolerance_m=dist.goal_tolerance_m),
                        floor=floor, obstacles=tuple(boxes), waypoints=tuple(waypoints), variation=variation)
    return scenario, dropped


CONTROL_PERIOD_S = 0.02          # the gait's tick: a servo latency is a whole number of them


def draw_variation(rng, dist: CourseDistribution, seed: int) -> Variation:
    """One [variation] table from the distribution's ranges (the module docstring)."""
    lo, hi = dist.servo_latency_periods
    return Variation(foot_friction=round(_u(rng, dist.foot_friction), 3),
                     link_mass_scale=round(_u(rng, dist.link_mass_scale), 3),
                     payload_kg=round(_u(rng, dist.payload_kg), 3),
                     supply_voltage_V=round(_u(rng, dist.supply_voltage_V), 2),
                     camera_noise_sigma=round(_u(rng, dist.camera_noise_sigma), 2),
                     camera_exposure=round(_u(rng, dist.camera_exposure), 3),
                     servo_latency_s=round(CONTROL_PERIOD_S * int(rng.integers(lo, hi + 1)), 3), seed=seed)


def generate_course(seed: int, index: int, dist: CourseDistribution, clearance_m: float) -> Course:
    """Course `index` of `seed`: drawn until feasible (CourseError after max_draws)."""
    rng = np.random.default_rng([seed, index])
    name = f"course {index} of seed {seed}"
    for draw in range(1, dist.max_draws + 1):
        scenario, dropped = draw_once(rng, dist, name, noise_seed=index)
        f = check_course(scenario, clearance_m, corridor_m=dist.corridor_m)
        if f.feasible:
            return Course(index, seed, scenario, f, draw, dropped)
    raise CourseError(f"course {index} of seed {seed}: no feasible draw in {dist.max_draws} "
                      f"(clearance {clearance_m:.3f} m): the distribution leaves no passage")


def _fmt(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return repr(float(v))


def scenario_toml(course: Course, header: str = "") -> str:
    """The course as a scenario file (loads with shared.scenario.load_scenario)."""
    sc = course.scenario
    lines = [f"# {header}" if header else "# generated by hexapod courses",
             f"# course {course.index} of seed {course.seed}: {len(sc.obstacles)} boxes, "
             f"{sc.path_length_m():.2f} m of default path; a passage for a robot centre kept "
             f"{course.feasibility.clearance_m:.3f} m from every box (route {course.feasibility.route_length_m} m)",
             f"name = {_fmt(sc.name)}", f"duration_s = {_fmt(sc.duration_s)}"]
    if sc.waypoints:
        lines.append(f"waypoints = {_fmt(sc.waypoints)}")
    lines += ["[robot]", f"start = {_fmt(sc.robot.start)}",
              "[goal]", f"position = {_fmt(sc.goal.position)}", f"tolerance_m = {_fmt(sc.goal.tolerance_m)}",
              "[floor]", f"color = {_fmt(sc.floor.color)}", f"texture = {_fmt(sc.floor.texture)}",
              f"light = {_fmt(sc.floor.light)}"]
    for ob in sc.obstacles:
        lines += ["[[obstacles]]", f"center = {_fmt(ob.center)}", f"size = {_fmt(ob.size)}",
                  f"yaw = {_fmt(ob.yaw)}", f"color = {_fmt(ob.color)}"]
    if not sc.variation.nominal:
        v = sc.variation
        lines += ["[variation]"] + [f"{f.name} = {v.seed if f.name == 'seed' else _fmt(getattr(v, f.name))}"
                                    for f in dataclasses.fields(v)]
    return "\n".join(lines) + "\n"


def index_entry(course: Course, file: str) -> dict:
    sc = course.scenario
    gx, gy = sc.goal.position
    return {"file": file, "index": course.index, "name": sc.name, "boxes": len(sc.obstacles),
            "boxes_dropped": course.boxes_dropped, "waypoints": len(sc.waypoints),
            "goal_distance_m": round(math.hypot(gx, gy), 3),
            "goal_bearing_deg": round(math.degrees(math.atan2(gy, gx)), 2),
            "start_yaw_deg": round(math.degrees(sc.start_yaw), 2), "path_length_m": round(sc.path_length_m(), 3),
            "floor_texture": sc.floor.texture, "light": sc.floor.light, "duration_s": sc.duration_s,
            "draws": course.draws, "clearance_m": round(course.feasibility.clearance_m, 4),
            "route_length_m": course.feasibility.route_length_m,
            **({"variation": dataclasses.asdict(sc.variation)} if not sc.variation.nominal else {})}
