"""Detour planning around the default path (pure functions, no I/O).

Coordinates. The default path is a polyline in W; a point near it has path coordinates
(s, l): s the arc length of its projection, l the signed lateral offset (left positive). A path
that the robot follows is the default path shifted sideways by an offset profile d(s),
sampled on a grid of arc lengths; d = 0 everywhere is the default path itself.

Obstacles. Each remembered obstacle is a disc (centre in W, radius r). Its keep-out disc for the
body centre has radius R = r + robot half width + margin. At station s the keep-out disc covers
the lateral band |l - l_i| <= h_i(s) = sqrt(R^2 - (s - s_i)^2); passing it on the left means
d(s) >= l_i + h_i(s), on the right d(s) <= l_i - h_i(s).

Planning (`plan_detour`). For each assignment of sides to the obstacles that block the path
(|l_i| < R_i; the others are passed on the side the path is on), the lower and upper bounds
are widened into cones of slope `slope_max` (the steepest sideways slope of the detour),
the profile is the one closest to zero between them, smoothed with a Gaussian (so its
curvature is bounded), and blended into the profile the robot is following now, starting a
`lead_m` ahead of the robot (the path under the robot never jumps). The assignment with the
least sideways excursion whose smoothed profile still clears every keep-out disc wins; none
clears -> the obstacle is too close to swerve from here (`None`).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from services.planner.geometry import Polyline

# ------------------------------------------------------------------ path coordinates

def path_coords(base: Polyline, p) -> tuple[float, float]:
    """(s, l) of point p relative to the default path; beyond its ends s runs on along the end
    segments' lines (negative before the start, past the length after the end)."""
    p = np.asarray(p, dtype=float)
    s, _dist, lat = base.project(p)
    if s <= 1e-9:
        d = base.seg_dir[0]
        r = p - base.points[0]
        return float(r @ d), float(d[0] * r[1] - d[1] * r[0])
    if s >= base.length - 1e-9:
        d = base.seg_dir[-1]
        r = p - base.points[-1]
        return base.length + float(r @ d), float(d[0] * r[1] - d[1] * r[0])
    return s, lat


@dataclass(frozen=True)
class KeepOut:
    """A keep-out disc for the body centre in path coordinates (s, l), radius R."""

    s: float
    l: float
    R: float
    ident: int = 0
    side: int = 0          # committed side (+1 left, -1 right) or 0
    p_W: tuple[float, float] | None = None   # its centre in W, when known: clearance is checked there too


@dataclass(frozen=True)
class DetourParams:
    grid_m: float = 0.01            # arc-length grid of the offset profile
    slope_max: float = 0.9          # steepest sideways slope dd/ds of the detour
    smooth_sigma_m: float = 0.08    # Gaussian smoothing of the profile (bounds its curvature)
    lead_m: float = 0.05            # the profile under and just ahead of the robot is kept
    blend_m: float = 0.25           # ... and blended into the new one over this length
    switch_cost: float = 2.0        # cost of passing a committed obstacle on the other side
    max_enumerated: int = 8         # blocking obstacles whose sides are enumerated (nearest first)
    inflate_steps: tuple[float, ...] = (0.0, 0.02, 0.05, 0.1)  # extra radius tried when smoothing cuts a disc
    end_offsets_m: tuple[float, ...] = (0.0, 0.1)   # |d| allowed at the goal, tried in turn


class OffsetProfile:
    """An offset profile d(s) on a uniform grid over the default path, and the path it makes."""

    def __init__(self, base: Polyline, grid_m: float, d: np.ndarray | None = None):
        self.base = base
        n = max(2, int(math.ceil(base.length / grid_m)) + 1)
        self.s = np.linspace(0.0, base.length, n)
        self.h = self.s[1] - self.s[0]
        self.d = np.zeros(n) if d is None else np.asarray(d, dtype=float)
        self._normals = _smoothed_normals(base, self.s)
        self._base_pts = base.points_at(self.s)

    def copy_with(self, d: np.ndarray) -> "OffsetProfile":
        out = object.__new__(OffsetProfile)
        out.base, out.s, out.h, out._normals, out._base_pts = self.base, self.s, self.h, self._normals, self._base_pts
        out.d = np.asarray(d, dtype=float)
        return out

    def offset_at(self, s: float) -> float:
        return float(np.interp(s, self.s, self.d))

    def points(self, s_from: float = 0.0, step_m: float = 0.02) -> np.ndarray:
        """The path in W from station s_from to the end, a vertex every ~step_m."""
        k0 = int(np.clip(np.floor(s_from / self.h), 0, len(self.s) - 1))
        stride = max(1, int(round(step_m / self.h)))
        idx = np.arange(k0, len(self.s), stride)
        if idx[-1] != len(self.s) - 1:
            idx = np.append(idx, len(self.s) - 1)
        return self._base_pts[idx] + self._normals[idx] * self.d[idx, None]

    def is_zero(self, s_from: float = 0.0, tol: float = 1e-4) -> bool:
        k0 = int(np.clip(np.floor(s_from / self.h), 0, len(self.s) - 1))
        return bool(np.all(np.abs(self.d[k0:]) <= tol))

    def rejoin_s(self, tol: float = 1e-3) -> float:
        """Station after which the profile is back on the default path (0 if it never leaves)."""
        off = np.nonzero(np.abs(self.d) > tol)[0]
        return float(self.s[off[-1]]) if len(off) else 0.0


def _smoothed_normals(base: Polyline, s: np.ndarray, window_m: float = 0.15) -> np.ndarray:
    """Left normals of the default path, averaged over +-window_m so that an offset path stays
    continuous across a waypoint's corner."""
    t = np.stack([base.tangent_at(float(x)) for x in s]) if len(base.seg_len) > 1 else \
        np.repeat(base.seg_dir[:1], len(s), axis=0)
    if len(base.seg_len) > 1:
        h = s[1] - s[0]
        k = max(1, int(window_m / h))
        kernel = np.ones(2 * k + 1) / (2 * k + 1)
        t = np.stack([np.convolve(np.pad(t[:, j], k, mode="edge"), kernel, mode="valid") for j in (0, 1)], axis=1)
        t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
    return np.stack([-t[:, 1], t[:, 0]], axis=1)


def _clearance_W(profile: OffsetProfile, d: np.ndarray, active: np.ndarray, discs: list[KeepOut]) -> float:
    """Least distance (m) from the path of offsets `d` (grid points where `active`) to the edge
    of the discs whose centre in W is known, measured in W; negative inside one. Path
    coordinates are not Euclidean round a waypoint's corner: on its inner side an offset
    larger than the corner's radius folds the path over, and a profile that clears a disc in
    (s, l) can cross it in W."""
    known = [k for k in discs if k.p_W is not None]
    if not known or not active.any():
        return math.inf
    pts = profile._base_pts[active] + profile._normals[active] * d[active, None]
    centres = np.array([k.p_W for k in known], dtype=float)
    radii = np.array([k.R for k in known])
    dist = np.linalg.norm(pts[:, None, :] - centres[None, :, :], axis=2) - radii[None, :]
    return float(dist.min())


# ------------------------------------------------------------------ profile construction

def _cone_dilate_np(lo: np.ndarray, drop: float) -> np.ndarray:
    """Vectorised `_cone_dilate`: a running max of lo[j] + drop * j (and the mirror)."""
    idx = np.arange(len(lo), dtype=float)
    with np.errstate(invalid="ignore"):
        fwd = np.maximum.accumulate(lo + drop * idx) - drop * idx
        bwd = (np.maximum.accumulate((lo - drop * idx)[::-1]) + drop * idx[::-1])[::-1]
    return np.maximum(fwd, bwd)


def _gauss_smooth(x: np.ndarray, sigma_cells: float) -> np.ndarray:
    if sigma_cells <= 0.5:
        return x.copy()
    k = int(math.ceil(3.0 * sigma_cells))
    t = np.arange(-k, k + 1, dtype=float)
    w = np.exp(-0.5 * (t / sigma_cells) ** 2)
    w /= w.sum()
    return np.convolve(np.pad(x, k, mode="edge"), w, mode="valid")


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)      # C2 quintic


def _bounds(s: np.ndarray, discs: list[KeepOut], sides: dict[int, int], extra: float):
    lo = np.full(len(s), -np.inf)
    up = np.full(len(s), np.inf)
    for k, disc in enumerate(discs):
        R = disc.R + extra
        ds = s - disc.s
        inside = np.abs(ds) < R
        if not inside.any():
            continue
        h = np.sqrt(np.maximum(R * R - ds[inside] ** 2, 0.0))
        if sides[k] > 0:
            lo[inside] = np.maximum(lo[inside], disc.l + h)
        else:
            up[inside] = np.minimum(up[inside], disc.l - h)
    return lo, up


@dataclass(frozen=True)
class DetourPlan:
    profile: OffsetProfile
    sides: dict[int, int]          # obstacle ident -> +1 left / -1 right
    cost: float
    clearance_m: float             # least distance from the path to a keep-out disc edge (>= 0)


def plan_detour(current: OffsetProfile, s_from: float, discs: list[KeepOut],
                params: DetourParams = DetourParams()) -> DetourPlan | None:
    """The offset profile that passes every keep-out disc, starting from the robot at station
    `s_from` on the `current` profile. None when no side assignment clears them from here."""
    s, h = current.s, current.h
    ahead = [d for d in discs if d.s + d.R > s_from - 1e-9 and d.s - d.R < s[-1]]
    if not ahead:
        d_new = current.d * (1.0 - _smoothstep((s - s_from - params.lead_m) / params.blend_m))
        return DetourPlan(current.copy_with(d_new), {}, 0.0, math.inf)

    d_here = current.offset_at(s_from)
    fixed: dict[int, int] = {}
    free: list[int] = []
    for k, disc in enumerate(ahead):
        if disc.s < s_from + params.lead_m:
            # Beside or behind the robot already: it stays on the side it is on now.
            fixed[k] = 1 if d_here >= disc.l else -1
        elif abs(disc.l) >= disc.R:
            fixed[k] = 1 if disc.l < 0 else -1      # clear of the default path: pass on the path's side
        else:
            free.append(k)
    free.sort(key=lambda k: ahead[k].s)
    enum, rest = free[:params.max_enumerated], free[params.max_enumerated:]
    for k in rest:                                   # far ones: the side of least excursion
        disc = ahead[k]
        fixed[k] = 1 if disc.l < 0 else -1

    blend = _smoothstep((s - s_from - params.lead_m) / params.blend_m)
    sigma_cells = params.smooth_sigma_m / h
    drop = params.slope_max * h
    active = s >= s_from - 1e-9
    best: DetourPlan | None = None
    for end_pin, extra in itertools.product(params.end_offsets_m, params.inflate_steps):
        for combo in itertools.product((1, -1), repeat=len(enum)):
            sides = dict(fixed)
            sides.update(zip(enum, combo))
            lo, up = _bounds(s, ahead, sides, extra)
            lo[-1], up[-1] = max(lo[-1], -end_pin), min(up[-1], end_pin)   # back on the goal
            lo_env = _cone_dilate_np(lo, drop)
            up_env = -_cone_dilate_np(-up, drop)
            if np.any(lo_env > up_env + 1e-9):
                continue
            d0 = np.maximum(lo_env, np.minimum(0.0, up_env))
            d0 = np.where(np.isfinite(d0), d0, 0.0)
            d1 = _gauss_smooth(d0, sigma_cells)
            d = current.d + (d1 - current.d) * blend
            lo0, up0 = _bounds(s, ahead, sides, 0.0)
            margin = np.minimum(d - lo0, up0 - d)[active]
            clearance = float(np.min(margin)) if margin.size else math.inf
            if clearance < 0.0:
                continue
            clearance = min(clearance, _clearance_W(current, d, active, ahead))
            if clearance < 0.0:
                continue
            cost = float(np.sum(np.abs(d[active])) * h + 0.5 * np.sum(np.diff(d[active]) ** 2) / h)
            for k, side in sides.items():
                if ahead[k].side and ahead[k].side != side:
                    cost += params.switch_cost
            if best is None or cost < best.cost:
                best = DetourPlan(current.copy_with(d), {ahead[k].ident: v for k, v in sides.items()},
                                  cost, clearance)
        if best is not None:
            return best
    return None


def clearance_along(profile: OffsetProfile, s_from: float, discs: list[KeepOut]) -> float:
    """Least margin (m) between the profile's path and the keep-out discs, from s_from on, with
    each disc passed on the side the path is on, and in W for the discs whose centre there is
    known; negative when the path enters a disc."""
    s, d = profile.s, profile.d
    active = s >= s_from - 1e-9
    worst = math.inf
    for disc in discs:
        ds = s - disc.s
        dist = np.hypot(ds, d - disc.l)[active]
        if dist.size:
            worst = min(worst, float(np.min(dist)) - disc.R)
    return min(worst, _clearance_W(profile, d, active, discs))
