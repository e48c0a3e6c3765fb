"""The obstacle pipeline (the paper's section III, Fig. 7), fast, stage by stage; two methods.

    gray -> binarize (eq. 3) -> erosion, dilation -> Sobel edges -> fill the contours
         -> area of each blob -> the obstacle -> distance (two ways) and bearing

`method = "paper"` runs the stages as printed (below); `method = "robust"` (the default) keeps
them and their order and adds what a real floor and camera need (after the stages).

Stages, as `Pipeline.process` runs them on one frame (the paper's method):
  1. Gray: the frame's luma (BGR -> Y' with BT.601 weights, `cv2.COLOR_BGR2GRAY`; a mono8 frame
     or a grayscale JPEG decode is already that). See `colour` for eq. 1-2.
  2. Binarize, eq. 3: g = 0 where f >= T (floor), 255 otherwise (the darker obstacle). T is fixed
     (`threshold_mode = "fixed"`) or automatic: Otsu's threshold on the floor region's histogram
     (rows below the horizon; a 3x3-median-filtered half-resolution sample, so salt-and-pepper
     does not steer it), capped at `bright - max(min_contrast, noise_sigmas * sigma)`, where
     bright and sigma are the mean and spread of Otsu's bright (floor) class, or of the whole
     histogram when Otsu's two classes are less than `min_contrast` apart (then both are floor).
     The cap is the sanity check: on an empty floor Otsu splits the floor's own noise or
     texture, and the cap keeps T below all of it, so nothing is marked; an obstacle must be at
     least `min_contrast` gray levels (and `noise_sigmas` floor sigmas) darker than the floor.
     A bright class with under a fifth of the pixels is not the floor but something brighter
     (sky or a wall past the floor's end, a white line): it is set aside and Otsu run again.
  3. Erosion then dilation (kernel sizes `erode_px`, `dilate_px`): removes the binary image's
     salt-and-pepper noise (an opening when the sizes are equal).
  4. Sobel edges of the cleaned mask (3x3, x and y): the blob outlines, kept on the mask's side of
     each boundary, so a filled outline is exactly the blob (with its holes closed).
  5. Fill the contours: every outer contour of the edge image, filled.
  6. Area of each blob (pixels of its filled contour); blobs smaller than the minimum area, or
     whose lowest row is not below the horizon (not standing on the floor), or outside the
     walking corridor (`corridor_half_width_m`, `roi`), or farther than `max_range_m`, are not
     obstacles. Of the rest, the obstacle is the one nearest the robot (largest lowest row =
     smallest ground distance; `select = "nearest"`, the default) or the largest (`select =
     "largest"`, the paper's rule for a single obstacle).
  7. Distance, two ways: (a) ground geometry: the lower edge of the blob's lowest row, through the
     tilted pinhole (`shared.camera`), is the forward distance from the camera's ground point to
     the obstacle's nearest base edge; (b) the paper's area proportion, area ~ k / d^2, once
     calibrated (`calibration`), else None. Bearing (left positive) = atan2(Y, X) of the floor
     point under the middle of the blob's base (its lowest `base_band_px` rows), i.e. the
     direction of the middle of the nearest base edge; `width_m` is that base's lateral extent.

The robust method, the same stages with these additions (each one a config field; 0 or false
turns it off; `services.vision.realistic ablation` measures what each buys):
  2. eq. 3 against a floor model: T(u, v) = t * B(u, v), B the floor's brightness learned from
     the frame (a smooth surface over the image and the floor distance, robust to obstacles and
     shadows; `floor`), t from `floor_contrast`, the floor's texture and the pixel noise; only
     the floor rows nearer than `max_range_m` are binarized (Otsu and `threshold_mode` are the
     paper method's);
  3. after the erosion and dilation, a line filter: each band of rows opened by a kernel one
     pixel wider than a line `line_width_m` wide on the floor there (`plausible`): grout, seams
     and grain go, obstacles keep their outline;
  6. checks that the blob is a box standing on the floor (`plausible.Checks`): as tall as a box
     `min_height_m` high at its base (`min_height_m`), and its base a step of at most
     `max_edge_px` (the far side, sharper still, for a blob cut by the image's last row: the
     robot's own shadow has that row for a base); rejected blobs are listed in
     `Detection.rejected` with the reason;
     and that its left or right side follows a vertical line (`vertical_sides`: a box's outline
     there is its vertical edges; a dark patch between two seams, a plank in shadow, leans);
  2'. hysteresis (`hysteresis`): a blob that may be a piece (the pixels just outside its bounding
     box are darker than a looser T) grows into what is darker than T plus that share of (B - T)
     and about as dark as itself, opened as stage 3 opens there, within a window around it; a
     low-contrast box cut in pieces by T is measured whole (`Pipeline._grow`);
  7. the base's columns from its densest rows (ragged by blur), extended along the line through
     their lowest pixels (a grout line under the base), and the base edge measured at half
     contrast between rows (`refine_base`).
  The vision service adds temporal confirmation with ego-motion over frames (`temporal`).

Speed (`hexapod bench`'s `vision_frame_ms`): uint8 throughout, the threshold from a quarter of the floor's pixels
(paper) or the floor model from 1/8 cells (robust), and stages 4-6 only on the bounding
rectangle of what survived stage 3 (each blob filled in its own bounding box); see `naive` for
the literal paper version it is measured against. The robust method converts, binarizes and
cleans only the rows it reads (from the floor model's first row, and from `max_range_m`'s row
less the morphology's reach), which gives the same result as the whole frame.

Coordinates: pixel (u, v) = column, row, integer at pixel centres (see `shared.camera`);
`bbox` = (x, y, w, h) in pixels; `centroid` = (u, v).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np

from shared.camera import CameraFile, CameraModel
from shared.config import FieldError
from shared.frames import FrameError  # noqa: F401 - raised here, imported from here by callers


@dataclass(frozen=True)
class PipelineConfig:
    """Settings of each stage (the `[pipeline]` table of the vision config)."""

    method: Literal["robust", "paper"] = "robust"   # "paper": stages 1-7 as printed, nothing added
    threshold_mode: Literal["otsu", "fixed"] = "otsu"
    threshold: int = 100                 # eq. 3's T in "fixed" mode (gray levels 1..255)
    min_contrast: float = 30.0           # an obstacle is at least this much darker than the floor
    noise_sigmas: float = 4.0            # ... and this many floor-noise sigmas darker
    erode_px: int = 3                    # erosion kernel (square, px); 0 or 1 = no erosion
    dilate_px: int = 3                   # dilation kernel (square, px); 0 or 1 = no dilation
    min_area_px: int = 25                # a blob smaller than max(min_area_px, min_area_frac *
    min_area_frac: float = 0.0002        #   width * height) is noise, not an obstacle
    roi: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 1.0)   # u0, v0, u1, v1 (fractions)
    corridor_half_width_m: float = 0.0   # walking corridor |Y| <= this at the base; 0 = whole image
    max_range_m: float = 2.5             # ignore blobs whose base is farther (m); 0 = no limit
    select: Literal["nearest", "largest"] = "nearest"
    horizon_margin_px: float = 1.0       # a blob's base must be this far below the horizon
    base_band_px: int = 1                # rows at the bottom of a blob that make its base
    # ---- the robust method's additions (module docstring); each 0 / False turns one off
    floor_degree: int = 3                # floor model: polynomial degree (0 = one level for the whole floor)
    floor_contrast: float = 0.25         # an obstacle is this share darker than the floor model around it
    floor_sigmas: float = 3.0            # ... and this many floor-texture sigmas
    pixel_noise_sigmas: float = 2.5      # ... and this many pixel-noise sigmas
    line_width_m: float = 0.015          # dark structures thinner than this on the floor are floor (0 = off)
    min_height_m: float = 0.04           # a blob must be as tall as a box this high at its base (0 = off)
    max_edge_px: float = 9.0             # a blob's base (its far side if cut) must be a step this sharp (0 = off)
    refine_base: bool = True             # the base edge at half contrast, to a fraction of a pixel
    vertical_sides: bool = True          # a blob's left or right side must follow a vertical line (a box's edge)
    hysteresis: float = 0.5              # a blob grows into what is darker than T + this share of (B - T) (0 = off)

    def __post_init__(self):
        if not 1 <= self.threshold <= 255:
            raise FieldError("threshold", f"must be 1..255, got {self.threshold}")
        if self.min_contrast < 0 or self.noise_sigmas < 0:
            raise FieldError("min_contrast", "min_contrast and noise_sigmas must be >= 0")
        for name in ("erode_px", "dilate_px"):
            if not 0 <= getattr(self, name) <= 31:
                raise FieldError(name, f"must be 0..31 px, got {getattr(self, name)}")
        if self.min_area_px < 1 or not 0.0 <= self.min_area_frac < 1.0:
            raise FieldError("min_area_px", "min_area_px must be >= 1 and min_area_frac in [0, 1)")
        u0, v0, u1, v1 = self.roi
        if not (0.0 <= u0 < u1 <= 1.0 and 0.0 <= v0 < v1 <= 1.0):
            raise FieldError("roi", f"must be [u0, v0, u1, v1] fractions with u0 < u1, v0 < v1, got {self.roi}")
        if self.corridor_half_width_m < 0 or self.max_range_m < 0:
            raise FieldError("corridor_half_width_m", "corridor_half_width_m and max_range_m must be >= 0")
        if self.base_band_px < 1:
            raise FieldError("base_band_px", "must be >= 1")
        if not 0 <= self.floor_degree <= 5:
            raise FieldError("floor_degree", f"must be 0..5, got {self.floor_degree}")
        if not 0.0 <= self.hysteresis < 1.0:
            raise FieldError("hysteresis", f"must be in [0, 1), got {self.hysteresis}")
        if not 0.0 <= self.floor_contrast < 0.6:
            raise FieldError("floor_contrast", f"must be in [0, 0.6), got {self.floor_contrast}")
        for name in ("floor_sigmas", "pixel_noise_sigmas", "line_width_m", "min_height_m", "max_edge_px"):
            if not getattr(self, name) >= 0.0:
                raise FieldError(name, f"must be >= 0, got {getattr(self, name)}")


NECK_WIDTH_M = 0.05        # a leg's shadow is narrower than this on the floor (`_unneck`)
NECK_MAX_PX = 81           # ... its kernel at most this wide (px)
GROW_SIDE = (4, 12)       # hysteresis: the window reaches this many times a blob's size to each side (the
                          # second when the first was too small)
GROW_MIN_PX = 48          # ... and at least this far
GROW_BELOW_PX = 12        # ... and this far below its base (a box's base is its lowest row already)
GROW_QUANTILE = 0.9       # ... and into nothing lighter than this quantile of the blob's own brightness (a share of B)
GROW_LIKE = 0.15          # ... plus this share of B
GROW_TRIGGER = 0.3        # a blob grows when this share of one side of its bounding box is darker than the looser T
GROW_BASE_PX = 1.5        # a piece's base is at most the box's: a grown blob's base this far above it is not the box


def _looser(t: np.ndarray, share: float) -> np.ndarray:
    """Hysteresis's ratio: `share` of the way from eq. 3's t to the floor model (1)."""
    return t + share * (1.0 - t)


@dataclass
class Blob:
    """One filled contour and what it tells about the obstacle."""

    area_px: int
    bbox: tuple[int, int, int, int]          # x, y, w, h (px)
    centroid: tuple[float, float]            # u, v (px)
    base_v: int                              # lowest row
    base_u: tuple[int, int]                  # first and last column of its base band
    distance_m: float                        # forward ground distance to the nearest base edge
    lateral_m: float                         # Y (left) of the base's middle
    bearing_rad: float                       # atan2(lateral, distance), left positive
    width_m: float                           # lateral extent of the base
    base_cut: bool                           # the base is on the image's last row (maybe nearer)
    contour: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 2), np.int32))
    v_edge: float = 0.0                      # image row of the base edge (continuous; the distance's row)
    edge_px: float | None = None             # robust method: width of the step at its base (far side if cut)
    side_px: float | None = None             # robust method: width of the step across its sides (the sharper)
    height_m: float | None = None            # robust method: height of a box at the base that tall
    rejected: str = ""                       # robust method: why it is not an obstacle ("" = it is)


@dataclass
class Stages:
    """Every stage's full-size image (uint8), for the dashboard and `detect --stages`."""

    gray: np.ndarray
    binary: np.ndarray
    mask: np.ndarray       # after erosion and dilation
    edges: np.ndarray
    filled: np.ndarray     # every candidate blob filled (robust method: the rejected ones too)
    floor: np.ndarray | None = None   # robust method: the floor model B (gray levels)


@dataclass
class Detection:
    obstacle: bool
    blob: Blob | None
    blobs: list[Blob]                       # every blob that counts as an obstacle, nearest first
    threshold: int | None                   # eq. 3's T used (None: no threshold below the floor)
    floor_level: float | None = None        # mean gray of the floor class (auto mode)
    distance_area_m: float | None = None
    stages: Stages | None = None
    rejected: list[Blob] = field(default_factory=list)   # robust method: blobs the checks turned down
    threshold_ratio: float | None = None    # robust method: eq. 3's T as a share of the floor model

    @property
    def n_blobs(self) -> int:
        return len(self.blobs)

    def to_json(self, image: str) -> dict:
        """The JSON object of one image (`hexapod vision detect --json`, the fields of vision/obstacle and a few more)."""
        b = self.blob
        return {
            "image": image,
            "obstacle": bool(self.obstacle),
            "area_px": int(b.area_px) if b else 0,
            "bbox": [int(x) for x in b.bbox] if b else None,
            "centroid": [round(float(c), 2) for c in b.centroid] if b else None,
            "bearing_rad": round(float(b.bearing_rad), 5) if b else None,
            "distance_m": round(float(b.distance_m), 5) if b else None,
            "distance_area_m": (round(float(self.distance_area_m), 5)
                                if b and self.distance_area_m is not None else None),
            "distance_source": "ground",
            "width_m": round(float(b.width_m), 5) if b else None,
            "base_cut": bool(b.base_cut) if b else None,
            "n_blobs": self.n_blobs,
            "threshold": self.threshold,
            "threshold_ratio": None if self.threshold_ratio is None else round(float(self.threshold_ratio), 4),
            "rejected": [{"bbox": [int(x) for x in r.bbox], "why": r.rejected} for r in self.rejected],
        }


# ------------------------------------------------------------------ shared helpers

def otsu(hist: np.ndarray) -> tuple[int, float, float, float, float]:
    """Otsu's split of a 256-bin histogram: (k, dark mean, bright mean, bright std, bright share).

    The dark class is levels 0..k, the bright class k+1..255 (eq. 3 with T = k + 1). When the
    scores have a plateau (empty bins between two modes), k is the plateau's middle, so T sits
    half-way between the lightest dark level and the darkest bright one, not at either.
    """
    h = np.asarray(hist, dtype=np.float64).ravel()
    total = h.sum()
    levels = np.arange(256, dtype=np.float64)
    if total <= 0:
        return 0, 0.0, 0.0, 0.0, 0.0
    p = h / total
    w0 = np.cumsum(p)
    m = np.cumsum(p * levels)
    mt = m[-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (mt * w0 - m) ** 2 / (w0 * (1.0 - w0))
    between[~np.isfinite(between)] = -1.0
    between[-1] = -1.0
    k = int(np.argmax(between))
    best = between[k]
    end = k
    while end + 1 < 255 and between[end + 1] >= best - 1e-9 * max(best, 1.0):
        end += 1
    k = (k + end) // 2
    w_dark = w0[k]
    if w_dark <= 0.0 or w_dark >= 1.0 - 1e-12:        # one level only: everything is one class
        mean = float(mt)
        var = float(np.sum(p * (levels - mean) ** 2))
        return 255, mean, mean, math.sqrt(var), 1.0
    dark = m[k] / w_dark
    bright = (mt - m[k]) / (1.0 - w_dark)
    pb = p[k + 1:]
    var_b = float(np.sum(pb * (levels[k + 1:] - bright) ** 2) / (1.0 - w_dark))
    return k, float(dark), float(bright), math.sqrt(max(var_b, 0.0)), float(1.0 - w_dark)


MIN_FLOOR_SHARE = 0.2      # Otsu's bright class smaller than this is not the floor (sky, a white line)


def floor_statistics(hist: np.ndarray, min_contrast: float) -> tuple[int | None, float, float] | None:
    """(Otsu's T or None, floor mean, floor std) of a histogram of the floor rows.

    The floor is Otsu's bright class when the split is a real one (classes at least
    `min_contrast` apart); a bright class under MIN_FLOOR_SHARE of the pixels is something
    brighter than the floor (sky or a wall seen past the floor's end, a white line), so it is
    set aside and the rest split again. When the classes are closer than `min_contrast`, Otsu
    has split the floor's own noise or texture: the whole histogram is the floor (T None).
    """
    h = np.asarray(hist, dtype=np.float64).ravel().copy()
    levels = np.arange(256, dtype=np.float64)
    for _ in range(3):
        n = h.sum()
        if n <= 0:
            return None
        k, dark, bright, sigma, share = otsu(h)
        if bright - dark < min_contrast or k >= 255:
            mean = float(np.sum(h * levels) / n)
            return None, mean, math.sqrt(max(float(np.sum(h * (levels - mean) ** 2) / n), 0.0))
        if share >= MIN_FLOOR_SHARE:
            return k + 1, bright, sigma
        h[k + 1:] = 0.0                       # a small bright class: not the floor
    return None


def auto_threshold(hist: np.ndarray, min_contrast: float, noise_sigmas: float) -> tuple[int | None, float | None]:
    """Eq. 3's T from a histogram of the floor rows (module docstring): Otsu's T, capped at
    `floor - max(min_contrast, noise_sigmas * sigma)`. Returns (T, floor level); T is None when
    no gray level lies that far below the floor.
    """
    stats = floor_statistics(hist, min_contrast)
    if stats is None:
        return None, None
    t_otsu, floor, sigma = stats
    cap = floor - max(min_contrast, noise_sigmas * sigma)
    t = cap if t_otsu is None else min(float(t_otsu), cap)
    T = int(math.floor(t))
    if T < 1:
        return None, floor
    return min(T, 255), floor


def to_gray(image, width: int, height: int, first_row: int = 0) -> np.ndarray:
    """Check a decoded frame's size and type and return its gray image (uint8, H x W). A colour
    frame's rows above `first_row` are not converted (left 0: for a caller that reads none of them)."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise FrameError(f"frame is not an 8-bit image (got {type(image).__name__}"
                         f"{'' if not isinstance(image, np.ndarray) else ' of ' + str(image.dtype)})")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[..., 0]
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (3, 4)):
        raise FrameError(f"frame has shape {image.shape}, expected H x W or H x W x 3")
    h, w = image.shape[:2]
    if (w, h) != (width, height):
        raise FrameError(f"frame is {w}x{h}, the camera file says {width}x{height}")
    if image.ndim == 2:
        return image
    code = cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
    if first_row <= 0:
        return cv2.cvtColor(image, code)
    gray = np.zeros((h, w), np.uint8)
    cv2.cvtColor(image[first_row:], code, dst=gray[first_row:])
    return gray


def kernel(size: int) -> np.ndarray | None:
    return cv2.getStructuringElement(cv2.MORPH_RECT, (size, size)) if size > 1 else None


class Geometry:
    """What a blob's pixels say on the floor: shared by the fast and the naive pipeline."""

    def __init__(self, model: CameraModel, cfg: PipelineConfig):
        self.model, self.cfg = model, cfg
        W, H = model.width, model.height
        u0, v0, u1, v1 = cfg.roi
        self.roi = (int(round(u0 * W)), int(round(v0 * H)), max(int(round(u1 * W)), int(round(u0 * W)) + 1),
                    max(int(round(v1 * H)), int(round(v0 * H)) + 1))
        self.min_area = max(cfg.min_area_px, int(math.ceil(cfg.min_area_frac * W * H)))
        # floor rows of the ROI: below the horizon (the threshold's histogram comes from these)
        first_floor = int(math.ceil(model.v_horizon + cfg.horizon_margin_px))
        self.floor_v0 = min(max(self.roi[1], first_floor), self.roi[3])

    def blob(self, area: int, bbox, centroid, band_cols: np.ndarray, contour,
             v_edge: float | None = None) -> Blob | None:
        """A Blob from its measurements, or None when it is not an obstacle on the floor.
        `v_edge`: the base edge's row if measured (robust method), else the lower edge of the
        blob's lowest row."""
        m, cfg = self.model, self.cfg
        if area < self.min_area:
            return None
        x, y, w, h = (int(a) for a in bbox)
        base_v = y + h - 1
        if v_edge is None:
            v_edge = base_v + 0.5                          # the lower edge of the lowest row
        if v_edge <= m.v_horizon + cfg.horizon_margin_px:
            return None                                     # not standing on the floor
        u_lo, u_hi = int(band_cols.min()), int(band_cols.max())
        distance, lateral = m.ground_point_of(0.5 * (u_lo + u_hi), v_edge)
        if not math.isfinite(distance):
            return None
        y_left = m.ground_point_of(u_lo - 0.5, v_edge)[1]
        y_right = m.ground_point_of(u_hi + 0.5, v_edge)[1]
        if cfg.corridor_half_width_m > 0 and (y_right > cfg.corridor_half_width_m
                                              or y_left < -cfg.corridor_half_width_m):
            return None
        if cfg.max_range_m > 0 and distance > cfg.max_range_m:
            return None
        return Blob(area_px=int(area), bbox=(x, y, w, h), centroid=(float(centroid[0]), float(centroid[1])),
                    base_v=base_v, base_u=(u_lo, u_hi), distance_m=distance, lateral_m=lateral,
                    bearing_rad=math.atan2(lateral, distance), width_m=abs(y_left - y_right),
                    base_cut=base_v >= m.height - 1, contour=contour, v_edge=float(v_edge))

    def order(self, blobs: list[Blob]) -> list[Blob]:
        if self.cfg.select == "largest":
            return sorted(blobs, key=lambda b: (-b.area_px, b.distance_m))
        return sorted(blobs, key=lambda b: (b.distance_m, -b.area_px))


# ------------------------------------------------------------------ the pipeline

class Pipeline:
    """The fast pipeline for one camera file and config; `process(frame)` -> Detection."""

    def __init__(self, camera: CameraFile | CameraModel, cfg: PipelineConfig | None = None, area_model=None):
        self.model = camera if isinstance(camera, CameraModel) else CameraModel(camera)
        self.cfg = cfg or PipelineConfig()
        self.area_model = area_model
        self.geo = Geometry(self.model, self.cfg)
        self._k_erode = kernel(self.cfg.erode_px)
        self._k_dilate = kernel(self.cfg.dilate_px)
        self.robust = self.cfg.method == "robust"
        if self.robust:
            from services.vision.floor import FloorModel
            from services.vision.plausible import Checks, line_bands, open_bands

            self._open_bands = open_bands

            c = self.cfg
            self.floor = FloorModel(self.model, degree=c.floor_degree, contrast=c.floor_contrast,
                                    sigmas=c.floor_sigmas, noise_sigmas=c.pixel_noise_sigmas,
                                    first_row=self.geo.floor_v0, last_row=self.geo.roi[3],
                                    fit_range_m=(c.max_range_m if c.max_range_m > 0 else 5.0) + 1.0,
                                    t_first_row=self._first_row(c))
            self.checks = Checks(self.model, c)
            self.first_row = self._first_row(c)
            # Speed: the rows above first_row are not binarized, so stages 2-6 run on the ROI's
            # rows from work_v0 down only. After the erosion and dilation nothing lies higher than
            # the dilation's reach above first_row, and the line filter's closing looks 2 rows
            # higher still: from work_v0 the result is the same as on the whole ROI.
            self.work_v0 = max(self.first_row - c.erode_px - c.dilate_px - 3, self.geo.roi[1])
            # the first row of the frame the robust method reads (stage 1 converts from there):
            # the floor model's, stages 2-6's (the blob checks read from a blob's top row down)
            self.gray_v0 = min(self.floor.first_row_read, self.work_v0)
            # stage 3: the paper's erosion and dilation, then the line filter's wider openings
            # (the bands' rows from work_v0's: a band above it sees no pixel)
            shift = self.work_v0 - self.geo.roi[1]
            self.bands = [(max(a - shift, 0), b - shift, k)
                          for a, b, k in line_bands(self.model, c.line_width_m, self.geo.roi, min(c.erode_px, c.dilate_px))
                          if b > shift]
            # the robot's shadow and a box its leg's shadow touches: one blob cut by the last row,
            # the box its upper end; opened at a leg's width, the box comes apart (`_unneck`)
            self.neck_bands = [(max(a - shift, 0), b - shift, k)
                               for a, b, k in line_bands(self.model, NECK_WIDTH_M, self.geo.roi, 1, NECK_MAX_PX)
                               if b > shift]

    def _first_row(self, c: PipelineConfig) -> int:
        """The first row the robust method binarizes: the floor, nearer than max_range_m."""
        far = self.model.row_of_distance(c.max_range_m) if c.max_range_m > 0 else -math.inf
        return int(min(max(self.geo.floor_v0, math.floor(float(far))), self.geo.roi[3]))

    @property
    def size(self) -> tuple[int, int]:
        return self.model.width, self.model.height

    def threshold_of(self, g_roi: np.ndarray) -> tuple[int | None, float | None]:
        """Eq. 3's T for this frame (fixed, or automatic from the floor rows of the ROI)."""
        cfg = self.cfg
        if cfg.threshold_mode == "fixed":
            return cfg.threshold, None
        floor = g_roi[self.geo.floor_v0 - self.geo.roi[1]:]
        if floor.shape[0] < 2 or floor.shape[1] < 2:
            return None, None
        sample = cv2.medianBlur(np.ascontiguousarray(floor[::2, ::2]), 3)
        hist = cv2.calcHist([sample], [0], None, [256], [0, 256])
        return auto_threshold(hist, cfg.min_contrast, cfg.noise_sigmas)

    def process(self, image: np.ndarray, keep_stages: bool = False) -> Detection:
        """Run every stage on one decoded frame (BGR or gray uint8). Raises FrameError."""
        W, H = self.size
        if self.robust:                                                        # 1. gray (robust method: the
            # rows it reads, unless the stages are shown)
            return self._process_robust(to_gray(image, W, H, 0 if keep_stages else self.gray_v0), keep_stages)
        gray = to_gray(image, W, H)                                            # 1. gray
        u0, v0, u1, v1 = self.geo.roi
        g = gray[v0:v1, u0:u1]
        T, floor_level = self.threshold_of(g)
        stages = self._empty_stages(gray) if keep_stages else None
        if T is None:
            return Detection(False, None, [], None, floor_level, None, stages)
        _, binary = cv2.threshold(g, T - 1, 255, cv2.THRESH_BINARY_INV)        # 2. eq. 3: f < T -> 255
        mask = self._erode_dilate(binary)                                      # 3. erosion, dilation
        if stages is not None:
            stages.binary[v0:v1, u0:u1] = binary
            stages.mask[v0:v1, u0:u1] = mask
        blobs = [b for b in self._blobs(gray, mask, stages, None, (u0, v0)) if b is not None]
        return self._result(blobs, [], T, floor_level, stages, None)

    # -- the stages the two methods share
    @staticmethod
    def _empty_stages(gray: np.ndarray) -> Stages:
        zeros = np.zeros_like(gray)
        return Stages(gray=gray, binary=zeros, mask=zeros.copy(), edges=zeros.copy(), filled=zeros.copy())

    def _erode_dilate(self, binary: np.ndarray) -> np.ndarray:
        mask = binary
        if self._k_erode is not None:
            mask = cv2.erode(mask, self._k_erode)
        if self._k_dilate is not None:
            mask = cv2.dilate(mask, self._k_dilate)
        return mask

    def _blobs(self, gray: np.ndarray, mask: np.ndarray, stages: Stages | None, fit,
               origin: tuple[int, int], within: tuple[int, int, int, int] | None = None) -> list[Blob | None]:
        """Stages 4-6 on the cleaned mask (its pixel (0, 0) is the image's `origin`, u, v): Sobel,
        fill, area; each blob measured (robust: checked); None for a blob that is not on the floor
        (too small, above the horizon, ...). `within`: a rectangle of the mask outside which it
        has no pixel (its bounding rectangle is looked for there only), None: the whole mask."""
        u0, v0 = origin
        if within is None:
            x, y, w, h = cv2.boundingRect(mask)
        elif within[2] == 0 or within[3] == 0:
            return []
        else:
            x, y, w, h = cv2.boundingRect(mask[within[1]:within[1] + within[3], within[0]:within[0] + within[2]])
            x, y = x + within[0], y + within[1]
        if w == 0 or h == 0:
            return []
        # stages 4-6 on the bounding rectangle of the cleaned mask, one pixel of margin
        rx0, ry0 = max(x - 1, 0), max(y - 1, 0)
        rx1, ry1 = min(x + w + 1, mask.shape[1]), min(y + h + 1, mask.shape[0])
        r = mask[ry0:ry1, rx0:rx1]
        gx = cv2.Sobel(r, cv2.CV_16S, 1, 0, ksize=3, borderType=cv2.BORDER_CONSTANT)   # 4. Sobel
        gy = cv2.Sobel(r, cv2.CV_16S, 0, 1, ksize=3, borderType=cv2.BORDER_CONSTANT)
        grad = cv2.add(cv2.convertScaleAbs(gx), cv2.convertScaleAbs(gy))
        edges = cv2.bitwise_and(r, cv2.compare(grad, 0, cv2.CMP_GT))
        ox, oy = u0 + rx0, v0 + ry0                                            # ROI -> image offset
        contours, _ = cv2.findContours(edges, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE, offset=(ox, oy))
        if stages is not None:
            stages.edges[oy:oy + edges.shape[0], ox:ox + edges.shape[1]] = edges
            cv2.drawContours(stages.filled, contours, -1, 255, cv2.FILLED)
        out: list[Blob | None] = []
        band = self.cfg.base_band_px
        for c in contours:                                                     # 5.-6. fill, area
            bx, by, bw, bh = cv2.boundingRect(c)
            if bw * bh < self.geo.min_area:
                continue
            local = np.zeros((bh, bw), np.uint8)
            cv2.drawContours(local, [c], -1, 255, cv2.FILLED, offset=(-bx, -by))
            mom = cv2.moments(local, binaryImage=True)
            area = int(round(mom["m00"]))
            if area < self.geo.min_area:
                continue
            centroid = (bx + mom["m10"] / mom["m00"], by + mom["m01"] / mom["m00"])
            if fit is None:
                cols = np.flatnonzero(local[max(bh - band, 0):].any(axis=0)) + bx   # the base band's columns
                out.append(self.geo.blob(area, (bx, by, bw, bh), centroid, cols, c))
            else:                                   # (the checks find the base's columns their own way)
                out.append(self.checks.blob(self.geo, gray, fit, local, area, (bx, by, bw, bh), centroid, c,
                                            self.first_row))
        return out

    def _result(self, blobs: list[Blob], rejected: list[Blob], T, floor_level, stages, ratio) -> Detection:
        blobs = self.geo.order(blobs)                                          # 7. the obstacle
        best = blobs[0] if blobs else None
        d_area = self.area_model.distance(best.area_px) if (best and self.area_model is not None) else None
        return Detection(best is not None, best, blobs, T, floor_level, d_area, stages, rejected, ratio)

    # -- the robust method
    def _process_robust(self, gray: np.ndarray, keep_stages: bool) -> Detection:
        """Stages 2-7 with the floor model's local T, the line filter and the blob checks."""
        u0, _, u1, v1 = self.geo.roi
        w0, f0 = self.work_v0, self.first_row                                  # (see __init__)
        stages = self._empty_stages(gray) if keep_stages else None
        fit = self.floor.fit(gray)                                             # 2a. the floor model
        if fit is None:
            return Detection(False, None, [], None, None, None, stages)
        binary = np.zeros((v1 - w0, u1 - u0), np.uint8)                       # 2. eq. 3, T = t * B(u, v),
        t0 = fit.threshold_v0                                                  # on the floor rows in range only
        if f0 < v1:
            cv2.compare(gray[f0:v1, u0:u1], fit.threshold[f0 - t0:v1 - t0, u0:u1], cv2.CMP_LT, dst=binary[f0 - w0:])
        mask, within = self._open_bands(self._erode_dilate(binary), self.bands)   # 3. erosion, dilation; lines
        T_mid = fit.threshold_at(self.model.width // 2,
                                 min(max(int(self.model.row_of_distance(1.0)), 0), self.model.height - 1))
        if stages is not None:
            stages.binary[w0:v1, u0:u1] = binary
            stages.mask[w0:v1, u0:u1] = mask
            stages.floor = cv2.resize(np.clip(fit.model_q, 0, 255).astype(np.uint8),
                                      (self.model.width, self.model.height), interpolation=cv2.INTER_LINEAR)
        found = [b for b in self._blobs(gray, mask, stages, fit, (u0, w0), within) if b is not None]
        if self.cfg.min_height_m > 0 and any(b.base_cut and b.rejected for b in found):
            found = self._unneck(gray, fit, found, (u0, w0), mask.shape)
        if self.cfg.hysteresis > 0 and found:
            found = self._grow(gray, fit, mask, found, stages)                # 2'. hysteresis
        blobs = [b for b in found if not b.rejected]
        rejected = [b for b in found if b.rejected]
        return self._result(blobs, rejected, T_mid, fit.level, stages, fit.ratio)

    def _unneck(self, gray: np.ndarray, fit, found: list[Blob], origin: tuple[int, int], shape) -> list[Blob]:
        """A box that a leg's shadow touches is one blob with the robot's own shadow, cut by the
        last row and rejected as that shadow: each such blob is opened at a leg shadow's width
        (NECK_WIDTH_M on the floor, per band of rows; at half resolution, speed), and its parts not
        cut by the last row are checked as blobs of their own (the shadow's own part stays rejected)."""
        u0, w0 = origin
        out = []
        for b in found:
            out.append(b)
            if not (b.base_cut and b.rejected):
                continue
            bx, by, bw, bh = b.bbox
            local = np.zeros((bh + bh % 2, bw + bw % 2), np.uint8)
            cv2.drawContours(local, [b.contour], -1, 255, cv2.FILLED, offset=(-bx, -by))
            half = np.ascontiguousarray(local[::2, ::2])
            opened = np.zeros_like(half)
            r0 = by - w0                                     # the blob's first row in work rows
            for a, e, k in self.neck_bands:
                ha, he = max((a - r0) // 2, 0), min((e - r0 + 1) // 2, half.shape[0])
                if he <= ha:
                    continue
                k2 = max((k // 2) | 1, 3)
                s0, s1 = max(ha - k2, 0), min(he + k2, half.shape[0])
                o = cv2.morphologyEx(half[s0:s1], cv2.MORPH_OPEN, kernel(k2), borderType=cv2.BORDER_CONSTANT,
                                     borderValue=0)
                opened[ha:he] = o[ha - s0:he - s0]
            # (its parts on the last row are the shadow: only the others are measured)
            n, lab = cv2.connectedComponents(opened, connectivity=8)
            if n <= 1:
                continue
            keep = np.ones(n, bool)
            keep[0] = False
            keep[lab[(bh - 1) // 2]] = False                      # (the half row of the blob's last row)
            if not keep.any():
                continue
            opened = np.where(keep[lab], opened, 0).astype(np.uint8)
            full = cv2.resize(opened, (local.shape[1], local.shape[0]), interpolation=cv2.INTER_NEAREST) & local
            m = np.zeros(shape, np.uint8)
            m[r0:r0 + bh, bx - u0:bx - u0 + bw] = full[:bh, :bw]
            out.extend(p for p in self._blobs(gray, m, None, fit, origin, (bx - u0, r0, bw, bh))
                       if p is not None and not p.base_cut and not p.rejected)
        return out

    def _line_kernel(self, v: int) -> int:
        """Stage 3's opening kernel (px) at image row v (the line filter's band there)."""
        r = v - self.work_v0
        for a, b, k in self.bands:
            if a <= r < b:
                return k
        return max(self.cfg.erode_px, self.cfg.dilate_px, 1)

    def _grow(self, gray: np.ndarray, fit, mask: np.ndarray, found: list[Blob], stages: Stages | None) -> list[Blob]:
        """Hysteresis: a box of low contrast (a light box, a dim corner, a colour of little
        luma) lies about at eq. 3's T, and T cuts it into pieces (its outline, or a face) whose
        base and middle are not the box's. Each blob that is an obstacle, or only too flat (a
        piece), grows into the pixels around it darker than a looser T (`hysteresis` of the way
        from T to the floor model B), opened as stage 3 opens at its base (lines stay out), and
        is measured and checked again. The growth is kept when it stays inside a window of a few
        times the blob's size (GROW_*: what leaks to the window's edge is floor or shadow, not
        the box) and the grown blob passes the checks; the pieces it takes in go."""
        share = self.cfg.hysteresis
        out: list[Blob] = []
        taken: list[tuple[int, int, np.ndarray]] = []                   # (x0, y0, region) of each growth
        order = sorted(found, key=lambda b: -b.area_px)
        for b in order:
            cu, cv = int(b.centroid[0]), int(b.centroid[1])
            if any(0 <= cv - y0 < r.shape[0] and 0 <= cu - x0 < r.shape[1] and r[cv - y0, cu - x0]
                   for x0, y0, r in taken):
                continue                                                # a piece of a grown blob
            if b.rejected and not b.rejected.startswith("flat") or b.base_cut:
                out.append(b)
                continue
            like = self._grows(gray, fit, mask, b, share)
            if like is None:
                out.append(b)
                continue
            grown = None
            for reach in GROW_SIDE:                # a wider window when the growth met the window's side
                grown = self._grow_one(gray, fit, mask, b, reach, share, like)
                if grown != "side":
                    break
            if grown is None or isinstance(grown, str):
                out.append(b)
                continue
            g, x0, y0, region = grown
            if stages is not None:
                cv2.drawContours(stages.filled, [g.contour], -1, 255, cv2.FILLED)
            taken.append((x0, y0, region))
            out.append(g)
        return out

    def _grows(self, gray: np.ndarray, fit, mask: np.ndarray, b: Blob, share: float) -> float | None:
        """Whether blob `b` may be a piece of something larger: when at least GROW_TRIGGER of the
        pixels along one side of its bounding box (2 px out) are darker than the looser T (and
        than its own lighter pixels, GROW_QUANTILE of them on the 1/4 grid as a share of B, plus
        GROW_LIKE), that bound; else None (it is whole: most blobs, at the cost of a few samples)."""
        u0, _, u1, v1 = self.geo.roi
        bx, by, bw, bh = b.bbox
        lq = fit.log_model_q
        rows = np.arange(by, by + bh, 2)
        cols = np.arange(bx, bx + bw, 2)
        vs, us, side = [], [], []
        for ok, v, u in ((bx - 2 >= u0, rows, np.full(rows.size, bx - 2)),
                         (bx + bw + 1 < u1, rows, np.full(rows.size, bx + bw + 1)),
                         (by - 2 >= self.first_row, np.full(cols.size, by - 2), cols)):
            if ok:
                vs.append(v)
                us.append(u)
                side.append(np.full(v.size, len(side)))
        if not vs:
            return None
        v, u, sid = np.concatenate(vs), np.concatenate(us), np.concatenate(side)
        i, j = np.minimum(v // 4, lq.shape[0] - 1), np.minimum(u // 4, lq.shape[1] - 1)
        t_loose = _looser(fit.ratios_q[i], share)
        rel_ring = gray[v, u] / np.maximum(np.expm1(lq[i, j]), 1.0)
        n = np.bincount(sid)

        def triggered(dark: np.ndarray) -> bool:
            return bool(np.any(np.bincount(sid, weights=dark, minlength=n.size) >= GROW_TRIGGER * n))

        if not triggered(rel_ring < t_loose):
            return None
        # (the blob's own brightness only now: few blobs get this far)
        w0 = self.work_v0
        gv = np.arange(by + (2 - by) % 4, by + bh, 4)
        gu = np.arange(bx + (2 - bx) % 4, bx + bw, 4)
        if gv.size == 0 or gu.size == 0:
            gv, gu = np.array([by + bh // 2]), np.array([bx + bw // 2])
        inside = mask[gv[:, None] - w0, gu[None, :] - u0] > 0
        if not inside.any():
            return None
        i4, j4 = np.minimum(gv // 4, lq.shape[0] - 1), np.minimum(gu // 4, lq.shape[1] - 1)
        rel = gray[gv[:, None], gu[None, :]][inside] / np.maximum(np.expm1(lq[i4[:, None], j4[None, :]][inside]), 1.0)
        like = float(np.quantile(rel, GROW_QUANTILE)) + GROW_LIKE
        return like if triggered(rel_ring < np.minimum(t_loose, like)) else None

    def _grow_one(self, gray: np.ndarray, fit, mask: np.ndarray, b: Blob, reach: int, share: float,
                  like: float):
        """`_grow` for one blob in a window `reach` times its size (at least GROW_MIN_PX) to each
        side: (grown blob, window x0, y0, its region in the window), or None (no growth, or the
        grown blob is no obstacle), or "side" / "edge" (it leaked to the window's side / top or
        bottom)."""
        u0, _, u1, v1 = self.geo.roi
        w0 = self.work_v0
        bx, by, bw, bh = b.bbox
        mx, my = max(reach * bw, GROW_MIN_PX), max(reach * bh, GROW_MIN_PX)
        x0, x1 = max(bx - mx, u0), min(bx + bw + mx, u1)
        y0, y1 = max(by - my, self.first_row), min(by + bh + GROW_BELOW_PX, v1)
        if y1 - y0 < 3 or x1 - x0 < 3:
            return None
        # the looser T: `share` of the way from T to B, but no brighter than the blob's own
        # lighter pixels plus GROW_LIKE of B (its other faces, its dimmer part): a darker plank
        # beside a dark box is darker than the floor, not like the box
        B, t = fit.window(x0, y0, x1, y1)
        sy, sx = slice(max(by, y0), min(by + bh, y1)), slice(max(bx, x0), min(bx + bw, x1))
        seed = mask[sy.start - w0:sy.stop - w0, sx.start - u0:sx.stop - u0]
        t_grow = np.minimum(_looser(t, share), like)
        T = np.clip(B * t_grow[:, None], 0.0, 255.0).astype(np.uint8)
        loose = cv2.compare(gray[y0:y1, x0:x1], T, cv2.CMP_LT)
        k = self._line_kernel(b.base_v)
        if k > 1:
            loose = cv2.morphologyEx(loose, cv2.MORPH_OPEN, kernel(k), borderType=cv2.BORDER_CONSTANT, borderValue=0)
        n, labels = cv2.connectedComponents(loose, connectivity=8)
        lab = labels[sy.start - y0:sy.stop - y0, sx.start - x0:sx.stop - x0]
        ids = np.unique(lab[(seed > 0) & (lab > 0)])
        if n <= 1 or ids.size == 0:
            return None
        region = np.isin(labels, ids)
        rows, cols = region.any(axis=1), region.any(axis=0)
        if (cols[0] and x0 > u0) or (cols[-1] and x1 < u1):
            return "side"
        if (rows[0] and y0 > self.first_row) or (rows[-1] and y1 < v1):
            return "edge"
        grown = region.astype(np.uint8) * 255
        grown[sy.start - y0:sy.stop - y0, sx.start - x0:sx.stop - x0] |= seed
        cands = [g for g in self._blobs(gray, grown, None, fit, (x0, y0)) if g is not None]
        g = max(cands, key=lambda c: c.area_px) if cands else None
        if g is None or g.rejected or g.area_px <= b.area_px:
            return None
        if g.v_edge < b.v_edge - GROW_BASE_PX:
            return None          # its base went farther: it grew into the floor behind (a dark plank)
        return g, x0, y0, region
