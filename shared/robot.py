"""The robot description: geometry, joint limits, servos, masses and Maestro channels.

One file holds every robot constant (`shared/robot.toml`, or a user's copy of it); this module is
its typed loader. Frames (docs/architecture.md, Drake's monogram notation, `p_BF_B` = position of F
from B's origin, expressed in B):

- B, body: origin at the body centre in the plane of the femur axes, x forward, y left, z up.
- L_i, leg i's frame of eq. 5-7: z_Li parallel to z_B, origin on the coxa axis at the distance
  d1 below the femur axis, x_Li pointing radially out along the leg's mount angle. So
  p_BLi_B = [l_p cos(psi_i), l_p sin(psi_i), -d1] and R_BLi = Rz(psi_i) (eq. 11-16 corrected:
  eq. 11 prints the transposed rotation of eq. 12-16; all six use Rz(+psi_i)).
- F_i, foot i: the tibia tip (the centre of the foot sphere).

Joints are named once here (`JOINT_NAMES`, leg-major q11, q12, q13, q21, ..., q63) and indexed
through `joint_index(leg, kind)`; legs are numbered 1..6 as in the paper.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Literal

import numpy as np

from shared.config import ConfigError, FieldError, load_toml_dataclass

N_LEGS = 6
JOINTS_PER_LEG = 3
N_JOINTS = N_LEGS * JOINTS_PER_LEG
LEGS = (1, 2, 3, 4, 5, 6)
JOINT_KINDS = ("coxa", "femur", "tibia")
JOINT_NAMES = tuple(f"leg{leg}_{kind}" for leg in LEGS for kind in JOINT_KINDS)
TRIPOD_A = (1, 3, 5)
TRIPOD_B = (2, 4, 6)
GRAVITY_MPS2 = 9.81


def joint_index(leg: int, kind: str) -> int:
    """Index into the leg-major 18-vector of joint `kind` ('coxa', 'femur', 'tibia') of leg 1..6."""
    if leg not in LEGS:
        raise ValueError(f"leg must be 1..6, got {leg}")
    return (leg - 1) * JOINTS_PER_LEG + JOINT_KINDS.index(kind)


class _Checked:
    """Mixin: raise FieldError naming the field from __post_init__ checks."""

    def _require(self, ok: bool, name: str, why: str) -> None:
        if not ok:
            raise FieldError(name, why)


@dataclass(frozen=True)
class LegGeometry(_Checked):
    """The DH chain of one leg (eq. 5-7). Lengths in metres."""

    coxa_length_m: float
    coxa_offset_m: float
    femur_length_m: float
    tibia_length_m: float
    coxa_twist_deg: float
    knee_branch: Literal["up", "down"] = "up"

    def __post_init__(self):
        for name in ("coxa_length_m", "coxa_offset_m", "femur_length_m", "tibia_length_m"):
            self._require(getattr(self, name) > 0.0, f"leg.{name}", "must be > 0")
        self._require(self.coxa_twist_deg == -90.0, "leg.coxa_twist_deg",
                      "eq. 5-7 are written for alpha1 = -90 deg; other twists are not supported")

    @property
    def l1(self) -> float:
        return self.coxa_length_m

    @property
    def d1(self) -> float:
        return self.coxa_offset_m

    @property
    def l2(self) -> float:
        return self.femur_length_m

    @property
    def l3(self) -> float:
        return self.tibia_length_m


@dataclass(frozen=True)
class BodyGeometry(_Checked):
    coxa_radius_m: float
    mount_angles_deg: tuple[float, float, float, float, float, float]
    foot_radius_m: float
    plate_radius_m: float
    plate_thickness_m: float

    def __post_init__(self):
        self._require(self.coxa_radius_m > 0, "body.coxa_radius_m", "must be > 0")
        self._require(self.foot_radius_m > 0, "body.foot_radius_m", "must be > 0")
        self._require(self.plate_radius_m > 0, "body.plate_radius_m", "must be > 0")


@dataclass(frozen=True)
class JointLimits(_Checked):
    """Per joint kind, [lower, upper] in degrees as written in the file."""

    coxa_deg: tuple[float, float]
    femur_deg: tuple[float, float]
    tibia_deg: tuple[float, float]

    def __post_init__(self):
        for name in ("coxa_deg", "femur_deg", "tibia_deg"):
            lo, hi = getattr(self, name)
            self._require(lo < hi, f"limits.{name}", f"lower {lo} must be below upper {hi}")
            self._require(-180.0 <= lo and hi <= 180.0, f"limits.{name}", "must lie in [-180, 180] deg")
        lo, hi = self.tibia_deg
        self._require(lo >= 0.0 or hi <= 0.0, "limits.tibia_deg",
                      "must not straddle 0 deg: the knee branch is fixed by its sign")


@dataclass(frozen=True)
class Stance(_Checked):
    foot_reach_m: float
    body_height_m: float
    rest_height_m: float
    rest_reach_m: float

    def __post_init__(self):
        for name in ("foot_reach_m", "body_height_m", "rest_height_m", "rest_reach_m"):
            self._require(getattr(self, name) > 0.0, f"stance.{name}", "must be > 0")


@dataclass(frozen=True)
class Power(_Checked):
    supply_voltage_V: float

    def __post_init__(self):
        self._require(3.0 <= self.supply_voltage_V <= 8.4, "power.supply_voltage_V", "must be in 3..8.4 V")


@dataclass(frozen=True)
class ServoModel(_Checked):
    """A hobby servo's datasheet figures at two (or more) supply voltages."""

    voltage_V: tuple[float, ...]
    stall_torque_Nm: tuple[float, ...]
    s_per_60deg: tuple[float, ...]
    mass_kg: float
    continuous_fraction: float = 0.5

    def __post_init__(self):
        n = len(self.voltage_V)
        self._require(n >= 1, "voltage_V", "needs at least one voltage")
        self._require(len(self.stall_torque_Nm) == n and len(self.s_per_60deg) == n, "stall_torque_Nm",
                      "voltage_V, stall_torque_Nm and s_per_60deg must have the same length")
        self._require(all(t > 0 for t in self.stall_torque_Nm), "stall_torque_Nm", "must be > 0")
        self._require(all(s > 0 for s in self.s_per_60deg), "s_per_60deg", "must be > 0")
        self._require(list(self.voltage_V) == sorted(self.voltage_V), "voltage_V", "must be increasing")
        self._require(0.0 < self.continuous_fraction <= 1.0, "continuous_fraction", "must be in (0, 1]")

    def stall_torque_at(self, volts: float) -> float:
        """Stall torque (N.m) at a supply voltage, linear between datasheet points, held outside."""
        return float(np.interp(volts, self.voltage_V, self.stall_torque_Nm))

    def max_speed_at(self, volts: float) -> float:
        """No-load speed (rad/s) at a supply voltage: (pi/3) / (s per 60 deg)."""
        return float(math.pi / 3.0 / np.interp(volts, self.voltage_V, self.s_per_60deg))


@dataclass(frozen=True)
class JointServos(_Checked):
    coxa_servo: str
    femur_servo: str
    tibia_servo: str
    maestro_channels: tuple[int, ...]

    def __post_init__(self):
        ch = self.maestro_channels
        self._require(len(ch) == N_JOINTS, "joints.maestro_channels", f"needs {N_JOINTS} channels, got {len(ch)}")
        self._require(all(0 <= c <= 23 for c in ch), "joints.maestro_channels", "channels must be 0..23 (Mini Maestro 24)")
        self._require(len(set(ch)) == len(ch), "joints.maestro_channels", "a channel is used twice")


@dataclass(frozen=True)
class Masses(_Checked):
    total_kg: float
    coxa_link_kg: float
    femur_link_kg: float
    tibia_link_kg: float

    def __post_init__(self):
        for name in ("total_kg", "coxa_link_kg", "femur_link_kg", "tibia_link_kg"):
            self._require(getattr(self, name) > 0.0, f"mass.{name}", "must be > 0")
        self._require(self.body_kg > 0.0, "mass.total_kg", "links of six legs weigh more than the whole robot")

    @property
    def leg_kg(self) -> float:
        return self.coxa_link_kg + self.femur_link_kg + self.tibia_link_kg

    @property
    def body_kg(self) -> float:
        """The body is what the six legs leave of the total."""
        return self.total_kg - N_LEGS * self.leg_kg

    @property
    def link_kg(self) -> tuple[float, float, float]:
        return (self.coxa_link_kg, self.femur_link_kg, self.tibia_link_kg)


@dataclass(frozen=True)
class Robot:
    """The whole robot description, as loaded from robot.toml."""

    leg: LegGeometry
    body: BodyGeometry
    limits: JointLimits
    stance: Stance
    power: Power
    servos: dict[str, ServoModel]
    joints: JointServos
    mass: Masses
    source: str = field(default="<defaults>", compare=False)

    def __post_init__(self):
        for kind in JOINT_KINDS:
            name = getattr(self.joints, f"{kind}_servo")
            if name not in self.servos:
                raise FieldError(f"joints.{kind}_servo", f"servo model {name!r} is not defined under [servos]")

    # ---- derived arrays, leg-major over the 18 joints ----
    @functools.cached_property
    def mount_angles_rad(self) -> np.ndarray:
        """psi_i, (6,), rad."""
        return np.deg2rad(np.asarray(self.body.mount_angles_deg, dtype=float))

    @functools.cached_property
    def p_BL_B(self) -> np.ndarray:
        """Leg frame origins in B, (6, 3), m."""
        psi = self.mount_angles_rad
        r = self.body.coxa_radius_m
        return np.stack([r * np.cos(psi), r * np.sin(psi), np.full(6, -self.leg.d1)], axis=-1)

    @functools.cached_property
    def R_BL(self) -> np.ndarray:
        """Leg frame orientations in B, (6, 3, 3): Rz(psi_i)."""
        psi = self.mount_angles_rad
        c, s = np.cos(psi), np.sin(psi)
        R = np.zeros((6, 3, 3))
        R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
        return R

    @functools.cached_property
    def joint_lower_rad(self) -> np.ndarray:
        lo = np.deg2rad([self.limits.coxa_deg[0], self.limits.femur_deg[0], self.limits.tibia_deg[0]])
        return np.tile(lo, N_LEGS)

    @functools.cached_property
    def joint_upper_rad(self) -> np.ndarray:
        hi = np.deg2rad([self.limits.coxa_deg[1], self.limits.femur_deg[1], self.limits.tibia_deg[1]])
        return np.tile(hi, N_LEGS)

    def servo_of(self, kind: str) -> ServoModel:
        return self.servos[getattr(self.joints, f"{kind}_servo")]

    @functools.cached_property
    def stall_torque_Nm(self) -> np.ndarray:
        """(18,) stall torque of each joint's servo at the supply voltage."""
        v = self.power.supply_voltage_V
        return np.tile([self.servo_of(k).stall_torque_at(v) for k in JOINT_KINDS], N_LEGS)

    @functools.cached_property
    def continuous_torque_Nm(self) -> np.ndarray:
        v = self.power.supply_voltage_V
        return np.tile([self.servo_of(k).stall_torque_at(v) * self.servo_of(k).continuous_fraction
                        for k in JOINT_KINDS], N_LEGS)

    @functools.cached_property
    def max_speed_radps(self) -> np.ndarray:
        """(18,) no-load speed of each joint's servo at the supply voltage."""
        v = self.power.supply_voltage_V
        return np.tile([self.servo_of(k).max_speed_at(v) for k in JOINT_KINDS], N_LEGS)

    @functools.cached_property
    def neutral_feet_B(self) -> np.ndarray:
        """(6, 3) foot positions in B of the neutral stance (feet on the floor)."""
        return self.feet_at(self.stance.foot_reach_m, self.stance.body_height_m)

    def feet_at(self, reach_m: float, body_height_m: float) -> np.ndarray:
        """(6, 3) feet `reach_m` out from each coxa axis, body `body_height_m` above the floor."""
        psi = self.mount_angles_rad
        rho = self.body.coxa_radius_m + reach_m
        z = -(body_height_m - self.body.foot_radius_m)
        return np.stack([rho * np.cos(psi), rho * np.sin(psi), np.full(6, z)], axis=-1)


_SECTIONS = {
    "leg": LegGeometry, "body": BodyGeometry, "limits": JointLimits, "stance": Stance,
    "power": Power, "joints": JointServos, "mass": Masses,
}


@dataclass(frozen=True)
class _RobotFile:
    leg: LegGeometry
    body: BodyGeometry
    limits: JointLimits
    stance: Stance
    power: Power
    servos: dict[str, ServoModel]
    joints: JointServos
    mass: Masses


def load_robot(path: str | Path | None = None) -> Robot:
    """Load a robot description; `None` loads the packaged `shared/robot.toml`.

    Raises `ConfigError(file, field, why)` for a missing, malformed or inconsistent file.
    """
    if path is None:
        path = Path(str(resources.files("shared").joinpath("robot.toml")))
    path = Path(path)
    raw = load_toml_dataclass(_RobotFile, path)
    try:
        return Robot(**{f.name: getattr(raw, f.name) for f in dataclasses.fields(raw)}, source=str(path))
    except ValueError as exc:
        raise ConfigError(path, getattr(exc, "field", "-"), str(exc)) from None


def vary_robot(robot: Robot, *, link_mass_scale: float = 1.0, payload_kg: float = 0.0,
               supply_voltage_V: float | None = None) -> Robot:
    """The robot with every leg link's mass times `link_mass_scale`, `payload_kg` on the body
    (the body's own mass unchanged) and the servos on `supply_voltage_V` (None: its own)."""
    m = robot.mass
    links = [link_mass_scale * x for x in m.link_kg]
    total = m.total_kg + payload_kg + N_LEGS * (sum(links) - m.leg_kg)
    mass = dataclasses.replace(m, total_kg=total, coxa_link_kg=links[0], femur_link_kg=links[1],
                               tibia_link_kg=links[2])
    power = robot.power if supply_voltage_V is None else dataclasses.replace(robot.power,
                                                                              supply_voltage_V=supply_voltage_V)
    return dataclasses.replace(robot, mass=mass, power=power)


@functools.lru_cache(maxsize=1)
def default_robot() -> Robot:
    """The packaged robot description (cached)."""
    return load_robot(None)
