"""The sim service's settings (deploy/sim.toml): world, simulated servos, camera, lockstep.

SI units; other units are in the names. Loaded with `shared.config.load_toml_dataclass`, so a bad
file fails with the file, the field and why; `--set servo.band_deg=3` overrides one field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from shared.bus import DEPLOY_DIR
from shared.config import FieldError, apply_overrides, load_toml_dataclass

DEFAULT_CONFIG = DEPLOY_DIR / "sim.toml"

CONTROLLERS = ("pd", "pid", "fuzzy_pid")
CAMERA_RENDERERS = ("vtk", "drake")


@dataclass(frozen=True)
class ServoConfig:
    """The simulated servos (Hitec HS-645MG / HS-475HB, shared/robot.toml's figures).

    pd (default), a hobby servo: tau = clip(Kp (q_ref - q) - Kd qd, +-stall), the reference
    rate-limited to the no-load speed. Kp = stall / band: a hobby servo's amplifier drives the
    motor fully once the pot error exceeds a small proportional band (a couple of degrees,
    just above its deadband), so the torque reaches stall at `band_deg` of error. Kd = stall /
    no-load speed: the motor's back-EMF damping at full drive, the physics that makes a
    saturated servo top out at its no-load speed. The gear train's reflected rotor inertia
    (`reflected_inertia_kgm2`) is added to each joint: it dominates the light ABS/carbon links,
    gives the joint a mechanical time constant of a few tens of milliseconds like a real servo,
    and keeps the explicit pid / fuzzy_pid laws stable at the 4 ms step (the control study runs
    them at 2 ms).

    pid / fuzzy_pid (paper eq. 38-46, shared/control.py): torque laws computed every step with
    the same reference, stall clamp and inertia; kP = Kp of the servo, kD = `pid_kd_ratio` Kp,
    kI = `pid_ki_ratio` Kp.
    """

    controller: Literal["pd", "pid", "fuzzy_pid"] = "pd"
    band_deg: float = 2.0
    damping_scale: float = 1.0                 # Kd = damping_scale * stall / no-load speed
    velocity_feedforward: bool = False         # pd: Kd acts on (reference rate - qd) instead of -qd
    reflected_inertia_kgm2: tuple[float, float, float] = (1.0e-3, 2.0e-3, 2.0e-3)   # coxa, femur, tibia
    reference_hold: Literal["extrapolate", "zero_order"] = "extrapolate"   # between gait ticks
    pid_ki_ratio: float = 1.0                  # kI = ratio * kP (1/s)   (hexapod control-study's search)
    pid_kd_ratio: float = 0.006                # kD = ratio * kP (s)
    pid_i_max: float = 0.05                    # |integral of e| clamp (rad s)
    fuzzy_eps: tuple[float, float, float] = (0.03, 0.005, 1.0)   # half-widths for e, e_I, e_D
    fuzzy_boost: float = 0.0                   # initial rule centres: gains raised this much off Z (search: 0)
    fuzzy_gamma: tuple[float, float, float] = (5.0, 5.0, 5.0)  # adaptation rates of kP, kI, kD (1/s, normalised)
    fuzzy_lambda_s: float = 0.02               # sliding variable s = e + lambda e_D
    fuzzy_sigma_per_s: float = 2.0             # leakage of the adapted centres back to their start

    def __post_init__(self):
        if self.controller not in CONTROLLERS:
            raise FieldError("controller", f"must be one of {list(CONTROLLERS)}")
        if not 0.05 <= self.band_deg <= 45.0:
            raise FieldError("band_deg", "must be in [0.05, 45] deg")
        if not 0.0 <= self.damping_scale <= 20.0:
            raise FieldError("damping_scale", "must be in [0, 20]")
        if any(not (0.0 <= j <= 1.0) for j in self.reflected_inertia_kgm2):
            raise FieldError("reflected_inertia_kgm2", "must be in [0, 1] kg m^2")
        if any(e <= 0 for e in self.fuzzy_eps):
            raise FieldError("fuzzy_eps", "must be > 0")
        if any(g < 0 for g in self.fuzzy_gamma):
            raise FieldError("fuzzy_gamma", "must be >= 0")
        if self.fuzzy_sigma_per_s < 0:
            raise FieldError("fuzzy_sigma_per_s", "must be >= 0")


@dataclass(frozen=True)
class LockstepConfig:
    """Lockstep runs: the sim's clock drives every service; these bound the waits."""

    services: tuple[str, ...] = ("gait", "planner", "vision", "dynamics_check")   # liveliness awaited
    start_timeout_s: float = 90.0              # all services alive, first answers
    step_timeout_s: float = 20.0               # one answer, afterwards (then it fails loudly)
    resend_after_s: float = 2.0                # re-publish the step's message once if no answer yet
    wait_verdict: bool = True                  # wait for dynamics/verdict of every gait/joints
    wait_planner: bool = True                  # wait for planner/cmd answering every odometry
    wait_vision: bool = True                   # wait for vision/obstacle of every frame


@dataclass(frozen=True)
class SimConfig:
    robot_id: str = "hexapod"
    scenario: str = ""                         # scenario file for `hexapod sim` (service mode)
    camera_file: str = ""                      # "" = deploy/camera.toml
    camera: bool = True                        # render and publish camera/image
    camera_rate_hz: float = 10.0
    camera_latency_s: float = 0.04             # capture (the state at t) -> delivery; lockstep runs (see lockstep.py)
    camera_encoding: Literal["bgr8", "jpeg"] = "bgr8"
    # who draws the frame: "vtk", drake_model.vtk_camera (RenderEngineVtk's pipeline drawn by
    # VTK, its FXAA pass done on the CPU: the same frame within a grey level or two, two thirds
    # of the CPU), or "drake", RenderEngineVtk itself through an RgbdSensor (drake_model.camera)
    camera_renderer: Literal["vtk", "drake"] = "vtk"
    jpeg_quality: int = 90
    truth_rate_hz: float = 50.0
    time_step_s: float = 0.004                 # plant step (discrete contact solver); hexapod sim-compare checked 4 ms against 2 ms
    control_period_s: float = 0.02             # gait tick: the sim clock's step in lockstep runs
    contact_approximation: Literal["lagged", "sap", "similar"] = "lagged"
    start_height_offset_m: float = 0.0005      # the body starts this far above the stance height
    fall_height_m: float = 0.045               # body origin below this: fallen
    fall_tilt_rad: float = 0.6                 # roll or pitch beyond this: fallen
    clearance_query_m: float = 10.0            # robot-obstacle distances are computed within this
    end_after_goal_s: float = 1.0              # a --json run ends this long after the planner stops at the goal
    servo: ServoConfig = field(default_factory=ServoConfig)
    lockstep: LockstepConfig = field(default_factory=LockstepConfig)

    def __post_init__(self):
        if not 0.0 < self.time_step_s <= 0.01:
            raise FieldError("time_step_s", "must be in (0, 0.01] s")
        ratio = self.control_period_s / self.time_step_s
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise FieldError("control_period_s", "must be a whole number of time_step_s")
        if not 0.0 <= self.camera_rate_hz <= 60.0:
            raise FieldError("camera_rate_hz", "must be in [0, 60] Hz")
        if self.camera_rate_hz > 0:
            per = 1.0 / self.camera_rate_hz / self.control_period_s
            if abs(per - round(per)) > 1e-6:
                raise FieldError("camera_rate_hz", "its period must be a whole number of control periods")
        lat = self.camera_latency_s / self.control_period_s
        if self.camera_latency_s < 0 or abs(lat - round(lat)) > 1e-6:
            raise FieldError("camera_latency_s", "must be a whole number (>= 0) of control_period_s")
        if self.camera_rate_hz > 0 and round(lat) >= self.controls_per_frame:
            raise FieldError("camera_latency_s", "must be shorter than the camera's frame period")
        if not 0.0 < self.truth_rate_hz <= 1.0 / self.control_period_s + 1e-9:
            raise FieldError("truth_rate_hz", "must be in (0, 1 / control_period_s]")
        if self.camera_renderer not in CAMERA_RENDERERS:
            raise FieldError("camera_renderer", f"must be one of {list(CAMERA_RENDERERS)}")
        if not 1 <= self.jpeg_quality <= 100:
            raise FieldError("jpeg_quality", "must be 1..100")
        if not 0.0 < self.fall_tilt_rad < math.pi / 2:
            raise FieldError("fall_tilt_rad", "must be in (0, pi/2)")

    @property
    def steps_per_control(self) -> int:
        return int(round(self.control_period_s / self.time_step_s))

    @property
    def controls_per_frame(self) -> int:
        return 0 if self.camera_rate_hz <= 0 else int(round(1.0 / self.camera_rate_hz / self.control_period_s))

    @property
    def camera_latency_periods(self) -> int:
        return int(round(self.camera_latency_s / self.control_period_s))

    @property
    def controls_per_truth(self) -> int:
        return max(1, int(round(1.0 / self.truth_rate_hz / self.control_period_s)))


def load_sim_config(path: str | Path | None = None, overrides=()) -> SimConfig:
    """The sim config: `path`, else deploy/sim.toml, else the defaults; then `overrides`
    (FIELD=VALUE). ConfigError naming the file and field."""
    if path:
        cfg = load_toml_dataclass(SimConfig, path)
    elif DEFAULT_CONFIG.exists():
        cfg = load_toml_dataclass(SimConfig, DEFAULT_CONFIG)
    else:
        cfg = SimConfig()
    return apply_overrides(cfg, list(overrides))
