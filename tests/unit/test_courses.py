"""`hexapod courses`: seeded obstacle courses with a passage for the robot (services/courses)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from services.courses.__main__ import write_courses
from services.courses.feasible import check_course, robot_clearance_m
from services.courses.generate import CourseDistribution, generate_course
from shared.config import ConfigError
from shared.scenario import Goal, Obstacle, RobotStart, Scenario, load_scenario
from tests.conftest import ROOT

CLEARANCE = robot_clearance_m()


def test_the_clearance_is_the_robots_footprint_plus_the_planners_margin():
    from services.planner.config import PlannerConfig
    from shared.robot import default_robot

    r, p = default_robot(), PlannerConfig()
    footprint = r.body.coxa_radius_m + r.stance.foot_reach_m + r.body.foot_radius_m
    assert CLEARANCE == pytest.approx(max(footprint, p.robot_half_width_m) + p.margin_m)
    assert CLEARANCE > footprint + p.margin_m - 1e-12


def test_the_same_seed_writes_identical_files_and_another_seed_different_ones(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    write_courses(7, 6, a)
    write_courses(7, 6, b)
    write_courses(8, 6, c)
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir()) == [f"course_{i:04d}.toml" for i in range(6)] + ["index.json"]
    for n in names:
        assert (a / n).read_bytes() == (b / n).read_bytes(), n
    assert any((a / n).read_bytes() != (c / n).read_bytes() for n in names if n.endswith(".toml"))
    # course i is the same whatever the count: course 3 alone equals course 3 of the six
    d = tmp_path / "d"
    write_courses(7, 1, d, first=3)
    assert (d / "course_0003.toml").read_bytes() == (a / "course_0003.toml").read_bytes()


def test_every_course_loads_is_feasible_and_stays_within_the_documented_distribution(tmp_path):
    dist = CourseDistribution()
    index = write_courses(11, 30, tmp_path)
    assert index["seed"] == 11 and len(index["courses"]) == 30 and index["clearance_m"] == pytest.approx(CLEARANCE)
    textures, lights, boxes = set(), set(), []
    for entry in index["courses"]:
        sc = load_scenario(tmp_path / entry["file"])
        f = check_course(sc, CLEARANCE, corridor_m=dist.corridor_m)
        assert f.feasible, (entry, f.why)
        gx, gy = sc.goal.position
        d = math.hypot(gx, gy)
        assert dist.distance_m[0] - 2e-3 <= d <= dist.distance_m[1] + 2e-3
        fx, fy = sc.waypoints[0] if sc.waypoints else (gx, gy)      # the first leg's end
        bearing = math.atan2(fy, fx)
        off = math.degrees(math.atan2(math.sin(sc.start_yaw - bearing), math.cos(sc.start_yaw - bearing)))
        assert dist.start_heading_offset_deg[0] - 0.1 <= off <= dist.start_heading_offset_deg[1] + 0.1
        assert sc.start_xy == (0.0, 0.0)
        assert len(sc.waypoints) <= 1
        n = len(sc.obstacles)
        assert n + entry["boxes_dropped"] <= dist.box_count[1] and n == entry["boxes"]
        assert sc.duration_s == pytest.approx(dist.duration_base_s + dist.duration_per_m_s * sc.path_length_m(), abs=0.1)
        for ob in sc.obstacles:
            assert all(dist.box_side_m[0] - 1e-3 <= s <= dist.box_side_m[1] + 1e-3 for s in ob.size[:2])
            assert dist.box_height_m[0] - 1e-3 <= ob.size[2] <= dist.box_height_m[1] + 1e-3
            assert math.radians(dist.box_yaw_deg[0]) - 1e-3 <= ob.yaw <= math.radians(dist.box_yaw_deg[1]) + 1e-3
            grey = sorted(ob.color)[1]           # two channels keep the grey level, a tint raises one
            assert dist.box_grey[0] - 1e-3 <= grey <= dist.box_grey[1] + 1e-3
            assert max(ob.color) <= max(dist.box_grey[1], dist.box_tint_level[1]) + 1e-3
            # not in the start's or the goal's keep-out
            assert math.dist(ob.center, sc.start_xy) >= CLEARANCE
            assert math.dist(ob.center, sc.goal.position) >= CLEARANCE
        grey = sc.floor.color[0]
        assert dist.floor_grey[0] - 1e-3 <= grey <= dist.floor_grey[1] + 1e-3
        textures.add(sc.floor.texture)
        lights.add(sc.floor.light)
        boxes.append(n)
    # 30 draws reach every texture and light and several box counts
    assert textures == {"", "tiles", "wood"} and lights == {"overhead", "lamp", "low_sun"}
    assert len(set(boxes)) >= 4 and max(boxes) >= 4


def test_a_wall_of_boxes_across_the_corridor_is_rejected_and_a_gap_in_it_accepted():
    wall = tuple(Obstacle(center=(1.5, y), size=(0.3, 0.3, 0.3)) for y in [-1.2 + 0.3 * k for k in range(9)])
    blocked = Scenario(name="wall", duration_s=60.0, robot=RobotStart(), goal=Goal(position=(3.0, 0.0)),
                       obstacles=wall)
    f = check_course(blocked, CLEARANCE)
    assert not f.feasible and "no passage" in f.why and math.isnan(f.route_length_m)
    # a gap 2 * clearance + 5 cm wide in the middle: the robot passes
    gap = 2 * CLEARANCE + 0.05
    half = gap / 2 + 0.15
    opened = Scenario(name="gap", duration_s=60.0, robot=RobotStart(), goal=Goal(position=(3.0, 0.0)),
                      obstacles=tuple(Obstacle(center=(1.5, s * (half + 0.3 * k)), size=(0.3, 0.3, 0.3))
                                      for s in (-1, 1) for k in range(5)))
    f = check_course(opened, CLEARANCE)
    assert f.feasible, f.why
    assert 3.0 <= f.route_length_m <= 3.0 * 1.1
    # the same gap 4 cm narrower than the robot needs: blocked
    narrow = 2 * CLEARANCE - 0.04
    half = narrow / 2 + 0.15
    closed = Scenario(name="narrow", duration_s=60.0, robot=RobotStart(), goal=Goal(position=(3.0, 0.0)),
                      obstacles=tuple(Obstacle(center=(1.5, s * (half + 0.3 * k)), size=(0.3, 0.3, 0.3))
                                      for s in (-1, 1) for k in range(5)))
    assert not check_course(closed, CLEARANCE).feasible


def test_a_box_on_the_start_or_the_goal_is_named():
    sc = Scenario(name="x", duration_s=60.0, robot=RobotStart(), goal=Goal(position=(3.0, 0.0)),
                  obstacles=(Obstacle(center=(2.9, 0.1), size=(0.2, 0.2, 0.2)),))
    f = check_course(sc, CLEARANCE)
    assert not f.feasible and "goal" in f.why


def test_the_generator_redraws_until_feasible_and_gives_up_on_an_impossible_distribution():
    from services.courses.generate import CourseError

    # a box always on the path, the corridor narrower than the box plus the clearance: never feasible
    dist = CourseDistribution(corridor_m=0.25, box_count=(1, 1), box_lateral_m=(0.0, 0.0), box_side_m=(0.3, 0.3),
                              max_draws=3)
    with pytest.raises(CourseError, match="no feasible draw in 3"):
        generate_course(1, 0, dist, CLEARANCE)
    # crowded courses: many draws are blocked, every course returned has its passage
    crowded = CourseDistribution(box_count=(7, 7), box_lateral_m=(-0.8, 0.8), distance_m=(2.0, 2.5))
    draws = [generate_course(3, i, crowded, CLEARANCE) for i in range(5)]
    assert all(c.feasibility.feasible for c in draws)
    assert sum(c.draws for c in draws) > 2 * len(draws)
    assert all(check_course(c.scenario, CLEARANCE, corridor_m=crowded.corridor_m).feasible for c in draws)


def test_a_short_course_option_and_bad_overrides(tmp_path):
    index = write_courses(2, 3, tmp_path, ["distance_m=[0.9,1.0]", "box_count=[1,1]", "start_clear_m=0.45",
                                           "goal_clear_m=0.3", "start_heading_offset_deg=[0.0,0.0]",
                                           "waypoint_probability=0.0"])
    for e in index["courses"]:
        assert 0.9 - 2e-3 <= e["goal_distance_m"] <= 1.0 + 2e-3
        assert e["start_yaw_deg"] == pytest.approx(e["goal_bearing_deg"], abs=0.05)
    with pytest.raises(ConfigError, match="box_count"):
        write_courses(2, 1, tmp_path / "bad", ["box_count=[3,1]"])


def test_the_command_writes_the_files_and_a_bad_set_is_one_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "services.cli", "courses", "--seed", "5", "--count", "2", "--out",
                        str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    index = json.loads((tmp_path / "index.json").read_text())
    assert [c["file"] for c in index["courses"]] == ["course_0000.toml", "course_0001.toml"]
    bad = subprocess.run([sys.executable, "-m", "services.cli", "courses", "--seed", "5", "--count", "2", "--out",
                          str(tmp_path / "x"), "--set", "nope=1"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "nope" in bad.stderr and "Traceback" not in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


def test_vary_world_draws_a_variation_table_per_course_within_its_ranges(tmp_path):
    index = write_courses(4, 6, tmp_path, ["vary_world=true", "servo_latency_periods=[0,2]"])
    dist = CourseDistribution()
    latencies = set()
    for entry in index["courses"]:
        v = load_scenario(tmp_path / entry["file"]).variation
        assert not v.nominal and entry["variation"]["foot_friction"] == v.foot_friction and v.seed == entry["index"]
        for name in ("foot_friction", "link_mass_scale", "payload_kg", "supply_voltage_V", "camera_noise_sigma",
                     "camera_exposure"):
            lo, hi = getattr(dist, name)
            assert lo - 1e-2 <= getattr(v, name) <= hi + 1e-2, name
        latencies.add(round(v.servo_latency_s / 0.02))
    assert latencies <= {0, 1, 2} and len(latencies) >= 2
    # off (the default): the nominal world, no [variation] table in the file
    plain = write_courses(4, 2, tmp_path / "plain")
    assert all("variation" not in c for c in plain["courses"])
    assert "[variation]" not in (tmp_path / "plain" / plain["courses"][0]["file"]).read_text()
