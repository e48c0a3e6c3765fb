"""The robust method's stage 3 line filter and its checks of each blob (`pipeline` runs them).

Line filter (`line_bands`, `open_bands`): grout between tiles, the seams between planks and
the dark lines of wood grain are dark, so eq. 3 marks them, and they join an obstacle's blob
(its lowest row then lies on the line, far below the obstacle) or make blobs of their own.
They are thin: a line `line_width_m` wide on the floor is `line_width_m * f / slant` pixels
wide in the image at a row whose floor point is `slant` metres from the lens. Stage 3's
opening (erosion, then dilation) removes every structure thinner than its kernel, so the
robust method opens each band of rows with a kernel one pixel wider than such a line there
(from 3 px near the horizon to about 25 px at the bottom of a 640 x 480 frame): lines go,
an obstacle at least `line_width_m` wide and high stays, with its outline.

Checks (`Checks.blob`): a blob is an obstacle when it could be a box standing on the floor:
- its size at its distance: a box `min_height_m` tall standing at the blob's base reaches a
  row in the image; the blob must reach that high over its base's own columns (a flat dark
  patch on the floor, a stripe across it or a strip of shadow is low for its distance, and a
  leg's long shadow or a plank's edge seen along the floor leans away from its base: the bbox's
  top is not over it); the blob's base must be below the horizon (as in the paper's method);
- its outline is a step: a box's edge goes from the floor's brightness to its own in about a
  pixel (a few with motion blur), a shadow's or a light's edge is a ramp as wide as its
  penumbra. The step's width at each outline pixel is the blob's contrast (the floor model
  minus the blob's median) over the local gradient's peak (3 x 3 Sobel of the 3 x 3-smoothed
  frame, the peak within 2 px); the blob's `edge_px` is the median over its outline (the
  outline on the image's border and above the horizon left out). Wider than `max_edge_px`:
  not an obstacle. A blob cut by the image's last row is judged by its far side, against half
  that width, and by its median group (a box's top edge is sharp all along; the robot's own
  shadow has a sharp far side only where it crosses a seam or a grout line).
- its sides (`vertical_sides`): a box's outline to the left and right is the image of its
  vertical edges, which lean toward the vertical's vanishing point below the image
  (`CameraModel.vertical_slope`, at most a fifth of a column per row); one side at least must
  follow such a line over half the rows a `min_height_m` box spans there. A dark patch between
  two seams or grain lines (a plank in the robot's shadow) has sides leaning toward the
  horizon's vanishing point instead.
Base columns (`extend_base`): a thin dark line along the floor just under a box (grout, a seam)
joins its blob where it shows below the base; slanted, it makes the lowest rows one end of the
base only. The base is extended along the line through its lowest pixels.
Measurement (`refine_base`): the base edge is where the frame's brightness, averaged over the
middle half of the base's columns, crosses half-way between the blob's inside and the floor
just below it, interpolated between rows: the threshold (close to the floor's level) would
put it lower by a third of the blur's width.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from shared.camera import CameraModel

MAX_KERNEL_PX = 29
_K3 = np.ones((3, 3), np.uint8)
_RECTS: dict[int, np.ndarray] = {}


def _rect(k: int) -> np.ndarray:
    if k not in _RECTS:
        _RECTS[k] = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
    return _RECTS[k]
REFINE_ROWS = 10          # rows above and below the mask's base searched for the half-contrast edge
REFINE_MAX_SHIFT_PX = 6.0
BASE_BAND_PX = 5          # robust method: the base is looked for this close to its lowest row, or
BASE_SEARCH_SHARE = 0.33  # ... within this share of its height (a thin streak below it, a leg's shadow, ends few columns a row)
STEP_RUN_PX = 8           # a straight base's step of a row: a run at least this long (and a quarter of the base)
MIN_SIDE_ROWS = 12        # a blob fewer rows high: its sides are too short to measure (not checked; a far
                          # box's few rows cross its top and side faces as much as its vertical edges)
EDGE_WINDOW_PX = 12       # the step's profile: this far inside and outside the boundary (px)
EDGE_MAX_COLS = 64        # at most this many columns measured
EDGE_GROUPS = 8           # the boundary's columns in this many groups
EDGE_QUANTILE = 0.3       # the blob's step width: this quantile of its groups' widths
CUT_NEAREST_M = 0.05      # a blob cut by the last row: its base as near as this (the robot's front)
CUT_EDGE_SHARE = 0.5     # a blob cut by the image's last row: its far side must be this much sharper
CUT_EDGE_QUANTILE = 0.5  # ... and this quantile of its groups' widths (a box's top edge is sharp all along,
                         #     a shadow's far side only where it crosses a seam or a grout line)
RAMP_MAX_SLOPE = 0.5      # a base below its densest band: a ramp at most this steep (rows per column) ...
RAMP_FILL = 0.9           # ... over this share of its columns at least
RAMP_WIDTH_SHARE = 0.5    # ... and as wide as this share of the blob (a streak below a box is narrower)
BASE_LINE_MIN = 8         # a base of this many columns or more is extended along its line (extend_base) ...
BASE_LINE_MAX_SLOPE = 0.1 # ... when that line is this flat (rows per column) ...
BASE_LINE_TOL_PX = 1.0    # ... by the columns whose lowest pixel is this close to it ...
BASE_LINE_GAP = 2         # ... across gaps of up to this many columns
BASE_LINE_EXT = 12        # ... when at least this many columns on a side (fewer: a side face's base starting)
VERTICAL_SHARE = 0.5      # a side must follow a vertical line over this share of the rows a min_height_m box spans
VERTICAL_TOL_PX = 1.5     # ... to within this many columns
VERTICAL_SLACK = 0.1      # ... plus this many per row (a box's edge is slightly off the vertical's image with blur)
VERTICAL_SPOIL = 1e6      # (a column value that spoils every run it is in)
SIDE_QUANTILE = 0.5      # a blob's sides: the median of their groups' widths (a box's vertical edge is sharp all along)
_EDGE_D = np.arange(-EDGE_WINDOW_PX, EDGE_WINDOW_PX + 1)      # edge_width's samples: px outside the boundary
_EDGE_IN, _EDGE_OUT = _EDGE_D <= 0, _EDGE_D > 0


@functools.lru_cache(maxsize=256)
def _spread(n: int, m: int) -> np.ndarray:
    """m indices spread evenly over 0..n-1 (np.linspace's, cached: it is slow for what it does)."""
    return np.linspace(0, n - 1, m).astype(int)


@functools.lru_cache(maxsize=256)
def _group_starts(n: int, n_groups: int) -> np.ndarray:
    """The first index of each of n_groups groups of 0..n-1 (np.reduceat's `indices`), cached."""
    return np.linspace(0, n, n_groups + 1).astype(int)[:-1]


def line_bands(model: CameraModel, line_width_m: float, roi: tuple[int, int, int, int],
               base_px: int, max_px: int = MAX_KERNEL_PX) -> list[tuple[int, int, int]]:
    """(first row, end row, kernel px) bands of ROI rows, relative to the ROI, whose opening
    kernel is wider than stage 3's `base_px`; [] when the line filter is off."""
    if line_width_m <= 0:
        return []
    u0, v0, u1, v1 = roi
    rows = np.arange(v0, v1)
    X = model.distance_of_row(rows + 0.5)
    with np.errstate(invalid="ignore"):
        slant = np.sqrt(X * X + model.h * model.h)
        px = line_width_m * model.f / slant
    k = np.where(np.isfinite(px), np.floor(px) + 1, 0).astype(int)
    k = np.minimum(k + (1 - k % 4) % 4, max_px)                    # 1 mod 4 (odd; fewer bands)
    bands: list[tuple[int, int, int]] = []
    start = None
    for i, kk in enumerate(k):
        if start is not None and kk != k[start]:
            if k[start] > base_px:
                bands.append((start, i, int(k[start])))
            start = None
        if start is None:
            start = i
    if start is not None and k[start] > base_px:
        bands.append((start, len(k), int(k[start])))
    return bands


def open_bands(mask: np.ndarray, bands: list[tuple[int, int, int]]) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """`mask` with each band of rows opened by its kernel (module docstring); each band only
    over the columns where it has pixels (and a kernel's margin). Also returns a rectangle
    (x, y, w, h) outside which the result has no pixel (for the next stages: speed)."""
    H, W = mask.shape
    if not bands:
        return mask, (0, 0, W, H)
    a0 = bands[0][0]
    x, y, w, h = cv2.boundingRect(mask[a0:])
    out = np.zeros_like(mask)
    if w == 0:
        return out, (0, 0, 0, 0)
    # single-pixel holes first (noise inside a dark blob): the wide opening below would widen
    # one next to the blob's outline into a notch
    y0, y1, x0, x1 = a0 + max(y - 2, 0), min(a0 + y + h + 2, H), max(x - 2, 0), min(x + w + 2, W)   # 2 px: the
    # closing's dilation stays inside, its erosion takes it back
    mask = mask.copy()
    mask[y0:y1, x0:x1] = cv2.morphologyEx(mask[y0:y1, x0:x1], cv2.MORPH_CLOSE, _K3)
    ry0, ry1, rx0, rx1 = H, 0, W, 0                                   # where `out` got pixels
    for a, b, k in bands:
        if b <= y0 or a >= y1:
            continue                         # (no pixel outside rows y0..y1: nothing to open)
        bx, by, bw, bh = cv2.boundingRect(mask[a:b])
        if bw == 0:
            continue
        s0, s1 = max(a - k, 0), min(b + k, H)
        c0, c1 = max(bx - k, 0), min(bx + bw + k, W)
        # (outside the image counts as no pixel: a line along the image's border goes as well)
        opened = cv2.morphologyEx(mask[s0:s1, c0:c1], cv2.MORPH_OPEN, _rect(k), borderType=cv2.BORDER_CONSTANT,
                                  borderValue=0)
        out[a:b, c0:c1] = opened[a - s0:b - s0]
        ry0, ry1, rx0, rx1 = min(ry0, a), max(ry1, b), min(rx0, c0), max(rx1, c1)
    return out, ((rx0, ry0, rx1 - rx0, ry1 - ry0) if ry1 > ry0 else (0, 0, 0, 0))


def extend_base(low: np.ndarray, has: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """The base's columns `cols` (of a blob's bounding box, sorted) and the columns beside them
    whose lowest pixel (`low`; `has`: the column has one) lies on the line through the base's
    (within BASE_LINE_TOL_PX, gaps of up to BASE_LINE_GAP columns): a thin dark line along the
    floor under a box's base (a grout line, a seam, slightly slanted) is part of the blob where
    it shows below the base, and the lowest rows are then a part of the base only."""
    n = low.size
    lo, hi = int(cols[0]), int(cols[-1])
    g = BASE_LINE_GAP + 1
    if lo < BASE_LINE_EXT and n - 1 - hi < BASE_LINE_EXT:
        return cols                                     # no room beside it for an extension
    x = cols.astype(np.float64)
    y = low[cols].astype(np.float64)
    k = float(x.size)
    sx, sy = float(x.sum()), float(y.sum())
    sxx = float(x @ x) - sx * sx / k
    if sxx <= 0.0:
        return cols
    slope = (float(x @ y) - sx * sy / k) / sxx
    if abs(slope) > BASE_LINE_MAX_SLOPE:
        return cols                                     # not along a line of the floor's rows
    xm, ym = sx / k, sy / k

    def on_line(c: int) -> bool:
        return bool(has[c]) and abs(float(low[c]) - (ym + slope * (c - xm))) <= BASE_LINE_TOL_PX

    # (speed: most bases have nothing on their line beside them)
    if not (any(on_line(c) for c in range(max(lo - g, 0), lo))
            or any(on_line(c) for c in range(hi + 1, min(hi + 1 + g, n)))):
        return cols
    on = has & (np.abs(low - (ym + slope * (np.arange(n) - xm))) <= BASE_LINE_TOL_PX)
    off = ~on

    def reach(seg: np.ndarray) -> int:                  # columns until the first run of g off ones
        if seg.size < g:
            return int(seg.size)
        run = np.ones(seg.size - g + 1, bool)
        for i in range(g):
            run &= seg[i:seg.size - g + 1 + i]
        return int(np.argmax(run)) if run.any() else int(seg.size)

    left, right = reach(off[:lo][::-1]), reach(off[hi + 1:])
    # (a short stretch on the line is the start of a side face's base rising away from it)
    lo -= left if left >= BASE_LINE_EXT else 0
    hi += right if right >= BASE_LINE_EXT else 0
    if lo == int(cols[0]) and hi == int(cols[-1]):
        return cols
    sel = np.zeros(n, bool)
    sel[cols] = True
    sel[lo:hi + 1] |= on[lo:hi + 1]
    return np.flatnonzero(sel)


class Checks:
    """The robust method's per-blob measurement and checks (module docstring)."""

    def __init__(self, model: CameraModel, cfg):
        self.model, self.cfg = model, cfg
        self._k3 = np.ones((3, 3), np.uint8)
        self._k5 = np.ones((5, 5), np.uint8)

    def blob(self, geo, gray: np.ndarray, fit, local: np.ndarray, area: int, bbox, centroid, contour,
             first_row: int):
        cfg = self.cfg
        bx, by, bw, bh = bbox
        # the base's columns: blur and noise make a straight base ragged (its lowest row alone
        # would be a few columns), so the base is the densest 3-row band of the columns' lowest
        # pixels within BASE_BAND_PX of the blob's lowest row (the lowest of those nearly as dense)
        # (speed: `local` is 0 or 255, so argmax finds each column's first blob pixel; each
        # column's first and last are found once here, and step_widths takes them)
        has = local.any(axis=0)
        top_all = np.argmax(local, axis=0)
        low_all = bh - 1 - np.argmax(local[::-1], axis=0)
        low = np.where(has, low_all, -10)
        # the columns whose lowest pixel is in each row (3-row sums of them below: the counts)
        pad = np.zeros(bh + 2, np.int64)
        pad[1:] = np.bincount(low_all[has], minlength=bh + 1)[:bh + 1]
        c3 = pad[:-2] + pad[1:-1] + pad[2:]                          # c3[r]: rows r - 1 .. r + 1
        rs = np.arange(bh - 1, max(bh - 1 - max(BASE_BAND_PX, int(BASE_SEARCH_SHARE * bh)), -1), -1)
        counts = c3[rs]                                              # from the lowest row up
        top_count = int(counts.max())
        if np.count_nonzero(low == bh - 1) >= 0.6 * top_count:                      # a clean, straight base
            cols = np.flatnonzero(low >= bh - cfg.base_band_px) + bx
            # a straight base a pixel off the image's rows (blur, the JPEG's blocks) steps up by a
            # row in long runs: those runs are the base too (a side face's base rises a row every
            # few columns: its runs are short)
            up = np.flatnonzero(np.diff(np.concatenate(([0], (low == bh - 1 - cfg.base_band_px).astype(np.int8), [0]))))
            long_runs = [(a, b) for a, b in zip(up[::2], up[1::2]) if b - a >= max(STEP_RUN_PX, cols.size // 4)]
            if long_runs:
                cols = np.sort(np.concatenate([cols] + [np.arange(a, b) + bx for a, b in long_runs]))
        else:
            dense = np.flatnonzero(counts >= 0.8 * top_count)
            r_best = int(rs[dense[0]]) if dense.size else bh - 1                   # the lowest dense band
            # ... unless the outline goes on down from it to the lowest row as a shallow,
            # unbroken ramp: a turned box's front edge (its nearest corner the base; the band a
            # grout line along its far end), not a streak (steep) below it
            below = np.flatnonzero(low > r_best + 1)
            if below.size:
                span = int(below[-1] - below[0]) + 1
                if (below.size >= RAMP_FILL * span and bh - 1 - r_best <= RAMP_MAX_SLOPE * span
                        and span >= RAMP_WIDTH_SHARE * bw):
                    r_best = bh - 1
            cols = np.flatnonzero(np.abs(low - r_best) <= max(1, cfg.base_band_px - 1)) + bx
        if cols.size >= BASE_LINE_MIN:
            cols = extend_base(low, has, cols - bx) + bx
        ends: list = []

        def row_ends() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            """(rows the blob has, its first and last pixel in each), of its bounding box; once."""
            if not ends:
                ends.extend((local.any(axis=1), np.argmax(local, axis=1), bw - 1 - np.argmax(local[:, ::-1], axis=1)))
            return ends[0], ends[1], ends[2]
        # the edge is measured where the base is lowest (a turned box's base slopes up from its
        # nearest corner): the base columns within a row of the lowest of them
        low_cols = cols[low[cols - bx] >= low[cols - bx].max() - 1] if cols.size else cols
        # (the base's row: the lowest of its columns' lowest pixels, maybe above a streak below it)
        base_v = by + int(low[low_cols - bx].max()) if low_cols.size else by + bh - 1
        v_edge = self.base_edge(gray, bbox, low_cols, base_v) if cfg.refine_base else None
        if v_edge is None and base_v < by + bh - 1:
            v_edge = base_v + 0.5                       # the lower edge of the base's row
        b = geo.blob(area, bbox, centroid, cols, contour, v_edge)
        if b is None:
            return None
        if cfg.max_edge_px > 0:
            # a box's base is a step, a shadow's edge a ramp; the robot's own shadow has the
            # image's last row for a base: its far side, then, must be sharper still
            # a box's sides are its vertical edges, steps as sharp as its base; a darker patch of
            # the floor (a plank's tone in a dim corner, a shadow on it) ends in a ramp of light
            # or along a slanting seam, which a row crosses over many pixels
            b.edge_px, b.side_px = self.step_widths(gray, bbox, first_row, b.base_cut, has, top_all, low_all,
                                                    row_ends())
            limit = cfg.max_edge_px * (CUT_EDGE_SHARE if b.base_cut else 1.0)
            if b.edge_px is not None and b.edge_px > limit:
                b.rejected = f"soft {'far side' if b.base_cut else 'base'}: a {b.edge_px:.1f} px ramp"
                return b
            if b.side_px is not None and b.side_px > limit:
                b.rejected = f"soft sides: a {b.side_px:.1f} px ramp"
                return b
        if cfg.min_height_m > 0:
            # (a blob cut by the last row stands nearer than the view's edge, as near as the
            # robot's front, CUT_NEAREST_M: it is at most that tall)
            # (the height over the base's own columns: a box stands up from its base, a streak
            # of shadow or a dark plank edge seen along the floor leans away from it)
            top = by + int(top_all[cols - bx].min()) if cols.size else by
            b.height_m = self.height_at_base(CUT_NEAREST_M if b.base_cut else b.distance_m, top)
            # a blob reaching the first binarized row (max_range_m's) may go on above it: it is
            # let off when its base is a clear step (a far box), not when it is a soft one (the
            # far floor, darker under a lamp's fall-off)
            let_off = by <= first_row and b.edge_px is not None and b.edge_px <= CUT_EDGE_SHARE * cfg.max_edge_px
            if b.height_m < cfg.min_height_m and not let_off:
                b.rejected = f"flat: {100 * b.height_m:.1f} cm high at {b.distance_m:.2f} m"
        if cfg.vertical_sides and not b.rejected and not b.base_cut and cfg.min_height_m > 0:
            # a box's outline left and right is its vertical edges (those of its extreme corners,
            # the top face above them); a dark patch of floor between two seams or grain lines
            # (a plank in shadow) has sides that lean toward the horizon's vanishing point
            need = max(MIN_SIDE_ROWS // 2,
                       int(VERTICAL_SHARE * self.height_px(b.distance_m, b.lateral_m, cfg.min_height_m)))
            if bh >= need and self.vertical_side(row_ends(), bbox, gray.shape[1], need) is False:
                b.rejected = f"leaning sides: neither follows a vertical line for {need} rows"
        return b

    def height_px(self, distance_m: float, lateral_m: float, height_m: float) -> float:
        """Rows (px) a vertical edge `height_m` tall standing on the floor point (X, Y) spans."""
        _, v, _ = self.model.project(np.array([[distance_m, lateral_m, 0.0], [distance_m, lateral_m, height_m]]))
        return float(v[0] - v[1])

    def vertical_side(self, row_ends: tuple[np.ndarray, np.ndarray, np.ndarray], bbox, W: int,
                      rows: int) -> bool | None:
        """Does the blob's left or right outline follow the image of a vertical line (its
        vanishing point `v_nadir`) over `rows` consecutive rows, to within VERTICAL_TOL_PX plus
        VERTICAL_SLACK per row? None when neither side can be measured that long (on the
        image's border). `row_ends`: the rows of its bounding box it has, its first and last
        pixel in each (`Checks.blob`)."""
        bx, by, bw, bh = bbox
        has, first, last = row_ends
        r = np.arange(bh, dtype=np.float32)
        tol = VERTICAL_TOL_PX + VERTICAL_SLACK * rows
        k = np.ones((rows, 1), np.uint8)
        measured = False
        for col, border in ((first + bx, 0), (last + bx, W - 1)):
            ok = has & (col != border)
            n_ok = int(np.count_nonzero(ok))
            if n_ok < rows:
                continue
            measured = True
            mid = int(np.flatnonzero(ok)[n_ok // 2])
            slope = float(self.model.vertical_slope(float(col[mid]), float(by + mid)))
            c = (col - slope * (r - mid)).astype(np.float32)
            # the spread of each run of `rows` rows (a row not measured spoils its runs): a max and
            # a min filter along the rows (cv2's, anchored at the middle; the ends count as spoilt)
            hi = cv2.dilate(np.where(ok, c, VERTICAL_SPOIL).astype(np.float32)[:, None], k,
                            borderType=cv2.BORDER_CONSTANT, borderValue=VERTICAL_SPOIL)
            lo = cv2.erode(np.where(ok, c, -VERTICAL_SPOIL).astype(np.float32)[:, None], k,
                           borderType=cv2.BORDER_CONSTANT, borderValue=-VERTICAL_SPOIL)
            if np.any(hi - lo <= tol):
                return True
        return False if measured else None

    # -- size at its distance
    def height_at_base(self, distance_m: float, top_row: int) -> float:
        """Height (m) of the vertical edge standing at forward distance `distance_m` whose top
        is imaged at the upper edge of `top_row` (inf when that ray points above the horizontal
        far enough never to come down to that height)."""
        m = self.model
        y = (top_row - 0.5 - m.cy) / m.f
        s, c = m._s, m._c
        den = c - y * s
        if den <= 1e-9:
            return math.inf
        return m.h - distance_m * (s + y * c) / den

    # -- the outline's step
    def step_widths(self, gray: np.ndarray, bbox, first_row: int, far_side: bool, has: np.ndarray,
                    top_all: np.ndarray, low_all: np.ndarray,
                    row_ends: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
                    ) -> tuple[float | None, float | None]:
        """How wide (px) the step is across the blob's outline: (its near side, its sides).

        The near side is its base (the lowest blob pixel of each column and the floor below it),
        or, for a blob cut by the image's last row, its far side (the highest blob pixel of each
        column and what is above it). The sides (when `row_ends`, (rows the blob has, first and last
        pixel of each row) of its filled mask in its bounding box, is given, and the blob is at
        least MIN_SIDE_ROWS high) are its first and last
        pixel of each row and the floor to the left and to the right of them; a side on the
        image's border has no floor beyond it and is not measured. Each boundary's lines (columns or rows; the middle 80 %, at most EDGE_MAX_COLS)
        are taken in up to EDGE_GROUPS groups of neighbours; each group's mean profile across the
        boundary gives the pixels over which it rises from 20 % to 80 % of its step; a boundary's
        width is a quantile of its groups' widths (EDGE_QUANTILE for a base: a part of it on a
        texture line or in a box's contact shadow does not decide; CUT_EDGE_QUANTILE for a far
        side; SIDE_QUANTILE for a side), and the sides' width the sharper of the two (one may
        touch a shadow or another dark thing). None when it cannot be measured. `has`: the
        columns of the bounding box the blob has; `top_all`, `low_all`: the first and last blob
        row of each of them. All boundaries are measured in one pass (speed)."""
        bx, by, bw, bh = bbox
        H, W = gray.shape
        specs = [self._lines(np.flatnonzero(has), top_all, low_all, by, bx, not far_side, True,
                             H, W, first_row, CUT_EDGE_QUANTILE if far_side else EDGE_QUANTILE)]
        if row_ends is not None and bh >= MIN_SIDE_ROWS:
            rows, first, last = row_ends
            r = np.flatnonzero(rows)
            specs.append(self._lines(r, first, last, bx, by, False, False, H, W, first_row, SIDE_QUANTILE))
            specs.append(self._lines(r, first, last, bx, by, True, False, H, W, first_row, SIDE_QUANTILE))
        got = [s for s in specs if s is not None]
        if not got:
            return None, None
        idx = np.concatenate([s[0] for s in got]) if len(got) > 1 else got[0][0]
        valid = np.concatenate([s[1] for s in got]) if len(got) > 1 else got[0][1]
        offsets = np.cumsum([0] + [s[0].shape[0] for s in got])
        starts = np.concatenate([s[2] + o for s, o in zip(got, offsets)])
        n_groups = [s[2].size for s in got]
        # (np.take on flat indices: the same pixels as gray[rows, cols], a third of the time)
        prof = np.take(gray, idx).astype(np.float32)
        # groups of neighbouring lines: each group's mean profile
        cnt = np.add.reduceat(valid.astype(np.float32), starts, axis=0)
        tot = np.add.reduceat(prof * valid, starts, axis=0)
        have = cnt > 0
        pz = tot / np.maximum(cnt, 1.0)                                # the mean profile, 0 where no sample
        ins_m = have & _EDGE_IN[None, :]
        out_m = have & _EDGE_OUT[None, :]
        # the inside level: the 3 deepest valid samples; the outside one: the 3 farthest
        rank_in = np.cumsum(ins_m, axis=1)
        rank_out = np.cumsum(out_m[:, ::-1], axis=1)[:, ::-1]
        lo_m = ins_m & (rank_in <= 3)
        hi_m = out_m & (rank_out <= 3)
        n_lo, n_hi = lo_m.sum(axis=1), hi_m.sum(axis=1)
        ok = (ins_m.sum(axis=1) >= 3) & (out_m.sum(axis=1) >= 3)
        lo = (pz * lo_m).sum(axis=1) / np.maximum(n_lo, 1)
        hi = (pz * hi_m).sum(axis=1) / np.maximum(n_hi, 1)
        step = hi - lo
        qn = np.where(have, (pz - lo[:, None]) / np.where(step > 2.0, step, 1.0)[:, None], -np.inf)
        qn = np.maximum.accumulate(np.clip(qn, -1.0, 2.0), axis=1)             # rising inside -> outside
        # the 20-80 % rise's width: the samples (1 px apart) strictly inside it, plus one
        rises = ok & (step > 2.0) & (qn[:, -1] >= 0.8) & (np.min(np.where(have, qn, 2.0), axis=1) <= 0.2)
        inner = ((qn > 0.2) & (qn < 0.8) & have).sum(axis=1) + 1.0
        widths = np.where(rises, inner, math.inf)
        out: list[float | None] = []
        g0 = 0
        for s, n in zip(got, n_groups):
            w = np.sort(widths[g0:g0 + n][ok[g0:g0 + n]])
            g0 += n
            out.append(float(w[min(int(s[3] * w.size), w.size - 1)]) if w.size else None)   # inf stays inf
        it = iter(out)
        res = [next(it) if s is not None else None for s in specs]
        near = res[0]
        sides = [w for w in res[1:] if w is not None]
        return near, (min(sides) if sides else None)

    @staticmethod
    def _lines(lines: np.ndarray, first: np.ndarray, last: np.ndarray, at: int, fixed0: int, outward_plus: bool,
               vertical: bool, H: int, W: int, first_row: int, quantile: float):
        """One boundary's samples: (flat pixel indices (n, 2 EDGE_WINDOW_PX + 1), valid, group
        starts, quantile), or None (fewer than 3 lines). `lines`: the blob's lines (columns of its
        bounding box for a vertical profile, rows for a horizontal one); `first`, `last`: the
        blob's first and last pixel along each line (relative to `at`, the box's origin along the
        profile); `fixed0`: the box's origin across it; `outward_plus`: outside is past `last`
        (below, to the right), else before `first` (above, to the left). In the order inside ->
        outside: d is the distance outside the boundary (px)."""
        if lines.size < 3:
            return None
        q = lines.size // 10
        lines = lines[q:lines.size - q]                                # the middle 80 % of the lines
        if lines.size > EDGE_MAX_COLS:
            lines = lines[_spread(lines.size, EDGE_MAX_COLS)]
        f, la = first[lines], last[lines]
        extent = la - f + 1
        d = _EDGE_D
        pos = ((at + la)[:, None] + d[None, :]) if outward_plus else ((at + f)[:, None] - d[None, :])
        inside = _EDGE_OUT[None, :] | (-d[None, :] < extent[:, None])
        fixed = (fixed0 + lines)[:, None]
        if vertical:
            valid = (pos >= first_row) & (pos < H) & inside
            idx = np.clip(pos, 0, H - 1) * W + fixed
        else:
            valid = (pos >= 0) & (pos < W) & inside
            idx = fixed * W + np.clip(pos, 0, W - 1)
        return idx, valid, _group_starts(lines.size, min(EDGE_GROUPS, lines.size // 3)), quantile

    # -- the base edge, measured
    def base_edge(self, gray: np.ndarray, bbox, cols: np.ndarray, base_v: int) -> float | None:
        """Row (continuous) of the base edge at half contrast near the base's row `base_v` (over
        its columns `cols`), or None (base on the last rows, no clear step)."""
        bx, by, bw, bh = bbox
        H = gray.shape[0]
        if base_v >= H - 3 or cols.size == 0:
            return None
        lo, hi = int(cols.min()), int(cols.max())
        q = (hi - lo) // 4
        c0, c1 = lo + q, hi - q + 1
        r0, r1 = max(base_v - REFINE_ROWS, by), min(base_v + REFINE_ROWS, H - 1)
        # (the row means as Python floats: the loop below is over a few of them; same values
        # as numpy's mean, sum / count)
        prof = (gray[r0:r1 + 1, c0:c1].sum(axis=1, dtype=np.float64) / (c1 - c0)).tolist()
        i_base = base_v - r0
        above = prof[:max(i_base - 2, 0)]
        below = prof[min(i_base + 4, len(prof)):]
        if len(above) < 2 or len(below) < 2:
            return None
        level_in, level_floor = float(np.sum(above) / len(above)), float(np.sum(below) / len(below))
        if level_floor - level_in < 8.0:
            return None
        mid = 0.5 * (level_in + level_floor)
        best = None
        for i in range(len(prof) - 1):
            if prof[i] < mid <= prof[i + 1]:
                v = r0 + i + (mid - prof[i]) / (prof[i + 1] - prof[i])
                if best is None or abs(v - (base_v + 0.5)) < abs(best - (base_v + 0.5)):
                    best = v
        if best is None or abs(best - (base_v + 0.5)) > REFINE_MAX_SHIFT_PX:
            return None
        return float(best)
