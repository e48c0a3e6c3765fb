"""FXAA (fast approximate anti-aliasing) on the CPU, as VTK's FXAA pass computes it.

RenderEngineVtk ends every colour frame with VTK's FXAA pass (vtkOpenGLFXAAPass, its default
options). On a CPU renderer that pass costs more than drawing the frame: it runs its whole
shader for every pixel. `fxaa` computes the same result with numpy and OpenCV, and does the work of the
shader's early exit only once: most pixels have too little contrast around them and are left
as they are, so only the pixels along edges (a few thousand of 307,200) are searched.

For each pixel C with its neighbours N, S, W, E (rows are the image's rows bottom-up, as OpenGL
stores them: N is the row below in the picture) and luminance L = 0.299 R + 0.587 G + 0.114 B
(the shader's weights, OpenCV's RGB -> grey):

1. early exit: left unchanged when max(L) - min(L) over C, N, S, W, E is below
   max(hard_contrast, relative_contrast * max(L));
2. sub-pixel blend: b = min(subpixel_blend_limit, max(0, |mean(L_NSWE) - L_C| / range -
   subpixel_contrast) / (1 - subpixel_contrast)), towards the mean colour of the 3 x 3
   neighbourhood;
3. edge direction: the 3 x 3 second differences across rows against across columns (kernel
   1 -2 1 / 2 -4 2 / 1 -2 1 and its transpose) say whether the edge runs along the row or
   along the column; HC is the
   neighbour across the edge with the larger contrast to C (N or W on a tie);
4. endpoint search, up to `endpoint_search` pixels each way along the edge, on C's line and on
   HC's line (texel centres, clamped to the image): an end is where a sample of C's line is
   nearer in luminance to HC than to C, or a sample of HC's line nearer to C than to HC;
5. edge blend: when the sample of C's line at the nearer end is nearer to HC than to C, C is
   resampled `0.5 - d_near / (d_N + d_P)` of a pixel towards HC (linear interpolation);
6. the result is mix(edge sample, 3 x 3 mean, b), rounded to 8 bits.

Measured against RenderEngineVtk's frames (tests/sim/test_vtk_camera.py): the same within a
grey level or two (the GPU's rounding), and a handful of pixels more where one of the shader's
comparisons is a near tie and goes the other way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

@dataclass(frozen=True)
class FxaaOptions:
    """vtkFXAAOptions' defaults (those RenderEngineVtk uses)."""

    relative_contrast: float = 0.125
    hard_contrast: float = 0.0625
    subpixel_blend_limit: float = 0.75
    subpixel_contrast: float = 0.25
    endpoint_search: int = 12


def candidates(img: np.ndarray, opts: FxaaOptions = FxaaOptions(), *, bgr: bool = False) -> np.ndarray:
    """The pixels step 1 may let through, from the 8-bit luminance (within a grey level of the
    exact one, so the test is loosened by two): a uint8 mask (255 = a candidate), a superset of
    the pixels FXAA changes. `cv2.countNonZero` of it is the work `fxaa` will do."""
    import cv2

    l8 = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if bgr else cv2.COLOR_RGB2GRAY)
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    max8 = cv2.dilate(l8, cross, borderType=cv2.BORDER_REPLICATE)
    rng8p = cv2.add(cv2.subtract(max8, cv2.erode(l8, cross, borderType=cv2.BORDER_REPLICATE)), 2)
    hard8 = int(np.floor(255.0 * opts.hard_contrast))
    return cv2.bitwise_and(cv2.compare(rng8p, hard8, cv2.CMP_GE),
                           cv2.compare(cv2.multiply(rng8p, 1.0 / opts.relative_contrast), max8, cv2.CMP_GE))


def fxaa(img: np.ndarray, opts: FxaaOptions = FxaaOptions(), *, bgr: bool = False,
         mask: np.ndarray | None = None) -> np.ndarray:
    """Anti-alias an (H, W, 3) uint8 image stored bottom-up (OpenGL's row order), RGB (or BGR
    with `bgr`); returns a new uint8 image of the same shape. `mask`: `candidates(img)`, when
    the caller has it already."""
    import cv2

    # The luminance (0..1) of every pixel, in a copy padded by `m` pixels that repeat the border
    # (a texel lookup clamps to the image), and the image padded the same: a lookup is a flat
    # index, one row down (S) `wp` further.
    m = opts.endpoint_search + 2                       # the farthest: the search's last step, across the edge
    L = cv2.cvtColor(img.astype(np.float32), cv2.COLOR_BGR2GRAY if bgr else cv2.COLOR_RGB2GRAY)
    L *= np.float32(1.0 / 255.0)
    Lp = cv2.copyMakeBorder(L, m, m, m, m, cv2.BORDER_REPLICATE).ravel()
    flat = cv2.copyMakeBorder(img, m, m, m, m, cv2.BORDER_REPLICATE).reshape(-1, 3)
    wp = img.shape[1] + 2 * m

    # 1. early exit: the candidates, then the exact test on them alone
    out = img.copy()
    pts = cv2.findNonZero(candidates(img, opts, bgr=bgr) if mask is None else mask)
    if pts is None:
        return out
    pts = pts.reshape(-1, 2).astype(np.int64)         # (x, y), row after row
    xs, ys = pts[:, 0], pts[:, 1]
    c = (ys + m) * wp + (xs + m)                       # C's index
    dy3, dx3 = np.divmod(np.arange(9), 3)
    i3 = c[:, None] + ((dy3 - 1) * wp + (dx3 - 1))     # NW N NE / W C E / SW S SE
    rgb3 = np.take(flat, i3, axis=0).astype(np.float32)          # (n, 9, 3)
    nb = np.take(Lp, i3)
    lNW, lN, lNE, lW, lC, lE, lSW, lS, lSE = nb.T
    lmax = np.maximum(np.maximum(np.maximum(lN, lS), np.maximum(lW, lE)), lC)
    r = lmax - np.minimum(np.minimum(np.minimum(lN, lS), np.minimum(lW, lE)), lC)
    keep = r >= np.maximum(np.float32(opts.relative_contrast) * lmax, np.float32(opts.hard_contrast))
    if not keep.any():
        return out
    ys, xs, c, rgb3, r = ys[keep], xs[keep], c[keep], rgb3[keep], r[keep]
    lNW, lN, lNE, lW, lC, lE, lSW, lS, lSE = nb[keep].T
    n = ys.size
    # 2. sub-pixel blend, towards the 3 x 3 mean colour
    sub = np.maximum(np.float32(0.0), np.abs(np.float32(0.25) * (lN + lS + lW + lE) - lC) / r
                     - np.float32(opts.subpixel_contrast))
    blend = np.minimum(np.float32(opts.subpixel_blend_limit), sub / np.float32(1.0 - opts.subpixel_contrast))
    mean = np.add.reduce(rgb3, axis=1) * np.float32(1.0 / 9.0)
    # 3. the edge's direction, and HC across it
    edge_vert = (np.float32(2.0) * np.abs(-2 * lC + lW + lE) + np.abs(-2 * lN + lNW + lNE)
                 + np.abs(-2 * lS + lSW + lSE)) / np.float32(12.0)
    edge_horz = (np.float32(2.0) * np.abs(-2 * lC + lN + lS) + np.abs(-2 * lW + lNW + lSW)
                 + np.abs(-2 * lE + lNE + lSE)) / np.float32(12.0)
    horz = edge_horz >= edge_vert                      # the edge runs along the row
    hc1, hc2 = np.where(horz, lN, lW), np.where(horz, lS, lE)
    first = np.abs(lC - hc1) >= np.abs(lC - hc2)       # N or W on a tie
    lHC = np.where(first, hc1, hc2)
    sign = np.where(first, -1, 1)                      # towards HC: N (a row up) or W (a column left) is -1
    across = sign * np.where(horz, wp, 1)              # C -> HC
    along = np.where(horz, 1, wp)                      # one pixel along the edge
    # 4. endpoint search on C's line and HC's line, each way: k is the step of the end
    #    (endpoint_search + 1 when none was found), l_c C's line there. The first steps for
    #    every pixel at once, then the rest for those still on their edge.
    S = opts.endpoint_search
    rows = np.arange(n)
    k, l_c = {}, {}
    for way in (-1, 1):
        k[way] = np.full(n, S + 1)
        l_c[way] = np.zeros(n, dtype=np.float32)
        todo = rows
        for a, b in ((1, min(3, S)), (4, S)):
            if a > b or todo.size == 0:
                continue
            steps = np.arange(a, b + 1)
            i = c[todo, None] + (way * steps) * along[todo, None]
            lc, lh = np.take(Lp, i), np.take(Lp, i + across[todo, None])
            c0, hc0 = lC[todo, None], lHC[todo, None]
            end = (np.abs(lh - hc0) > np.abs(lh - c0)) | (np.abs(lc - c0) > np.abs(lc - hc0))
            found, j = end.any(axis=1), end.argmax(axis=1)
            k[way][todo[found]] = a + j[found]
            l_c[way][todo] = lc[np.arange(todo.size), np.where(found, j, steps.size - 1)]
            todo = todo[~found]
    k_n, k_p = k[-1], k[1]
    # 5. the edge blend: C resampled towards HC
    dist = np.minimum(k_n, k_p).astype(np.float32)
    l_near = np.where(k_n < k_p, l_c[-1], l_c[1])
    need = np.abs(l_near - lHC) < np.abs(l_near - lC)
    offset = np.float32(0.5) - dist / (k_n + k_p).astype(np.float32)
    rgbC = rgb3[:, 4]
    to_hc = np.where(horz, 3, 1) * sign                # N, S, W or E of the 3 x 3
    rgbHC = rgb3[rows, 4 + to_hc]
    wgt = np.where(need, offset, np.float32(0.0))[:, None]
    edge = rgbC + (rgbHC - rgbC) * wgt
    # 6. mix with the sub-pixel blend, to 8 bits
    res = edge + (mean - edge) * blend[:, None]
    out[ys, xs] = np.clip(np.rint(res), 0, 255).astype(np.uint8)
    return out
