"""Realistic test images with ground truth: what a real floor, a real light and a real camera add.

`synth` draws dark boxes on a uniform floor through the tilted pinhole; this module draws the
same geometry (`synth.trace`, so the ground truth is `synth.truth`) with what a robot's camera
sees on a real floor, each drawn at random per image from a seeded generator:

- the floor's texture, in floor coordinates (so in perspective), turned and shifted at random:
  `tiles` (square tiles, each a little lighter or darker, darker grout lines 2-10 mm wide),
  `wood` (planks 6-20 cm wide of different tones, staggered end joints, grain, dark seams),
  `concrete` (mottled at 0.1-1.5 m scales, fine speckle) or `plain`; thin lines and grain are
  drawn with the coverage of each pixel's footprint on the floor (anti-aliased);
- the light: a lamp above the floor (brighter under it, falling off with distance) or a linear
  gradient across the floor, and the lens's vignetting (up to about half the light in the
  corners);
- the robot's own soft shadow on the floor at the bottom of the frame (an ellipse around the
  body with a penumbra of 2-8 cm, 30-70 % of the light taken away), sometimes with the soft
  shadows of its front legs;
- a contact shadow (ambient occlusion) on the floor along each box's base;
- the camera: lens blur, motion blur from walking (a line kernel up to 8 px, mostly vertical:
  the body bobs and pitches), sensor noise, JPEG compression (quality 50-92);
- the obstacles: 0-2 boxes 0.3-2.0 m ahead (nearest base edge), sizes 8-30 cm, some turned,
  their front face 5-65 % of the floor's brightness around them (the upper part of that range
  is the low-contrast case: a mid-gray or coloured box on a light floor), gray or coloured.

`realistic_set(cam, n_boxes=..., n_empty=..., seed=...)` returns `synth.Sample`s (the image is
BGR uint8, after the JPEG round trip; `distance_m`/`bearing_rad` are the nearest box's truth,
None on an empty floor; `tags` say what was drawn). The same seed gives the same images.

Command line (writes the set and its ground truth; `score` rates `hexapod vision detect
--json` output against it):

    python -m services.vision.realistic write OUT_DIR [--boxes 400] [--empty 200] [--seed 17] [--jpeg Q]
    hexapod vision detect OUT_DIR/*.png --json > detections.jsonl
    python -m services.vision.realistic score OUT_DIR/truth.json detections.jsonl
    python -m services.vision.realistic ablation [--boxes 400] [--empty 200] [--seed 17]
    python -m services.vision.realistic rendered    # the rendered (uniform-floor) sets, both methods
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from services.vision import synth
from services.vision.synth import Box, Sample, box_base_in_view
from shared.camera import CameraFile, CameraModel

FLOORS = ("tiles", "wood", "concrete", "plain")
FLOOR_WEIGHTS = (0.3, 0.3, 0.2, 0.2)
DEFAULT_SEED = 17
SHADOW_GAP_M = 0.08            # the robot's shadow ends at least this far before the nearest box's base


# ------------------------------------------------------------------ per-camera geometry

@dataclass(frozen=True)
class _Footprint:
    """Per camera, for the pixels that see the floor (below the horizon), flattened."""

    seen: np.ndarray        # (H, W) bool: the pixel's ray meets the floor
    XY: np.ndarray          # (N, 2) its floor point (m, in G)
    dXY_du: np.ndarray      # (N, 2) change of the floor point per pixel to the right
    dXY_dv: np.ndarray      # (N, 2) ... per pixel down
    r2: np.ndarray          # (H, W) squared distance from the image centre (1 in the corners)


@lru_cache(maxsize=4)
def _footprint(cam: CameraFile) -> _Footprint:
    XY = synth._rays(cam)[2]
    seen = np.isfinite(XY[..., 0])
    with np.errstate(invalid="ignore"):
        du = np.gradient(XY, axis=1)
        dv = np.gradient(XY, axis=0)
    du[~np.isfinite(du)] = 0.0
    dv[~np.isfinite(dv)] = 0.0
    m = CameraModel(cam)
    uu, vv = np.meshgrid(np.arange(cam.width) - m.cx, np.arange(cam.height) - m.cy)
    r2 = (uu * uu + vv * vv) / (m.cx ** 2 + m.cy ** 2)
    out = _Footprint(seen, XY[seen], du[seen], dv[seen], r2.astype(np.float32))
    for a in (out.seen, out.XY, out.dXY_du, out.dXY_dv, out.r2):
        a.setflags(write=False)
    return out


def _hash(*ints: np.ndarray, seed: float = 0.0) -> np.ndarray:
    """A deterministic uniform [0, 1) value per integer cell (a shader-style hash)."""
    x = seed * 0.6180339887
    for k, a in enumerate(ints):
        x = x + np.asarray(a, dtype=np.float64) * (12.9898 + 65.233 * k)
    return np.modf(np.abs(np.sin(x) * 43758.5453))[0]


def _coverage(dist: np.ndarray, half_width: float | np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Share of a pixel covered by a line: the pixel spans [dist - fp/2, dist + fp/2] across the
    line (m from its centre line), the line [-half_width, half_width]."""
    fp = np.maximum(fp, 1e-6)
    a = np.maximum(dist - 0.5 * fp, -half_width)
    b = np.minimum(dist + 0.5 * fp, half_width)
    return np.clip((b - a) / fp, 0.0, 1.0)


def _across(fpt: _Footprint, n: np.ndarray) -> np.ndarray:
    """Each floor pixel's footprint (m) across lines whose normal is `n` (a unit 2-vector)."""
    return np.abs(fpt.dXY_du @ n) + np.abs(fpt.dXY_dv @ n)


# ------------------------------------------------------------------ floor textures (albedo factors ~ 1)

def _tiles(a, b, fa, fb, rng) -> tuple[np.ndarray, dict]:
    size = rng.uniform(0.2, 0.6)
    grout = rng.uniform(0.002, 0.010)
    grout_tone = rng.uniform(0.35, 0.75)
    jitter = rng.uniform(0.0, 0.06)
    seed = rng.uniform(0, 1000)
    ia, ib = np.floor(a / size), np.floor(b / size)
    tone = 1.0 + jitter * (2.0 * _hash(ia, ib, seed=seed) - 1.0)
    da = np.abs(a - (ia + 0.5) * size)
    db = np.abs(b - (ib + 0.5) * size)
    ca = _coverage(0.5 * size - da, grout / 2, fa)
    cb = _coverage(0.5 * size - db, grout / 2, fb)
    c = np.maximum(ca, cb)
    mottle = 1.0 + 0.015 * np.sin(a * 37.0 + 3.0 * np.sin(b * 23.0)) * np.exp(-(fa * 37.0) ** 2)
    return tone * mottle * (1.0 - c) + grout_tone * c, {"tile_m": round(size, 3), "grout_mm": round(grout * 1e3, 1),
                                                        "grout_tone": round(grout_tone, 2)}


def _wood(a, b, fa, fb, rng) -> tuple[np.ndarray, dict]:
    width = rng.uniform(0.06, 0.20)
    length = rng.uniform(0.6, 1.8)
    tone_amp = rng.uniform(0.04, 0.12)
    grain_amp = rng.uniform(0.03, 0.09)
    seam = rng.uniform(0.0008, 0.003)
    seam_tone = rng.uniform(0.45, 0.75)
    seed = rng.uniform(0, 1000)
    j = np.floor(b / width)
    shift = _hash(j, seed=seed) * length
    k = np.floor((a + shift) / length)
    tone = 1.0 + tone_amp * (2.0 * _hash(j, k, seed=seed + 1.0) - 1.0)
    phase = 2 * math.pi * _hash(j, k, seed=seed + 2.0)
    lam = 0.004 + 0.010 * _hash(j, k, seed=seed + 3.0)          # grain spacing 4-14 mm
    bl = b - j * width
    wobble = 0.004 * np.sin(2 * math.pi * a / 0.41 + phase) + 0.002 * np.sin(2 * math.pi * a / 0.13 + 2 * phase)
    att = np.exp(-0.5 * (math.pi * fb / lam) ** 2)               # grain finer than a pixel averages out
    grain = grain_amp * att * (0.6 * np.sin(2 * math.pi * (bl + wobble) / lam + phase)
                               + 0.4 * np.sin(2 * math.pi * (bl + 1.7 * wobble) / (0.47 * lam) + 3 * phase))
    d_seam = np.minimum(bl, width - bl)
    d_end = np.abs(((a + shift) - (k + 0.5) * length))
    c = np.maximum(_coverage(d_seam, seam / 2, fb), _coverage(0.5 * length - d_end, seam / 2, fa))
    return (tone * (1.0 + grain)) * (1.0 - c) + seam_tone * c, {"plank_m": round(width, 3),
                                                                 "tone_amp": round(tone_amp, 3)}


def _concrete(X, Y, fp, rng) -> tuple[np.ndarray, dict]:
    amp = rng.uniform(0.02, 0.07)
    out = np.ones_like(X)
    for _ in range(6):
        lam = rng.uniform(0.15, 1.5)
        th = rng.uniform(0, 2 * math.pi)
        out += amp / 2.4 * np.sin(2 * math.pi * (X * math.cos(th) + Y * math.sin(th)) / lam + rng.uniform(0, 6.3))
    speck = rng.uniform(0.0, 0.04)
    lam = 0.006
    out *= 1.0 + speck * np.exp(-0.5 * (math.pi * fp / lam) ** 2) * np.sin(X * 1049.0 + np.sin(Y * 811.0) * 3.0) \
        * np.sin(Y * 977.0 + 1.3)
    return out, {"mottle": round(amp, 3)}


# ------------------------------------------------------------------ one image

def _box_color(floor_luma: float, rng) -> tuple[tuple[float, float, float], float]:
    """A box colour whose luma is a drawn share of the floor's, and that share."""
    u = rng.random()
    ratio = rng.uniform(0.05, 0.3) if u < 0.45 else (rng.uniform(0.3, 0.5) if u < 0.75 else rng.uniform(0.5, 0.65))
    if rng.random() < 0.4:
        hue = np.ones(3)
    else:
        hue = rng.dirichlet(np.ones(3) * 0.7) * 3.0 + 0.05
    luma = float(hue @ np.array([0.299, 0.587, 0.114]))
    target = ratio * floor_luma
    rgb = np.clip(hue * target / luma, 0.0, 1.0)
    # clipping a saturated colour loses luma: put it back in the other channels
    for _ in range(3):
        got = float(rgb @ np.array([0.299, 0.587, 0.114]))
        if got >= target - 1e-4:
            break
        rgb = np.clip(rgb + (target - got), 0.0, 1.0)
    got = float(rgb @ np.array([0.299, 0.587, 0.114]))
    return (float(rgb[0]), float(rgb[1]), float(rgb[2])), got / floor_luma


def _soft(x: np.ndarray) -> np.ndarray:
    """0 below -0.5, 1 above 0.5, a smooth step between."""
    t = np.clip(x + 0.5, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _robot_shadow(X, Y, cam: CameraFile, rng, max_reach_m: float) -> tuple[np.ndarray, dict]:
    """The light left on the floor by the robot's own shadow (1 = none): an ellipse around the
    body reaching up to `max_reach_m` into the bottom of the view, maybe with the front legs'
    shadows (as long again)."""
    m = CameraModel(cam)
    x_view = float(m.distance_of_row(cam.height - 0.5))        # the view's nearest floor distance
    reach = rng.uniform(0.02, max(max_reach_m, 0.021))          # how far into the view the shadow reaches
    ax = rng.uniform(0.15, 0.35)
    xc = x_view + reach - ax
    ay = rng.uniform(0.12, 0.3)
    yc = rng.uniform(-0.08, 0.08)
    pen = rng.uniform(0.02, 0.08)
    dark = rng.uniform(0.3, 0.7)                                # share of the light the shadow takes
    r = np.sqrt(((X - xc) / ax) ** 2 + ((Y - yc) / ay) ** 2)
    inside = 1.0 - _soft((r - 1.0) * min(ax, ay) / pen)
    legs = rng.integers(0, 3)
    for k in range(int(legs)):
        side = 1 if k == 0 else -1
        ang = side * rng.uniform(0.3, 0.9)
        w = rng.uniform(0.02, 0.04)
        length = min(rng.uniform(0.15, 0.35), 0.5 * ax + reach)
        px, py = X - (xc + 0.5 * ax), Y - yc
        along = px * math.cos(ang) + py * math.sin(ang)
        acr = -px * math.sin(ang) + py * math.cos(ang)
        lp = rng.uniform(0.015, 0.04)
        leg = (1.0 - _soft((np.abs(acr) - w / 2) / lp)) * (1.0 - _soft((along - length) / lp)) * _soft(along / lp)
        inside = np.maximum(inside, leg)
    return 1.0 - dark * inside, {"shadow_dark": round(dark, 2), "shadow_pen_m": round(pen, 3),
                                 "shadow_reach_m": round(reach, 3), "leg_shadows": int(legs)}


def _motion_kernel(length: float, angle: float) -> np.ndarray:
    n = int(math.ceil(length)) | 1
    k = np.zeros((n + 2, n + 2), np.float32)
    c = (n + 1) / 2.0
    for t in np.linspace(-length / 2, length / 2, 4 * n + 1):
        x, y = c + t * math.cos(angle), c + t * math.sin(angle)
        x0, y0 = int(math.floor(x)), int(math.floor(y))
        fx, fy = x - x0, y - y0
        for dx, dy, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
            if 0 <= y0 + dy < k.shape[0] and 0 <= x0 + dx < k.shape[1]:
                k[y0 + dy, x0 + dx] += w
    return k / k.sum()


def realistic_sample(cam: CameraFile, rng: np.random.Generator, n_boxes: int) -> Sample:
    """One image with `n_boxes` (0, 1 or 2) boxes; see the module docstring."""
    fpt = _footprint(cam)
    H, W = cam.height, cam.width
    tags: dict = {}
    # -- the boxes
    boxes = []
    for _ in range(n_boxes):
        for _try in range(50):
            b = synth.random_box(cam, rng, yaw_share=0.25)
            if all(_apart(b, o) for o in boxes):
                boxes.append(b)
                break
    # -- where each ray lands
    floor_end = float(rng.uniform(5.5, 12.0))                   # the room's far wall, beyond the range limit
    tr = synth.trace(cam, tuple(boxes), floor_end)
    tags["floor_end_m"] = round(floor_end, 2)
    floor = fpt.seen                                            # texture and light: every floor pixel
    X, Y = fpt.XY[:, 0], fpt.XY[:, 1]
    # texture coordinates: the pattern turned and shifted at random
    th = rng.uniform(0, 2 * math.pi) if rng.random() < 0.5 else rng.choice([0.0, math.pi / 2]) + rng.normal(0, 0.05)
    ox, oy = rng.uniform(-5, 5, 2)
    na = np.array([math.cos(th), math.sin(th)])
    nb = np.array([-math.sin(th), math.cos(th)])
    a = (X + ox) * na[0] + (Y + oy) * na[1]
    b = (X + ox) * nb[0] + (Y + oy) * nb[1]
    fa, fb = _across(fpt, na), _across(fpt, nb)
    kind = str(rng.choice(FLOORS, p=FLOOR_WEIGHTS))
    tags["floor"] = kind
    if kind == "tiles":
        tex, info = _tiles(a, b, fa, fb, rng)
    elif kind == "wood":
        tex, info = _wood(a, b, fa, fb, rng)
    elif kind == "concrete":
        tex, info = _concrete(X + ox, Y + oy, np.maximum(fa, fb), rng)
    else:
        tex, info = np.ones_like(X), {}
    tags.update(info)
    base_gray = rng.uniform(0.35, 0.85)
    tint = rng.uniform(0.9, 1.1, 3)
    floor_rgb = np.clip(base_gray * tint, 0.05, 1.0)
    floor_luma = float(floor_rgb @ np.array([0.299, 0.587, 0.114]))
    # -- the light on the floor (and on the boxes standing there)
    if rng.random() < 0.5:
        lamp_h = rng.uniform(1.2, 2.6)
        lx, ly = rng.uniform(-1.0, 3.0), rng.uniform(-1.5, 1.5)
        ambient = rng.uniform(0.25, 0.6)

        def light(x, y):
            return ambient + (1.0 - ambient) * (lamp_h ** 2 / (lamp_h ** 2 + (x - lx) ** 2 + (y - ly) ** 2)) ** 1.5
        tags["light"] = "lamp"
    else:
        g = rng.uniform(0.1, 0.45)
        gth = rng.uniform(0, 2 * math.pi)

        def light(x, y):
            return 1.0 + g * np.tanh(0.6 * ((x - 1.0) * math.cos(gth) + y * math.sin(gth)))
        tags["light"] = "gradient"
    E = light(X, Y)
    shade = np.ones_like(X)
    # the robot's shadow: in front of the nearest box's base (an obstacle standing in it is nearer
    # than the view's edge plus the shadow, which the robot has seen before it got there)
    x_view = float(CameraModel(cam).distance_of_row(H - 0.5))
    room = min((synth.truth(bx)[0] for bx in boxes), default=math.inf) - x_view - SHADOW_GAP_M
    if rng.random() < 0.55 and room > 0.03:
        s, info = _robot_shadow(X, Y, cam, rng, min(0.25, room))
        shade *= s
        tags.update(info)
        tags["shadow"] = True
    else:
        tags["shadow"] = False
    for bx in boxes:                            # contact shadow along each base
        ao = rng.uniform(0.0, 0.15)
        if ao > 0:
            c, s_ = math.cos(bx.yaw_rad), math.sin(bx.yaw_rad)
            lx_ = (X - bx.x_m) * c + (Y - bx.y_m) * s_
            ly_ = -(X - bx.x_m) * s_ + (Y - bx.y_m) * c
            dx = np.maximum(np.abs(lx_) - bx.size_m[0] / 2, 0.0)
            dy = np.maximum(np.abs(ly_) - bx.size_m[1] / 2, 0.0)
            shade *= 1.0 - ao * np.exp(-np.hypot(dx, dy) / 0.01)
    rgb = np.empty((H, W, 3))
    rgb[:] = np.clip(np.array([0.85, 0.87, 0.9]) * rng.uniform(0.6, 1.1), 0, 1)     # the wall past the horizon
    full = np.zeros((H, W), np.float64)
    full[floor] = tex * E * shade
    on_floor = tr.hit == -1
    rgb[on_floor] = full[on_floor][:, None] * floor_rgb
    contrasts = []
    colored = []
    for i, bx in enumerate(boxes):
        on = tr.hit == i
        if not on.any():
            continue
        e = float(light(np.array(bx.x_m), np.array(bx.y_m)))
        color, ratio = _box_color(floor_luma, rng)
        contrasts.append(round(ratio, 3))
        colored.append(not (abs(color[0] - color[1]) < 1e-6 and abs(color[1] - color[2]) < 1e-6))
        boxes[i] = Box(bx.x_m, bx.y_m, bx.size_m, bx.yaw_rad, color)
        rgb[on] = np.asarray(color) * e * synth.FACE_SHADE[tr.face[on]][:, None]
    # -- the lens and the sensor
    m = CameraModel(cam)
    r2 = fpt.r2
    k1, k2 = rng.uniform(0.05, 0.4), rng.uniform(0.0, 0.15)
    vign = 1.0 - k1 * r2 - k2 * r2 * r2
    tags["vignetting_corner"] = round(1.0 - k1 - k2, 2)
    img = rgb.astype(np.float32) * vign[..., None]
    # exposure: the floor's median luma 0.8 m ahead lands at a drawn gray level
    v_mid = int(m.row_of_distance(0.8))
    band = img[v_mid - 20:v_mid + 20][on_floor[v_mid - 20:v_mid + 20]]
    level = float(np.median(band @ np.array([0.299, 0.587, 0.114], np.float32))) if band.size else 0.5
    target = rng.uniform(80.0, 190.0) / 255.0
    img = np.clip(img * (255.0 * target / max(level, 1e-3)), 0.0, 255.0)
    img = np.ascontiguousarray(img[..., ::-1])                  # BGR
    sigma = rng.uniform(0.3, 1.0)
    img = cv2.GaussianBlur(img, (0, 0), sigma)
    if rng.random() < 0.7:
        length = rng.uniform(1.5, 8.0)
        ang = math.pi / 2 + rng.normal(0, 0.35) if rng.random() < 0.8 else rng.uniform(0, math.pi)
        img = cv2.filter2D(img, -1, _motion_kernel(length, ang), borderType=cv2.BORDER_REFLECT)
        tags["blur_px"] = round(length, 1)
    else:
        tags["blur_px"] = 0.0
    noise = rng.uniform(1.0, 5.0)
    img += noise * rng.standard_normal(img.shape, dtype=np.float32) * np.sqrt(np.maximum(img, 1.0) / 128.0)
    out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    if rng.random() < 0.85:
        q = int(rng.integers(50, 93))
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, q])
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        tags["jpeg"] = q
    else:
        tags["jpeg"] = 0
    tags["contrast"] = contrasts
    tags["colored"] = colored
    tags["n_boxes"] = len(boxes)
    tags["yawed"] = bool(boxes and _nearest(boxes).yaw_rad != 0.0)
    d, brg = synth.truth(_nearest(boxes)) if boxes else (None, None)
    return Sample(np.ascontiguousarray(out), tuple(boxes), "realistic", d, brg, tags)


def _nearest(boxes) -> Box:
    return min(boxes, key=lambda bx: synth.truth(bx)[0])


def _apart(a: Box, b: Box) -> bool:
    """Two boxes that neither overlap nor hide one another's nearest base edge (>= 0.25 m apart
    in distance, or >= 0.4 m sideways)."""
    da, db = synth.truth(a)[0], synth.truth(b)[0]
    return abs(da - db) > 0.25 or abs(a.y_m - b.y_m) > 0.4 + 0.5 * (max(a.size_m[:2]) + max(b.size_m[:2]))


def realistic_set(cam: CameraFile, *, n_boxes: int, n_empty: int, seed: int = DEFAULT_SEED) -> list[Sample]:
    """`n_boxes` images with one or two boxes (about 15 % two) and `n_empty` empty floors, mixed."""
    rng = np.random.default_rng(seed)
    kinds = [1] * n_boxes + [0] * n_empty
    order = np.random.default_rng(seed + 1).permutation(len(kinds))
    out = []
    for i in order:
        k = kinds[i]
        if k == 1 and rng.random() < 0.15:
            k = 2
        s = realistic_sample(cam, rng, k)
        if k and not box_base_in_view(cam, _nearest(s.boxes)):
            continue
        out.append(s)
    return out


# ------------------------------------------------------------------ scoring

@dataclass
class Score:
    positives: int
    negatives: int
    detected: int
    false_positives: int
    distance_errors: list[float]           # relative, every detected positive
    bearing_errors: list[float]            # rad, detected positives with an unyawed nearest box
    misses: list[str]
    false_positive_names: list[str]
    worst: list[tuple[float, str]]

    @property
    def detection_rate(self) -> float:
        return self.detected / self.positives if self.positives else 1.0

    @property
    def false_positive_rate(self) -> float:
        return self.false_positives / self.negatives if self.negatives else 0.0

    def summary(self) -> dict:
        d = np.asarray(self.distance_errors) if self.distance_errors else np.zeros(1)
        b = np.asarray(self.bearing_errors) if self.bearing_errors else np.zeros(1)
        return {"images": self.positives + self.negatives, "positives": self.positives, "negatives": self.negatives,
                "detection_pct": round(100.0 * self.detection_rate, 2),
                "false_positive_pct": round(100.0 * self.false_positive_rate, 2),
                "distance_err_max_pct": round(100.0 * float(d.max()), 2),
                "distance_err_median_pct": round(100.0 * float(np.median(d)), 2),
                "bearing_err_max_rad": round(float(b.max()), 4)}


TIE_SHARE = 0.02     # boxes this share of a distance apart are equally the nearest (which one is reported is a tie)


def score(items: list[tuple[str, dict, dict | None]]) -> Score:
    """Rate detections: `items` = (name, truth, detection JSON or None), truth as written by
    `write` ({"distance_m", "bearing_rad", "yawed"}, and "tied": the other boxes within
    TIE_SHARE of the nearest's distance, each [distance_m, bearing_rad, yawed]). With a tie the
    detection is rated against the tied box nearest to it in bearing (either is the nearest
    obstacle to within what any detector can tell)."""
    sc = Score(0, 0, 0, 0, [], [], [], [], [])
    for name, t, det in items:
        found = bool(det and det.get("obstacle"))
        if t["distance_m"] is None:
            sc.negatives += 1
            if found:
                sc.false_positives += 1
                sc.false_positive_names.append(name)
            continue
        sc.positives += 1
        if not found:
            sc.misses.append(name)
            continue
        sc.detected += 1
        cands = [(t["distance_m"], t["bearing_rad"], t["yawed"])] + [tuple(x) for x in t.get("tied", [])]
        d_m, b_rad, yawed = min(cands, key=lambda c: abs(c[1] - det["bearing_rad"]))
        t = dict(t, distance_m=d_m, bearing_rad=b_rad, yawed=yawed)
        err = abs(det["distance_m"] - t["distance_m"]) / t["distance_m"]
        sc.distance_errors.append(err)
        sc.worst.append((err, name))
        if not t["yawed"]:
            sc.bearing_errors.append(abs(det["bearing_rad"] - t["bearing_rad"]))
    sc.worst.sort(reverse=True)
    return sc


def truth_of(s: Sample) -> dict:
    out = {"distance_m": s.distance_m, "bearing_rad": s.bearing_rad, "yawed": bool(s.tags.get("yawed")),
           "tags": s.tags}
    if s.distance_m is not None and len(s.boxes) > 1:
        near = _nearest(s.boxes)
        tied = [[d, b, bool(bx.yaw_rad != 0.0)] for bx in s.boxes if bx is not near
                for d, b in [synth.truth(bx)] if d <= s.distance_m * (1.0 + TIE_SHARE)]
        if tied:
            out["tied"] = tied
    return out


def write(out_dir: Path, cam: CameraFile, n_boxes: int, n_empty: int, seed: int, jpeg: int = 0) -> Path:
    """Write the set's images (PNG: lossless, the JPEG round trip is in the pixels already; or
    JPEG of quality `jpeg`) and truth.json into `out_dir`."""
    out_dir.mkdir(parents=True, exist_ok=True)
    truth = {}
    for i, s in enumerate(realistic_set(cam, n_boxes=n_boxes, n_empty=n_empty, seed=seed)):
        name = f"real_{seed}_{i:04d}." + ("jpg" if jpeg else "png")
        params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg)] if jpeg else []
        cv2.imwrite(str(out_dir / name), s.image, params)
        truth[name] = truth_of(s)
    path = out_dir / "truth.json"
    path.write_text(json.dumps({"seed": seed, "camera": cam.__dict__, "images": truth}, indent=1))
    return path


# the robust method's additions, each a config change (the ablation: what each one buys)
ADDITIONS = (
    ("floor model", {"floor_degree": 3}),
    ("line filter", {"line_width_m": 0.015}),
    ("size at its distance", {"min_height_m": 0.04}),
    ("sharp base", {"max_edge_px": 9.0}),
    ("base at half contrast", {"refine_base": True}),
    ("upright sides", {"vertical_sides": True}),
    ("hysteresis", {"hysteresis": 0.5}),
)
NONE_ADDED = {"floor_degree": 0, "line_width_m": 0.0, "min_height_m": 0.0, "max_edge_px": 0.0, "refine_base": False,
              "vertical_sides": False, "hysteresis": 0.0}


def ablation(samples: list[Sample], cam: CameraFile) -> list[tuple[str, dict]]:
    """(row name, score summary + ms per frame) for the paper's method, the robust method built
    up one addition at a time, and the robust method without each addition."""
    import dataclasses
    import time

    from services.vision.pipeline import Pipeline, PipelineConfig

    base = PipelineConfig()
    rows: list[tuple[str, PipelineConfig]] = [("paper's method", PipelineConfig(method="paper"))]
    cfg = dataclasses.replace(base, **NONE_ADDED)
    rows.append(("robust: eq. 3 against one floor level", cfg))
    for name, change in ADDITIONS:
        cfg = dataclasses.replace(cfg, **change)
        rows.append((f"  + {name}", cfg))
    for name, change in ADDITIONS:
        rows.append((f"robust without {name}", dataclasses.replace(base, **{k: NONE_ADDED[k] for k in change})))
    out = []
    for name, cfg in rows:
        pipe = Pipeline(cam, cfg)
        items = []
        t0 = time.perf_counter()
        for i, s in enumerate(samples):
            items.append((str(i), truth_of(s), pipe.process(s.image).to_json(str(i))))
        ms = (time.perf_counter() - t0) * 1e3 / max(len(samples), 1)
        out.append((name, dict(score(items).summary(), ms_per_frame=round(ms, 2))))
    return out


def ablation_table(rows: list[tuple[str, dict]]) -> str:
    head = ("| pipeline | detection % | false positives % | distance error max % | median % | "
            "bearing error max (rad) | ms / frame |")
    lines = [head, "|---|---|---|---|---|---|---|"]
    for name, r in rows:
        lines.append(f"| {name} | {r['detection_pct']:.1f} | {r['false_positive_pct']:.1f} | "
                     f"{r['distance_err_max_pct']:.1f} | {r['distance_err_median_pct']:.2f} | "
                     f"{r['bearing_err_max_rad']:.3f} | {r['ms_per_frame']:.2f} |")
    return "\n".join(lines)


def rendered(default_cam: CameraFile) -> list[tuple[str, str, dict]]:
    """(set, method, score summary) for the rendered sets the pipeline's tests use
    (`synth.rendered_sets`), each scored with the robust and the paper method."""
    from services.vision.pipeline import Pipeline, PipelineConfig

    out = []
    for name, (cam, n_boxes, n_empty, seed) in synth.rendered_sets(default_cam).items():
        samples = synth.test_set(cam, n_boxes=n_boxes, n_empty=n_empty, seed=seed)
        for method in ("robust", "paper"):
            pipe = Pipeline(cam, PipelineConfig(method=method))
            items = [(str(i), truth_of(s), pipe.process(s.image).to_json(str(i))) for i, s in enumerate(samples)]
            out.append((name, method, score(items).summary()))
    return out


def rendered_table(rows: list[tuple[str, str, dict]]) -> str:
    """The rows of `rendered` as Markdown table rows (the README's header is above them)."""
    return "\n".join(f"| {name} | {method} | {r['images']} | {r['detection_pct']:.1f} | {r['false_positive_pct']:.1f} | "
                     f"{r['distance_err_max_pct']:.1f} | {r['distance_err_median_pct']:.2f} | "
                     f"{r['bearing_err_max_rad']:.3f} |" for name, method, r in rows)


def main(argv: list[str] | None = None) -> int:
    from shared.camera import load_camera_file

    p = argparse.ArgumentParser(prog="python -m services.vision.realistic", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("write", help="write the images (PNG) and truth.json into a folder")
    w.add_argument("out", type=Path)
    w.add_argument("--boxes", type=int, default=400)
    w.add_argument("--empty", type=int, default=200)
    w.add_argument("--seed", type=int, default=DEFAULT_SEED)
    w.add_argument("--camera", default=None, help="camera file (default deploy/camera.toml)")
    w.add_argument("--jpeg", type=int, default=0, metavar="Q",
                   help="write JPEG files of quality Q instead of PNG (a second JPEG round trip; small)")
    a = sub.add_parser("ablation", help="what each addition of the robust method buys: a Markdown table")
    a.add_argument("--boxes", type=int, default=400)
    a.add_argument("--empty", type=int, default=200)
    a.add_argument("--seed", type=int, default=DEFAULT_SEED)
    a.add_argument("--camera", default=None, help="camera file (default deploy/camera.toml)")
    r = sub.add_parser("rendered", help="the rendered test sets (uniform floors) scored with both methods: "
                                        "Markdown table rows")
    r.add_argument("--camera", default=None, help="camera file of the first set (default deploy/camera.toml)")
    s = sub.add_parser("score", help="rate `hexapod vision detect --json` output against truth.json")
    s.add_argument("truth", type=Path)
    s.add_argument("detections", type=Path, help="JSON lines from hexapod vision detect --json")
    args = p.parse_args(argv)
    if args.cmd == "write":
        path = write(args.out, load_camera_file(args.camera), args.boxes, args.empty, args.seed, args.jpeg)
        print(f"wrote {path}")
        return 0
    if args.cmd == "ablation":
        cam = load_camera_file(args.camera)
        samples = realistic_set(cam, n_boxes=args.boxes, n_empty=args.empty, seed=args.seed)
        print(f"realistic set: {len(samples)} images, seed {args.seed}")
        print(ablation_table(ablation(samples, cam)))
        return 0
    if args.cmd == "rendered":
        print(rendered_table(rendered(load_camera_file(args.camera))))
        return 0
    try:
        truth = json.loads(args.truth.read_text())["images"]
        dets = {}
        for ln in args.detections.read_text().splitlines():
            if ln.strip():
                d = json.loads(ln)
                dets[Path(d["image"]).name] = d
    except (OSError, ValueError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sc = score([(n, t, dets.get(n)) for n, t in sorted(truth.items())])
    out = sc.summary()
    out["misses"] = sc.misses
    out["false_positives"] = sc.false_positive_names
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
