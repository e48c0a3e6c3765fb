"""The floor model of the robust pipeline: how bright the bare floor is at every pixel.

A real floor is not one gray level: a lamp makes it brighter under it and darker far away, the
lens darkens the corners (vignetting), the robot's own shadow lies at the bottom of the view,
and the texture (tiles and their grout, planks and their grain) varies around its mean. Eq. 3
with one T for the whole image then marks the dim corners as obstacles or, with T lowered
until they are clean, misses every obstacle of lower contrast. `FloorModel.fit(gray)` learns
the floor's brightness B(u, v) from the frame itself, on the floor rows in range:

  1. cells: the frame reduced to 1/8 (INTER_AREA, three halvings: each the mean of 8 x 8
     pixels), a 5 x 5 median over them (thin dark lines - grout, seams - and small dark things
     do not pull a cell down), every other one kept (16 px apart);
  2. a smooth surface fitted to the log of the cells (the logarithm makes the light, the lens
     and the floor's albedo one sum): a polynomial of `floor_degree` in the image coordinates
     (degree 3: ten terms; the lens) and a cubic in the log of the floor distance with its
     products with the image coordinates (the light along the floor, which the image
     compresses toward the horizon); weighted least squares with a little ridge on the higher
     terms. Robust: a plane is fitted first to the brightest BRIGHT_SHARE of the cells (the
     floor is the light side: an obstacle or a shadow over much of the view cannot bend it),
     then the surface to the cells within OUTLIER_SIGMAS robust sigmas of the last fit, PASSES
     times. The floor nearer than NEAR_FIT_M (where the robot's own shadow lies) weighs
     NEAR_WEIGHT: it anchors the surface there but cannot pull it into the shadow;
  3. far rows (beyond ROW_FIX_M): no obstacle fills a whole row there, so each 1/4-resolution
     row gets its own correction, the median of its cells within ROW_FIX_MAX of the surface
     (when they are at least half the row);
  4. eq. 3's threshold at each pixel, T(u, v) = t(v) * B(u, v), with t = 1 - max(
     floor_contrast + FAR_EXTRA beyond 1.2-2.2 m, floor_sigmas * the texture's robust sigma in
     that band of distance, pixel_noise_sigmas * pixel noise / floor level), at least
     MIN_RATIO: an obstacle is darker than the floor around it by a share of it, not by a
     number of gray levels. The pixel noise comes from the differences of neighbouring pixels
     along a few floor rows.

The model is evaluated at 1/4 resolution and T upsampled (nearest: each 4 x 4 pixels share one
T; the model is smooth, a step between neighbours is a fraction of a gray level's worth). Rows
above the fitted floor take its farthest row's values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from shared.camera import CameraModel

OUTLIER_SIGMAS = 2.5          # cells farther than this many robust sigmas below the surface are not floor
MIN_SIGMA = 0.02              # ... but never nearer than 2 % (a bare, even floor has sigma ~ 0)
MIN_RATIO = 0.4               # T is never below 40 % of the floor's brightness
PASSES = 2
NOISE_ROWS = 8               # the pixel noise is measured on this many floor rows
BRIGHT_SHARE = 0.35           # the first, rough surface: fitted to this brightest share of the cells
RIDGE = 1e-4                  # ridge (per cell) on the higher terms: the surface does not bend where no floor is
NEAR_FIT_M = 0.45             # the floor nearer than this (the bottom of the view, the robot's shadow) ...
NEAR_WEIGHT = 0.25            # ... weighs this much in the fit
ROW_FIX_M = 1.3               # beyond this distance each row of the floor gets its own level ...
ROW_FIX_MAX = 0.6             # ... from its cells within this (log) of the surface, when they are most of it
BAND_EDGES_M = (0.0, 0.6, 1.2, 2.0)                # the texture's spread, per band of distance (m)
FAR_EXTRA, FAR_FROM_M, FAR_TO_M = 0.1, 1.2, 2.2   # far floor: an obstacle must be up to 0.1 darker still


@dataclass
class FloorFit:
    """One frame's floor model."""

    level: float                  # the floor's median brightness (gray levels)
    ratio: float                  # eq. 3's t (its smallest over the rows): T = t * B
    texture_sigma: float          # robust relative spread of the floor cells around the model
    noise_sigma: float            # pixel noise (gray levels)
    log_model_q: np.ndarray       # log(1 + B) at 1/4 resolution (float32)
    threshold: np.ndarray         # T at full resolution (uint8), rows threshold_v0 .. H - 1 only
    inliers: int                  # cells the model was fitted to
    threshold_v0: int = 0         # the image row of `threshold`'s first row (no T above it)
    ratio_q: np.ndarray | None = None   # eq. 3's t of each 1/4-resolution row (float32)

    @property
    def model_q(self) -> np.ndarray:
        """B at 1/4 resolution (float32, gray levels); computed when asked for (the dashboard's
        stage image): eq. 3 needs it on the binarized rows only."""
        return np.expm1(self.log_model_q)

    def threshold_at(self, u: int, v: int) -> int:
        """T at full-resolution pixel (u, v); 0 above `threshold_v0` (nothing is binarized there)."""
        return int(self.threshold[v - self.threshold_v0, u]) if v >= self.threshold_v0 else 0

    @property
    def ratios_q(self) -> np.ndarray:
        """Eq. 3's t of each 1/4-resolution row (`ratio` on every row for a fit made without them)."""
        if self.ratio_q is not None:
            return self.ratio_q
        return np.full(self.log_model_q.shape[0], self.ratio, np.float32)

    def window(self, x0: int, y0: int, x1: int, y1: int) -> tuple[np.ndarray, np.ndarray]:
        """B (float32) over the full-resolution window [y0, y1) x [x0, x1), each 1/4-resolution
        value for its 4 x 4 pixels (as `threshold`), and eq. 3's t of each of its rows (float32)."""
        h4, w4 = self.log_model_q.shape
        i0, i1 = min(y0 // 4, h4 - 1), min((y1 - 1) // 4 + 1, h4)
        j0, j1 = min(x0 // 4, w4 - 1), min((x1 - 1) // 4 + 1, w4)
        B = np.repeat(np.repeat(np.expm1(self.log_model_q[i0:i1, j0:j1]), 4, axis=0), 4, axis=1)
        r = np.repeat(self.ratios_q[i0:i1], 4)
        return B[y0 - 4 * i0:y1 - 4 * i0, x0 - 4 * j0:x1 - 4 * j0], r[y0 - 4 * i0:y1 - 4 * i0]

    def floor_at(self, u: float, v: float, scale: tuple[float, float]) -> float:
        """B at full-resolution pixel (u, v)."""
        h, w = self.model_q.shape
        i = int(min(max(round((v + 0.5) / scale[1] - 0.5), 0), h - 1))
        j = int(min(max(round((u + 0.5) / scale[0] - 0.5), 0), w - 1))
        return float(self.model_q[i, j])


_LOG1P = np.log1p(np.arange(256, dtype=np.float64))
_LOG1P32 = np.log1p(np.arange(256, dtype=np.float32))   # the same in float32 (a lookup, not a log per cell)
_MEAN3 = np.ones(3, np.float32) / 3.0


def _wls(At: np.ndarray, A: np.ndarray, z: np.ndarray, w: np.ndarray, ridge: np.ndarray) -> np.ndarray:
    """Weighted least squares with a ridge: argmin sum w (A c - z)^2 + c' ridge c (`At`: A's
    transpose, C-contiguous, so both products are on contiguous rows)."""
    Awt = At * w
    return np.linalg.solve(Awt @ A + ridge, Awt @ z)


def _wls_kept(N_all: np.ndarray, At: np.ndarray, A: np.ndarray, z: np.ndarray, base: np.ndarray,
              keep: np.ndarray, ridge: np.ndarray) -> np.ndarray:
    """`_wls` with weights base * keep, most cells kept: the normal matrix is N_all (every cell,
    weights base; precomputed) less the few cells left out (fewer products than all of them)."""
    out = ~keep
    A_out = A[out]
    N = N_all - (A_out.T * base[out]) @ A_out
    return np.linalg.solve(N + ridge, At @ (base * keep * z))


def _reduce(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    return cv2.resize(img, size, interpolation=cv2.INTER_AREA)


def _robust_sigma(r: np.ndarray) -> float:
    """1.4826 x the median absolute value (the sigma of a normal sample, robust to outliers)."""
    if r.size == 0:
        return 0.0
    a = np.abs(r)
    k = a.size // 2
    return 1.4826 * float(np.partition(a, k)[k])


class FloorModel:
    """Per camera and config: the grids and bases, precomputed; `fit(gray)` per frame."""

    def __init__(self, model: CameraModel, *, degree: int, contrast: float, sigmas: float, noise_sigmas: float,
                 first_row: int, last_row: int, fit_range_m: float, t_first_row: int = 0):
        self.model = model
        W, H = model.width, model.height
        self.size2 = (max(W // 2, 1), max(H // 2, 1))
        self.size4 = (max(W // 4, 1), max(H // 4, 1))
        self.size8 = (max(W // 8, 1), max(H // 8, 1))
        s4 = (W / self.size4[0], H / self.size4[1])
        s8 = (W / self.size8[0], H / self.size8[1])
        self.degree, self.contrast, self.sigmas, self.noise_sigmas = degree, contrast, sigmas, noise_sigmas
        self.terms = [(i, d - i) for d in range(degree + 1) for i in range(d + 1)]
        self.x_far = float(fit_range_m)
        self.x_near = min(float(model.distance_of_row(min(last_row, H) - 0.5)), 0.5 * self.x_far)
        # the cells: every other 1/8 cell whose centre is on the floor rows, nearer than fit_range_m
        v_far = max(float(model.row_of_distance(fit_range_m)), first_row)
        rows8 = (np.arange(self.size8[1]) + 0.5) * s8[1] - 0.5
        cols8 = (np.arange(self.size8[0]) + 0.5) * s8[0] - 0.5
        self.cell_rows = np.flatnonzero((rows8 - 0.5 * s8[1] >= v_far) & (rows8 < last_row))[::2]
        self.cell_cols = np.arange(0, self.size8[0], 2)
        uu, vv = np.meshgrid(cols8[self.cell_cols], rows8[self.cell_rows])
        self.cell_index = (self.cell_rows[:, None] * self.size8[0] + self.cell_cols[None, :]).ravel()
        u_c, v_c = uu.ravel(), vv.ravel()
        self.A = self._basis(u_c, v_c)                                   # (n_cells, n_terms)
        v_near = float(model.row_of_distance(NEAR_FIT_M))
        self.cell_weight = np.where(v_c < v_near, 1.0, NEAR_WEIGHT)
        n_img = len(self.terms)
        self.ridge = np.diag(RIDGE * max(u_c.size, 1) * np.array(
            [0.0 if i + j <= 1 else float(i + j) for i, j in self.terms] + [3.0] * (self.A.shape[1] - n_img)))
        # for the fits (speed): the transposes, the first fit's plane terms, the all-cells normal matrix
        self.At = self.A.T.copy()
        self.A3 = self.A[:, :3].copy()
        self.A3t, self.R3 = self.A3.T.copy(), self.ridge[:3, :3].copy()
        self.N_all = (self.At * self.cell_weight) @ self.A
        # the evaluation grid at 1/4; rows above the fitted floor take its farthest row's values
        rows4 = (np.arange(self.size4[1]) + 0.5) * s4[1] - 0.5
        self.v_top = float(rows8[self.cell_rows[0]]) if self.cell_rows.size else float(first_row)
        rows4c = np.maximum(rows4, self.v_top)
        # the surface is evaluated on the 1/8 grid (then resized to 1/4: it is smooth)
        u8, v8 = np.meshgrid(cols8, np.maximum(rows8, self.v_top))
        self.Phi = self._basis(u8.ravel(), v8.ravel()).T.astype(np.float32).copy()   # (n_terms, n_cells8)
        X4 = np.nan_to_num(model.distance_of_row(rows4c), nan=self.x_far)
        # the far rows' own levels: weight 0 nearer than 0.8 ROW_FIX_M, 1 beyond ROW_FIX_M
        w4 = np.clip((X4 - 0.8 * ROW_FIX_M) / (0.2 * ROW_FIX_M), 0.0, 1.0)
        self.fix_rows4 = np.flatnonzero((w4 > 0) & (rows4 >= self.v_top) & (rows4 < last_row))
        self.fix_w4 = w4[self.fix_rows4].astype(np.float32)
        self.cell_row4 = np.minimum(np.rint((rows8[self.cell_rows] + 0.5) / s4[1] - 0.5).astype(int),
                                    self.size4[1] - 1)
        # bands of distance for the texture's spread: the cells of each; each 1/4 row's place among them
        Xc = np.nan_to_num(model.distance_of_row(v_c), nan=self.x_far)
        band = np.clip(np.searchsorted(np.array(BAND_EDGES_M), Xc, side="right") - 1, 0, len(BAND_EDGES_M) - 1)
        used = [k for k in range(len(BAND_EDGES_M)) if np.any(band == k)] or [0]
        self.cell_band = np.searchsorted(np.array(used), band).astype(np.int64)
        self.n_bands = len(used)
        mids = np.array([float(np.median(Xc[band == k])) if np.any(band == k) else self.x_far for k in used])
        self.rows4_band = np.interp(X4, mids, np.arange(len(used))) if len(used) > 1 else np.zeros(len(rows4))
        self.far_extra = FAR_EXTRA * np.clip((X4 - FAR_FROM_M) / (FAR_TO_M - FAR_FROM_M), 0.0, 1.0)
        self.exact4 = (W % 4 == 0) and (H % 4 == 0)
        self.t_row4 = max(int(t_first_row) // 4, 0) if self.exact4 else 0
        # Speed: only the rows the fit reads are reduced. With W and H multiples of 8 the three
        # halvings of the rows from 1/8 row `crop8` down are exactly those of the whole frame, and
        # the 5 x 5 median of the cells is unchanged two rows below the crop: the crop starts
        # two 1/8 rows above the first cell row (and at or above the far rows' own levels).
        self.crop8 = 0
        if W % 8 == 0 and H % 8 == 0 and self.cell_rows.size:
            first8 = int(self.cell_rows[0]) - 2
            if self.fix_rows4.size:
                first8 = min(first8, int(self.fix_rows4[0]) // 2)
            self.crop8 = max(first8, 0)
        self.crop_size2 = (self.size2[0], (H - 8 * self.crop8) // 2)
        self.crop_size4 = (self.size4[0], (H - 8 * self.crop8) // 4)
        self.crop_size8 = (self.size8[0], (H - 8 * self.crop8) // 8)
        self.cell_index_crop = self.cell_index - self.crop8 * self.size8[0]
        self.fix_rows4_crop = self.fix_rows4 - 2 * self.crop8
        self.fix_rows_ix = np.arange(self.fix_rows4.size)
        # rows whose pixel noise is measured: NOISE_ROWS floor rows
        self.noise_rows = np.linspace(first_row + 2, last_row - 1, NOISE_ROWS).astype(int) \
            if last_row > first_row + 2 + NOISE_ROWS else np.arange(0)
        # the first image row `fit` reads (the reduced rows', the pixel noise's)
        self.first_row_read = min(8 * self.crop8, int(self.noise_rows[0]) if self.noise_rows.size else H)

    def _basis(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The model's terms at pixels (u, v): the image polynomial (the lens) and, for degree
        >= 2, the log floor distance's terms (the light along the floor)."""
        m = self.model
        x = (u - m.cx) / (m.width / 2.0)
        y = (v - m.cy) / (m.height / 2.0)
        cols = [x ** i * y ** j for i, j in self.terms]
        if self.degree >= 3:                               # the lens's vignetting: the r^4 term
            r2 = x * x + (y * m.height / m.width) ** 2
            cols.append(r2 * r2)
        if self.degree >= 2:
            X = np.clip(np.nan_to_num(m.distance_of_row(v), nan=self.x_far), self.x_near, self.x_far)
            z = 2.0 * (np.log(X) - math.log(self.x_near)) / (math.log(self.x_far) - math.log(self.x_near)) - 1.0
            cols += [z ** 3, z ** 2 * x, z ** 2 * y]
        return np.stack(cols, axis=-1).astype(np.float64)

    def pixel_noise(self, gray: np.ndarray) -> float:
        """The sensor's noise (gray levels): robust sigma of horizontal neighbour differences."""
        rows = self.noise_rows
        if rows.size == 0:
            return 0.0
        g = gray[rows]
        d = cv2.absdiff(g[:, 1:], g[:, :-1]).ravel()
        # the median: the first level whose cumulative count reaches half the differences, i.e.
        # the ((n + 1) // 2)-th smallest (np.partition: a third of a histogram's time here)
        k = int(np.partition(d, (d.size + 1) // 2 - 1)[(d.size + 1) // 2 - 1])
        return 1.4826 * k / math.sqrt(2.0)

    def fit(self, gray: np.ndarray) -> FloorFit | None:
        """The floor model of one gray frame (None when no floor rows are in view)."""
        A = self.A
        if A.shape[0] < A.shape[1] + 2:
            return None
        # (the rows from 1/8 row crop8 only: see __init__)
        q4 = _reduce(_reduce(gray[8 * self.crop8:], self.crop_size2), self.crop_size4)
        q8 = cv2.medianBlur(_reduce(q4, self.crop_size8), 5)
        z = _LOG1P[q8.ravel()[self.cell_index_crop]]
        base = self.cell_weight
        # 1. a rough plane from the brightest cells
        A3, R3 = self.A3, self.R3
        k_bright = int((1.0 - BRIGHT_SHARE) * (z.size - 1))
        keep = z >= np.partition(z, k_bright)[k_bright]
        c3 = _wls(self.A3t, A3, z, base * keep, R3)
        r = z - A3 @ c3
        keep = r >= -max(OUTLIER_SIGMAS * _robust_sigma(r[keep]), MIN_SIGMA)
        # 2. the surface, from the cells near the last one
        coef = np.zeros(A.shape[1])
        coef[:3] = c3
        sigma = MIN_SIGMA
        r = None
        for _ in range(PASSES):
            if np.count_nonzero(keep) < A.shape[1] + 2:
                break
            coef = _wls_kept(self.N_all, self.At, A, z, base, keep, self.ridge)
            r = z - A @ coef
            sigma = max(_robust_sigma(r[keep]), MIN_SIGMA / OUTLIER_SIGMAS)
            kept = keep
            keep = (r >= -max(OUTLIER_SIGMAS * sigma, MIN_SIGMA)) & (r <= max(2.0 * OUTLIER_SIGMAS * sigma, MIN_SIGMA))
            if np.array_equal(keep, kept):
                break                # (converged: another pass would fit the same cells again)
        if r is None:
            r = z - A @ coef
        logB = cv2.resize((coef.astype(np.float32) @ self.Phi).reshape(self.size8[1], self.size8[0]), self.size4,
                          interpolation=cv2.INTER_LINEAR)
        # 3. far rows: their own levels
        fix4 = np.zeros(self.size4[1], np.float32)
        if self.fix_rows4.size:
            rr = _LOG1P32[q4[self.fix_rows4_crop, ::2]] - logB[self.fix_rows4, ::2]
            near = np.abs(rr) <= ROW_FIX_MAX
            cnt = near.sum(axis=1)
            mid = np.minimum(cnt // 2, rr.shape[1] - 1)
            med = np.sort(np.where(near, rr, np.inf), axis=1)[self.fix_rows_ix, mid]
            med = np.where((cnt >= 0.5 * rr.shape[1]) & np.isfinite(med), med, 0.0) * self.fix_w4
            # a 3-row running mean, the end rows repeated (np.concatenate: np.pad is slow on 14 values)
            med = np.convolve(np.concatenate((med[:1], med, med[-1:])), _MEAN3, mode="valid")
            fix4[self.fix_rows4] = med
            fix4[:self.fix_rows4[0]] = med[0]
        r = r - np.repeat(fix4[self.cell_row4], self.cell_cols.size)
        logB += fix4[:, None]
        t4 = self.t_row4 if self.exact4 else 0
        B = np.expm1(logB[t4:])                       # B on the rows binarized (from 1/4 row t4)
        # 4. eq. 3's ratio per row
        level = float(np.expm1(z[keep].mean())) if keep.any() else float(q8.mean())   # (q8: the fitted rows)
        noise = self.pixel_noise(gray)
        depth = max(self.contrast, self.noise_sigmas * noise / max(level, 1.0))
        # (the kept cells' RMS per band: the outliers are out already)
        n_b = np.bincount(self.cell_band, weights=keep.astype(np.float64), minlength=self.n_bands)
        ss_b = np.bincount(self.cell_band, weights=keep * r * r, minlength=self.n_bands)
        band_sigma = np.where(n_b >= 6, np.sqrt(ss_b / np.maximum(n_b, 1.0)), sigma)
        band_sigma = np.maximum(band_sigma, sigma)
        ratios = np.maximum(1.0 - np.maximum(depth, self.sigmas * band_sigma), MIN_RATIO)
        ratio_rows = np.maximum(np.minimum(np.interp(self.rows4_band, np.arange(ratios.size), ratios),
                                           1.0 - depth - self.far_extra), MIN_RATIO).astype(np.float32)
        T4 = np.clip(B * ratio_rows[t4:, None], 0.0, 255.0).astype(np.uint8)
        if self.exact4:
            # 4 x 4 pixels per 1/4 cell, only the rows binarized (from t_row4's): what
            # cv2.resize's INTER_NEAREST gives at an exact 4x, in a quarter of its time: each
            # row's values 4 times (np.repeat), that row 4 times (a broadcast copy)
            h4 = T4.shape[0]
            T = np.empty((4 * h4, self.model.width), np.uint8)
            T.reshape(h4, 4, self.model.width)[:] = np.repeat(T4, 4, axis=1)[:, None, :]
        else:
            T = cv2.resize(T4, (self.model.width, self.model.height), interpolation=cv2.INTER_NEAREST)
        return FloorFit(level=level, ratio=float(ratio_rows.min()), texture_sigma=sigma, noise_sigma=noise,
                        log_model_q=logB, threshold=T, inliers=int(keep.sum()), threshold_v0=4 * t4,
                        ratio_q=ratio_rows)
