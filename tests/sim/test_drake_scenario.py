"""Scenario files: the format, and a clear error for every kind of bad file."""

from __future__ import annotations

import textwrap

import pytest

from shared.config import ConfigError
from shared.scenario import Obstacle, Scenario, load_scenario, shipped_scenarios

GOOD = textwrap.dedent("""\
    name = "one box on the path"
    duration_s = 120.0
    [robot]
    start = [0.0, 0.0, 0.0]
    [goal]
    position = [3.0, 0.0]
    tolerance_m = 0.2
    [floor]
    color = [0.8, 0.8, 0.8]
    [[obstacles]]
    center = [1.3, 0.0]
    size = [0.25, 0.25, 0.25]
    yaw = 0.0
    color = [0.1, 0.1, 0.1]
    """)


def write(tmp_path, text: str):
    p = tmp_path / "scenario.toml"
    p.write_text(text)
    return p


def test_section_7_3_example_loads_as_written(tmp_path):
    s = load_scenario(write(tmp_path, GOOD))
    assert isinstance(s, Scenario)
    assert s.name == "one box on the path" and s.duration_s == 120.0
    assert s.robot.start == (0.0, 0.0, 0.0)
    assert s.goal.position == (3.0, 0.0) and s.goal.tolerance_m == 0.2
    assert s.obstacles == (Obstacle(center=(1.3, 0.0), size=(0.25, 0.25, 0.25), yaw=0.0, color=(0.1, 0.1, 0.1)),)
    assert s.default_path() == ((0.0, 0.0), (3.0, 0.0))
    assert s.path_length_m() == pytest.approx(3.0)


def test_optional_parts_default_and_waypoints_shape_the_default_path(tmp_path):
    text = textwrap.dedent("""\
        name = "open floor"
        duration_s = 30
        waypoints = [[1.0, 1.0], [2.0, 1.0]]
        [robot]
        start = [0, 0, 1.57]
        [goal]
        position = [3, 0]
        """)
    s = load_scenario(write(tmp_path, text))
    assert s.obstacles == () and s.floor.color == (0.8, 0.8, 0.8) and s.goal.tolerance_m == 0.2
    assert s.default_path() == ((0.0, 0.0), (1.0, 1.0), (2.0, 1.0), (3.0, 0.0))
    assert s.start_yaw == pytest.approx(1.57)


@pytest.mark.parametrize("old,new,field", [
    ("duration_s = 120.0", "duration_s = 0.0", "duration_s"),
    ("duration_s = 120.0", "duration_s = -5.0", "duration_s"),
    ("size = [0.25, 0.25, 0.25]", "size = [0.25, -0.25, 0.25]", "obstacles[0].size[1]"),
    ("size = [0.25, 0.25, 0.25]", "size = [0.25, 0.25]", "obstacles[0].size"),
    ("start = [0.0, 0.0, 0.0]", "start = [0.0, 0.0]", "robot.start"),
    ("position = [3.0, 0.0]", "position = [3.0, 0.0, 1.0]", "goal.position"),
    ("tolerance_m = 0.2", "tolerance_m = 0.0", "goal.tolerance_m"),
    ("color = [0.8, 0.8, 0.8]", "color = [0.8, 1.8, 0.8]", "floor.color[1]"),
    ("yaw = 0.0", "yaw = 0.0\nheight = 3", "obstacles[0].height"),
    ("tolerance_m = 0.2", "tolerance_m = 0.2\nradius = 1", "goal.radius"),
    ("name = \"one box on the path\"", "name = \"x\"\nspeed = 3", "speed"),
    ("center = [1.3, 0.0]", "center = [1.3, \"a\"]", "obstacles[0].center[1]"),
    ("[goal]\nposition = [3.0, 0.0]\ntolerance_m = 0.2\n", "", "goal"),
    ("color = [0.8, 0.8, 0.8]", "color = [0.8, 0.8, 0.8]\nlight = \"disco\"", "floor.light"),
    ("color = [0.8, 0.8, 0.8]", "color = [0.8, 0.8, 0.8]\ntexture = \"marble\"", "floor.texture"),
    ("color = [0.8, 0.8, 0.8]", "color = [0.8, 0.8, 0.8]\ntexture = \"missing.png\"", "floor.texture"),
    ("color = [0.8, 0.8, 0.8]", "color = [0.8, 0.8, 0.8]\ntexture = \"tiles\"\ntexture_size_m = -1.0",
     "floor.texture_size_m"),
    ("color = [0.1, 0.1, 0.1]\n", "color = [0.1, 0.1, 0.1]\n[variation]\nfoot_friction = -0.5\n",
     "variation.foot_friction"),
    ("color = [0.1, 0.1, 0.1]\n", "color = [0.1, 0.1, 0.1]\n[variation]\nsupply_voltage_V = 12.0\n",
     "variation.supply_voltage_V"),
    ("color = [0.1, 0.1, 0.1]\n", "color = [0.1, 0.1, 0.1]\n[variation]\nwind = 3.0\n", "variation.wind"),
])
def test_bad_scenario_raises_config_error_naming_file_and_field(tmp_path, old, new, field):
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new))
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    assert err.value.field == field
    assert err.value.file == str(path)
    assert str(path) in str(err.value) and field in str(err.value)


def test_missing_and_malformed_files_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(write(tmp_path, "name = "))


def test_every_shipped_scenario_loads():
    for path in shipped_scenarios():
        s = load_scenario(path)
        assert s.duration_s > 0


def test_floor_texture_and_light_are_optional_and_an_image_is_found_beside_the_file(tmp_path):
    plain = load_scenario(write(tmp_path, GOOD))
    assert plain.floor.texture == "" and plain.floor.light == "overhead" and plain.floor.texture_file is None
    (tmp_path / "img").mkdir()
    (tmp_path / "img" / "floor.png").write_bytes(b"not checked here")
    text = GOOD.replace("color = [0.8, 0.8, 0.8]", 'color = [0.8, 0.8, 0.8]\ntexture = "img/floor.png"\n'
                                                  'texture_size_m = 0.5\nlight = "lamp"')
    s = load_scenario(write(tmp_path, text))
    assert s.floor.texture_file == (tmp_path / "img" / "floor.png").resolve()
    assert s.floor.texture_size_m == 0.5 and s.floor.light == "lamp"
    tiles = load_scenario(write(tmp_path, GOOD.replace("color = [0.8, 0.8, 0.8]", 'texture = "wood"\nlight = "low_sun"')))
    assert tiles.floor.texture == "wood" and tiles.floor.texture_file is None


def test_at_least_two_shipped_scenarios_have_textured_floors():
    floors = [load_scenario(p).floor for p in shipped_scenarios()]
    textured = [f for f in floors if f.texture]
    assert len(textured) >= 2
    assert {f.texture for f in textured} >= {"tiles", "wood"} and {f.light for f in textured} >= {"lamp", "low_sun"}


def test_a_variation_table_is_optional_and_read_whole(tmp_path):
    assert load_scenario(write(tmp_path, GOOD)).variation.nominal
    text = GOOD + ("[variation]\nfoot_friction = 0.6\nlink_mass_scale = 1.2\npayload_kg = 0.3\nsupply_voltage_V = 4.8\n"
                   "camera_noise_sigma = 5.0\ncamera_exposure = 0.8\nservo_latency_s = 0.04\nseed = 7\n")
    v = load_scenario(write(tmp_path, text)).variation
    assert not v.nominal
    assert (v.foot_friction, v.link_mass_scale, v.payload_kg, v.supply_voltage_V, v.camera_noise_sigma,
            v.camera_exposure, v.servo_latency_s, v.seed) == (0.6, 1.2, 0.3, 4.8, 5.0, 0.8, 0.04, 7)
