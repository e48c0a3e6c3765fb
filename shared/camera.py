"""The robot's camera, described once: the camera file, its pinhole model and its mount on the body.

The camera file (TOML; `deploy/camera.toml` is the robot's) gives `width`, `height` (px),
`hfov_deg` (horizontal field of view), `mount_height_m` (optical centre above the floor with the
robot standing at its stance height) and `tilt_deg` (optical axis below the horizontal); these
five are required. Optional: `mount_x_m`, the camera's forward offset from the body centre (x in
B; default 0.0, the optical centre straight above the body centre). Other keys are ignored with
a warning, so a camera file written for another tool still works.

Every service takes its camera from here, loaded once from one file (`load_camera_file(path)`,
`default_camera()` for deploy/camera.toml) and passed on: the vision service (`CameraModel`:
pixels <-> floor), the sim (`drake_model.camera` puts Drake's RgbdSensor at `camera_pose_in_body`),
the planner (`sighting_in_body`: a detection -> a point in B), the dashboard (the frustum) and the
URDF's camera visual. Nothing else holds a camera number.

Intrinsics (exact for any camera file): square pixels, principal point at the image centre,
    fx = fy = (width / 2) / tan(hfov / 2),   cx = width / 2 - 0.5,   cy = height / 2 - 0.5,
in the pixel convention of OpenCV and Drake: integer (u, v) is the centre of column u, row v,
so pixel v covers rows [v - 0.5, v + 0.5) and the image's centre is (cx, cy).

Frames. B, the body: x forward, y left, z up, origin at the body centre. C, the camera frame
(Drake's, OpenCV's and Rerun's RDF): x right, y down, z along the optical axis. G, the camera's
ground frame: origin on the floor directly below the optical centre (the camera's "ground
point"), x forward (level, along the optical axis's heading), y left, z up; its axes are B's.
With t = tilt, the columns of R_GC (= R_BC) are
    x_C = (0, -1, 0),  y_C = (-sin t, 0, -cos t),  z_C = (cos t, 0, -sin t)
and the optical centre is at p_GC = (0, 0, h) and p_BC_B = (mount_x_m, 0, h - body height).
A pixel's ray in C is ((u - cx)/f, (v - cy)/f, 1); it meets the floor (z = 0) when it points
down, i.e. below the horizon row
    v_horizon = cy - f tan(t).
Forward distance X and lateral offset Y (left positive) of the floor point seen at (u, v), with
x = (u - cx)/f, y = (v - cy)/f:
    X = h (cos t - y sin t) / (sin t + y cos t),   Y = -h x / (sin t + y cos t).
A floor line of constant X images to one row (no roll), so the lowest row of an obstacle's blob
gives the forward distance of its nearest base edge.

Sightings. Vision reports an obstacle's forward ground distance X from the camera's ground point
and its bearing (left positive); its nearest base edge then lies at (mount_x_m + X, X tan(bearing))
in B, on the floor (`sighting_in_body`).
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from shared.config import ConfigError, FieldError, from_dict, read_toml, resolve_path
from shared.robot import Robot

log = logging.getLogger("camera")

DEFAULT_CAMERA_FILE = Path(__file__).resolve().parent.parent / "deploy" / "camera.toml"
REQUIRED_FIELDS = ("width", "height", "hfov_deg", "mount_height_m", "tilt_deg")
# A sighting's bearing is clipped to this (rad) before its tangent is taken: beyond it the
# lateral offset X tan(bearing) would blow up (80 deg, far outside any lens's field of view).
MAX_BEARING_RAD = 1.4


@dataclass(frozen=True)
class CameraFile:
    """The camera file's values (see the module docstring)."""

    width: int
    height: int
    hfov_deg: float
    mount_height_m: float
    tilt_deg: float
    mount_x_m: float = 0.0

    def __post_init__(self):
        if not 1 <= self.width <= 8192:
            raise FieldError("width", f"must be 1..8192 px, got {self.width}")
        if not 1 <= self.height <= 8192:
            raise FieldError("height", f"must be 1..8192 px, got {self.height}")
        if not 1.0 <= self.hfov_deg <= 170.0:
            raise FieldError("hfov_deg", f"must be 1..170 degrees, got {self.hfov_deg}")
        if not 0.0 < self.mount_height_m <= 10.0:
            raise FieldError("mount_height_m", f"must be in (0, 10] m, got {self.mount_height_m}")
        if not -89.0 <= self.tilt_deg <= 89.0:
            raise FieldError("tilt_deg", f"must be -89..89 degrees, got {self.tilt_deg}")
        if not -1.0 <= self.mount_x_m <= 1.0:
            raise FieldError("mount_x_m", f"must be in [-1, 1] m, got {self.mount_x_m}")


def load_camera_file(path: str | Path | None = None) -> CameraFile:
    """Load a camera file (None: deploy/camera.toml); raises ConfigError naming the file and field.

    The five geometry fields are required (a misspelt one is reported missing, never replaced by
    a default); other keys (a camera name, a frame rate, ...) are ignored with a warning.
    """
    p = DEFAULT_CAMERA_FILE if path is None else Path(path)
    table = read_toml(p)
    for name in REQUIRED_FIELDS:
        if name not in table:
            raise ConfigError(p, name, f"missing (a camera file needs {', '.join(REQUIRED_FIELDS)})")
    known = {f.name for f in fields(CameraFile)}
    extra = sorted(set(table) - known)
    if extra:
        log.warning("%s: ignoring unknown camera file keys: %s", p, ", ".join(extra))
    return from_dict(CameraFile, {k: v for k, v in table.items() if k in known}, p)


def camera_file_path(cli: str | None, configured: str = "", config_file: str | Path | None = None) -> Path:
    """Which camera file a service reads: `--camera` as given; else its config's `camera_file`
    (`shared.config.resolve_path`: relative to the config file's folder or the repository root);
    else deploy/camera.toml."""
    if cli:
        return Path(cli)
    if configured:
        return resolve_path(configured, config_file)
    return DEFAULT_CAMERA_FILE


CAMERA_ARGUMENT_HELP = "camera file (default: the config's camera_file, else deploy/camera.toml)"


def add_camera_argument(parser) -> None:
    """The `--camera FILE` option every service that takes the camera has (argparse)."""
    parser.add_argument("--camera", metavar="CAMERA.toml", default=None, help=CAMERA_ARGUMENT_HELP)


@functools.lru_cache(maxsize=1)
def default_camera() -> CameraFile:
    """The robot's camera: deploy/camera.toml (loaded once)."""
    return load_camera_file(DEFAULT_CAMERA_FILE)


def camera_pose_in_body(camera: CameraFile, robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """X_BC as (R_BC (3, 3), p_BC_B (3,)): the camera frame C in the body frame B.

    `mount_height_m` is above the floor with the robot standing at its stance height, so the
    optical centre is mount_height_m - body_height_m above B's origin."""
    t = math.radians(float(camera.tilt_deg))
    ct, st = math.cos(t), math.sin(t)
    R_BC = np.column_stack([[0.0, -1.0, 0.0],       # x_C: image right = -y_B
                            [-st, 0.0, -ct],        # y_C: image down
                            [ct, 0.0, -st]])        # z_C: the optical axis, tilted down
    p_BC_B = np.array([float(camera.mount_x_m), 0.0, float(camera.mount_height_m) - robot.stance.body_height_m])
    return R_BC, p_BC_B


def sighting_in_body(distance_m: float, bearing_rad: float, camera: CameraFile) -> np.ndarray:
    """(x, y) in B of the floor point at forward ground distance `distance_m` from the camera's
    ground point and bearing `bearing_rad` (left positive): an obstacle's nearest base edge."""
    x = float(distance_m)
    y = x * math.tan(float(np.clip(bearing_rad, -MAX_BEARING_RAD, MAX_BEARING_RAD)))
    return np.array([float(camera.mount_x_m) + x, y])


class CameraModel:
    """Pinhole intrinsics and the tilted mount of one camera file (see the module docstring)."""

    def __init__(self, cam: CameraFile):
        self.file = cam
        self.width, self.height = int(cam.width), int(cam.height)
        self.f = (self.width / 2.0) / math.tan(math.radians(cam.hfov_deg) / 2.0)
        self.cx = self.width / 2.0 - 0.5
        self.cy = self.height / 2.0 - 0.5
        self.h = float(cam.mount_height_m)
        self.tilt = math.radians(cam.tilt_deg)
        self._s, self._c = math.sin(self.tilt), math.cos(self.tilt)

    # -- intrinsics and extrinsics
    @property
    def K(self) -> np.ndarray:
        return np.array([[self.f, 0.0, self.cx], [0.0, self.f, self.cy], [0.0, 0.0, 1.0]])

    def focal_length_px(self, width_px: float | None = None) -> float:
        """The focal length (px) of this camera's image scaled to `width_px` wide (None: as is)."""
        return self.f if width_px is None else self.f * float(width_px) / self.width

    @property
    def R_GC(self) -> np.ndarray:
        s, c = self._s, self._c
        return np.array([[0.0, -s, c], [-1.0, 0.0, 0.0], [0.0, -c, -s]])

    @property
    def p_GC(self) -> np.ndarray:
        return np.array([0.0, 0.0, self.h])

    @property
    def vfov_rad(self) -> float:
        return 2.0 * math.atan((self.height / 2.0) / self.f)

    @property
    def v_horizon(self) -> float:
        """Image row (continuous) of the horizon; rows below it see the floor."""
        return self.cy - self.f * math.tan(self.tilt)

    @property
    def v_nadir(self) -> float:
        """Image row (continuous) of the vertical's vanishing point (column cx), far below the
        image for a camera tilted down (inf when level): every vertical line points at it."""
        return self.cy + self.f * self._c / self._s if self._s > 1e-12 else math.inf

    def vertical_slope(self, u, v):
        """du/dv (px per row) of the image of a vertical line through pixel (u, v): 0 in the
        middle column, about 0.2 at the sides of a 640 x 480 frame tilted down by 15 deg."""
        vn = self.v_nadir
        if not math.isfinite(vn):
            return np.zeros_like(np.asarray(u, dtype=float)) if np.ndim(u) else 0.0
        return (self.cx - np.asarray(u, dtype=float)) / (vn - np.asarray(v, dtype=float))

    # -- pixel -> floor
    def ground_point(self, u, v):
        """Floor point (X forward, Y left; m, in G) seen at pixel (u, v); NaN above the horizon."""
        u, v = np.broadcast_arrays(np.asarray(u, dtype=float), np.asarray(v, dtype=float))
        x = (u - self.cx) / self.f
        y = (v - self.cy) / self.f
        den = self._s + y * self._c
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(den > 1e-12, self.h / den, np.nan)
        return t * (self._c - y * self._s), -t * x

    def ground_point_of(self, u: float, v: float) -> tuple[float, float]:
        """`ground_point` of one pixel, in Python floats (the same arithmetic, without the arrays'
        overhead: the pipeline calls it a few times per blob)."""
        x = (float(u) - self.cx) / self.f
        y = (float(v) - self.cy) / self.f
        den = self._s + y * self._c
        t = self.h / den if den > 1e-12 else math.nan
        return t * (self._c - y * self._s), -t * x

    def distance_of_row(self, v) -> np.ndarray:
        """Forward floor distance X (m) of image row v (continuous); NaN at or above the horizon."""
        y = (np.asarray(v, dtype=float) - self.cy) / self.f
        den = self._s + y * self._c
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(den > 1e-12, self.h * (self._c - y * self._s) / den, np.nan)

    def row_of_distance(self, X) -> np.ndarray:
        """Image row (continuous) where the floor at forward distance X (m) appears."""
        X = np.asarray(X, dtype=float)
        # solve X (s + y c) = h (c - y s) for y
        y = (self.h * self._c - X * self._s) / (X * self._c + self.h * self._s)
        return self.cy + self.f * y

    # -- floor / 3D -> pixel
    def project(self, p_G) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points (..., 3) in G -> (u, v, depth z_C); depth <= 0 means behind the camera."""
        p = np.asarray(p_G, dtype=float)
        X, Y, Z = p[..., 0], p[..., 1], p[..., 2] - self.h
        xc = -Y
        yc = -self._s * X - self._c * Z
        zc = self._c * X - self._s * Z
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.cx + self.f * xc / zc, self.cy + self.f * yc / zc, zc

    def bearing_of_pixel(self, u, v):
        """Bearing (rad, left positive) of the floor point seen at (u, v): atan2(Y, X)."""
        X, Y = self.ground_point(u, v)
        return np.arctan2(Y, X)
