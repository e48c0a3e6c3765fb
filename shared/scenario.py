"""Scenario files (the README's "Scenarios"): an obstacle course for the simulated robot, in TOML.

    name = "one box on the path"
    duration_s = 120.0            # give up after this much simulated time
    waypoints = [[1.0, 0.5]]      # optional: points the default path passes before the goal
    [robot]
    start = [0.0, 0.0, 0.0]       # x, y (m), yaw (rad) in W
    [goal]
    position = [3.0, 0.0]         # x, y (m); the default path is the straight line start -> goal
    tolerance_m = 0.2
    [floor]                       # optional
    color = [0.8, 0.8, 0.8]       # the floor's colour (it tints a texture)
    texture = "tiles"             # optional: "tiles", "wood" (drawn by drake_model.textures) or an
                                  # image file (PNG/JPEG, relative to the scenario file); "" = plain
    texture_size_m = 0.0          # optional: one copy of the texture covers this square (m);
                                  # 0 = its own (tiles: 4 x 0.3 m tiles, wood: 1.2 m of planks; image: 1 m)
    light = "overhead"            # optional: "overhead" (the default), "lamp" or "low_sun" (see below)
    [[obstacles]]                 # zero or more boxes standing on the floor
    center = [1.3, 0.0]           # x, y (m)
    size = [0.25, 0.25, 0.25]     # x, y, z (m)
    yaw = 0.0                     # optional (rad)
    color = [0.1, 0.1, 0.1]       # optional RGB 0..1
    [variation]                   # optional: the world and the robot off nominal (robustness runs)
    foot_friction = 0.7           # foot-floor friction coefficient; 0 = the model's own (0.9)
    link_mass_scale = 1.1         # every leg link's mass times this (the body's unchanged)
    payload_kg = 0.2              # added to the body
    supply_voltage_V = 5.2        # the servos' supply; 0 = shared/robot.toml's (stall torque and
                                  # no-load speed follow the datasheet between its voltages)
    camera_noise_sigma = 4.0      # Gaussian noise on every frame (grey levels of 255)
    camera_exposure = 0.9         # every frame's brightness times this (clipped to 0..255)
    servo_latency_s = 0.02        # the servos take each gait/joints this much later (whole
                                  # control periods: a slow servo bus)
    seed = 0                      # the camera noise's generator

Lights (the sim camera's, drake_model.camera): "overhead" is the sun straight down with a weak
headlight along the optical axis (the floor renders close to its colour); "lamp" is one lamp
above the course, its light falling off with distance (brighter under it, darker far away),
with the headlight; "low_sun" is the sun low behind the robot's start, casting shadows (the
robot's own, of its legs and mast, lies in the bottom of the view as it walks away from the
sun), with the headlight.

`load_scenario(path)` returns a frozen `Scenario`; a bad file raises
`shared.config.ConfigError(file, field, why)` (unknown keys, wrong lengths, non-positive
sizes or duration, colours outside 0..1, ...). No Drake here: the sim builds its world from a
Scenario (drake_model.world), the planner reads only its start, goal and waypoints, the dashboard
draws it, and `hexapod up` and `hexapod sim --json` take the start pose from it. The shipped
scenarios are in drake_model/scenarios/ (`shipped_scenarios()`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from shared.config import ConfigError, FieldError, from_dict, load_toml_dataclass

Color = tuple[float, float, float]


@dataclass(frozen=True)
class RobotStart:
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)   # x (m), y (m), yaw (rad) in W


@dataclass(frozen=True)
class Goal:
    position: tuple[float, float]
    tolerance_m: float = 0.2


LIGHTS = ("overhead", "lamp", "low_sun")
TEXTURES = ("tiles", "wood")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


@dataclass(frozen=True)
class Floor:
    color: Color = (0.8, 0.8, 0.8)
    texture: str = ""                 # "", "tiles", "wood" or an image file (absolute once loaded)
    texture_size_m: float = 0.0       # one copy of the texture covers this square (m); 0 = its own
    light: str = "overhead"

    def __post_init__(self):
        if self.light not in LIGHTS:
            raise FieldError("floor.light", f"must be one of {', '.join(LIGHTS)}, got {self.light!r}")
        if not (self.texture_size_m == 0.0 or 0.05 <= self.texture_size_m <= 20.0):
            raise FieldError("floor.texture_size_m",
                             f"must be 0 (the texture's own) or 0.05..20 m, got {self.texture_size_m}")
        t = self.texture
        if t and t not in TEXTURES and not t.lower().endswith(IMAGE_SUFFIXES):
            raise FieldError("floor.texture", f"must be {' or '.join(repr(x) for x in TEXTURES)} or an image file "
                                              f"({', '.join(IMAGE_SUFFIXES)}), got {t!r}")

    @property
    def texture_file(self) -> Path | None:
        """The texture's image file, when it names one."""
        return Path(self.texture) if self.texture and self.texture not in TEXTURES else None


@dataclass(frozen=True)
class Obstacle:
    """A box standing on the floor: `center` (x, y) in W, `size` (sx, sy, sz) m, `yaw` rad."""

    center: tuple[float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0
    color: Color = (0.1, 0.1, 0.1)


def _check_color(name: str, color: Color) -> None:
    for k, c in enumerate(color):
        if not 0.0 <= c <= 1.0:
            raise FieldError(f"{name}[{k}]", f"colour components must be in 0..1, got {c}")


@dataclass(frozen=True)
class Variation:
    """The world and the robot off nominal (the module docstring's `[variation]`); the defaults
    are the nominal ones, and `nominal` says whether anything is varied."""

    foot_friction: float = 0.0
    link_mass_scale: float = 1.0
    payload_kg: float = 0.0
    supply_voltage_V: float = 0.0
    camera_noise_sigma: float = 0.0
    camera_exposure: float = 1.0
    servo_latency_s: float = 0.0
    seed: int = 0

    def __post_init__(self):
        checks = (("foot_friction", self.foot_friction == 0.0 or 0.05 <= self.foot_friction <= 3.0,
                   "must be 0 (the model's) or 0.05..3"),
                  ("link_mass_scale", 0.2 <= self.link_mass_scale <= 5.0, "must be in 0.2..5"),
                  ("payload_kg", 0.0 <= self.payload_kg <= 5.0, "must be in 0..5 kg"),
                  ("supply_voltage_V", self.supply_voltage_V == 0.0 or 3.0 <= self.supply_voltage_V <= 8.4,
                   "must be 0 (robot.toml's) or 3..8.4 V"),
                  ("camera_noise_sigma", 0.0 <= self.camera_noise_sigma <= 100.0, "must be in 0..100 grey levels"),
                  ("camera_exposure", 0.05 <= self.camera_exposure <= 5.0, "must be in 0.05..5"),
                  ("servo_latency_s", 0.0 <= self.servo_latency_s <= 1.0, "must be in 0..1 s"),
                  ("seed", self.seed >= 0, "must be >= 0"))
        for name, ok, why in checks:
            if not ok:
                raise FieldError(f"variation.{name}", f"{why}, got {getattr(self, name)}")

    @property
    def nominal(self) -> bool:
        return self == Variation(seed=self.seed)


@dataclass(frozen=True)
class Scenario:
    name: str
    duration_s: float
    robot: RobotStart
    goal: Goal
    floor: Floor = field(default_factory=Floor)
    obstacles: tuple[Obstacle, ...] = ()
    waypoints: tuple[tuple[float, float], ...] = ()
    variation: Variation = field(default_factory=Variation)

    def __post_init__(self):
        # Every check names the full field, so a user sees which line of the file to fix.
        if not self.name.strip():
            raise FieldError("name", "must not be empty")
        if not self.duration_s > 0.0:
            raise FieldError("duration_s", f"must be > 0, got {self.duration_s}")
        if not self.goal.tolerance_m > 0.0:
            raise FieldError("goal.tolerance_m", f"must be > 0, got {self.goal.tolerance_m}")
        _check_color("floor.color", self.floor.color)
        for i, ob in enumerate(self.obstacles):
            for k, s in enumerate(ob.size):
                if not s > 0.0:
                    raise FieldError(f"obstacles[{i}].size[{k}]", f"must be > 0, got {s}")
            _check_color(f"obstacles[{i}].color", ob.color)
        for name, values in (("robot.start", self.robot.start), ("goal.position", self.goal.position)):
            for k, v in enumerate(values):
                if abs(v) > 1e4:
                    raise FieldError(f"{name}[{k}]", f"{v} is not a plausible coordinate (|v| <= 1e4 m)")

    @property
    def start_xy(self) -> tuple[float, float]:
        return (self.robot.start[0], self.robot.start[1])

    @property
    def start_yaw(self) -> float:
        return self.robot.start[2]

    def default_path(self) -> tuple[tuple[float, float], ...]:
        """The default path as a polyline in W: start, the waypoints, then the goal."""
        return (self.start_xy, *self.waypoints, self.goal.position)

    def path_length_m(self) -> float:
        pts = self.default_path()
        return sum(math.dist(a, b) for a, b in zip(pts, pts[1:]))


def load_scenario(path: str | Path) -> Scenario:
    """Load and check a scenario file; raises ConfigError naming the file and field. A texture
    image is taken relative to the file's folder and must exist (it becomes an absolute path)."""
    scn = load_toml_dataclass(Scenario, path)
    image = scn.floor.texture_file
    if image is not None:
        full = image if image.is_absolute() else (Path(path).resolve().parent / image)
        if not full.is_file():
            raise ConfigError(path, "floor.texture", f"image file not found: {full}")
        scn = dataclasses.replace(scn, floor=dataclasses.replace(scn.floor, texture=str(full)))
    return scn


def scenario_from_dict(table: dict, file: str | Path = "<dict>") -> Scenario:
    """Build a scenario from a plain dict (same checks as `load_scenario`)."""
    return from_dict(Scenario, table, file)


# The shipped scenarios stay in drake_model/scenarios/ (their paths are part of the commands).
SCENARIO_DIR = Path(__file__).resolve().parent.parent / "drake_model" / "scenarios"


def shipped_scenarios() -> list[Path]:
    """The scenario files shipped in drake_model/scenarios/, sorted by name."""
    return sorted(SCENARIO_DIR.glob("*.toml"))


__all__ = ["Scenario", "RobotStart", "Goal", "Floor", "Obstacle", "Variation", "load_scenario", "LIGHTS", "TEXTURES",
           "scenario_from_dict", "shipped_scenarios", "SCENARIO_DIR", "ConfigError"]
