"""Fallback path search: A* on an occupancy grid of keep-out discs, from the robot to the goal.

Used when no smooth detour around the default path clears the obstacles from where the robot
stands (e.g. an obstacle hidden behind another one shows up late, on the side the robot chose).
Cells inside any keep-out disc are blocked; a step costs its length times
(1 + `deviation_weight` * distance to the default path, capped at 1 m), so the path found hugs
and rejoins the default path where it can. The cell path is then shortened by line-of-sight
(string pulling) with the discs checked on every kept segment. Pure numpy + heapq, no I/O.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from shared.geometry import distance_to_polyline


def segment_clear(a: np.ndarray, b: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> bool:
    """Does the segment a-b stay outside every disc?"""
    if len(centres) == 0:
        return True
    ab = b - a
    L2 = float(ab @ ab)
    t = np.clip(((centres - a) @ ab) / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(centres))
    foot = a + t[:, None] * ab
    return bool(np.all(np.linalg.norm(centres - foot, axis=1) >= radii - 1e-9))


def plan_grid(start, goal, centres, radii, default_points, *, cell_m: float = 0.04,
              border_m: float = 1.0, deviation_weight: float = 2.0,
              start_free_m: float = 0.12, max_cells: int = 200_000,
              goal_within_m: float = 0.0) -> np.ndarray | None:
    """A path (N, 2) in W from `start` to `goal` outside the discs, or None when there is none.

    `start_free_m`: cells this close to the start are never blocked (the robot may stand just
    inside a disc whose estimate grew; it may walk out of it). `goal_within_m`: when the goal's
    cell is inside a disc, the path ends instead at the free cell nearest the goal within this
    distance of it (a goal is reached within a tolerance); 0: the goal or nothing."""
    start = np.asarray(start, dtype=float)
    goal = np.asarray(goal, dtype=float)
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    radii = np.asarray(radii, dtype=float).reshape(-1)
    pts = np.vstack([start, goal, np.asarray(default_points, dtype=float).reshape(-1, 2)])
    if len(centres):
        pts = np.vstack([pts, centres - radii[:, None], centres + radii[:, None]])
    lo = pts.min(axis=0) - border_m
    hi = pts.max(axis=0) + border_m
    nx, ny = (np.ceil((hi - lo) / cell_m).astype(int) + 1)
    if nx * ny > max_cells:
        cell_m = math.sqrt((hi - lo).prod() / max_cells) * 1.05
        nx, ny = (np.ceil((hi - lo) / cell_m).astype(int) + 1)
    xs = lo[0] + cell_m * np.arange(nx)
    ys = lo[1] + cell_m * np.arange(ny)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    P = np.stack([X, Y], axis=-1)
    blocked = np.zeros((nx, ny), dtype=bool)
    for c, r in zip(centres, radii):
        blocked |= np.hypot(X - c[0], Y - c[1]) < r
    blocked &= np.hypot(X - start[0], Y - start[1]) > start_free_m
    # deviation from the default path, per cell (vectorised over segments)
    dp = np.asarray(default_points, dtype=float).reshape(-1, 2)
    dev = np.full((nx, ny), np.inf)
    if len(dp) == 1:
        dev = np.hypot(X - dp[0, 0], Y - dp[0, 1])
    for a, b in zip(dp[:-1], dp[1:]):
        ab = b - a
        L2 = float(ab @ ab)
        t = np.clip(((P - a) @ ab) / L2, 0.0, 1.0) if L2 > 0 else np.zeros((nx, ny))
        dev = np.minimum(dev, np.linalg.norm(P - (a + t[..., None] * ab), axis=-1))
    weight = 1.0 + deviation_weight * np.minimum(dev, 1.0)

    def cell_of(p):
        return (int(np.clip(round((p[0] - lo[0]) / cell_m), 0, nx - 1)),
                int(np.clip(round((p[1] - lo[1]) / cell_m), 0, ny - 1)))

    s_cell, g_cell = cell_of(start), cell_of(goal)
    if blocked[g_cell]:
        near = ~blocked & (np.hypot(X - goal[0], Y - goal[1]) <= goal_within_m)
        if not near.any():
            return None
        d = np.where(near, np.hypot(X - goal[0], Y - goal[1]), np.inf)
        i, j = np.unravel_index(int(np.argmin(d)), d.shape)
        g_cell, goal = (int(i), int(j)), P[i, j].copy()
    steps = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)]
    lengths = [cell_m * math.hypot(dx, dy) for dx, dy in steps]
    g_cost = {s_cell: 0.0}
    parent: dict[tuple[int, int], tuple[int, int]] = {}
    gx, gy = g_cell

    def h(c):
        return cell_m * math.hypot(c[0] - gx, c[1] - gy)

    heap = [(h(s_cell), 0.0, s_cell)]
    closed = set()
    found = False
    while heap:
        _f, g, c = heapq.heappop(heap)
        if c in closed:
            continue
        if c == g_cell:
            found = True
            break
        closed.add(c)
        cx, cy = c
        for (dx, dy), step in zip(steps, lengths):
            n = (cx + dx, cy + dy)
            if not (0 <= n[0] < nx and 0 <= n[1] < ny) or blocked[n] or n in closed:
                continue
            if dx and dy and (blocked[cx + dx, cy] or blocked[cx, cy + dy]):
                continue                     # no corner cutting between blocked cells
            ng = g + step * 0.5 * (weight[c] + weight[n])
            if ng < g_cost.get(n, math.inf):
                g_cost[n] = ng
                parent[n] = c
                heapq.heappush(heap, (ng + h(n), ng, n))
    if not found:
        return None
    cells = [g_cell]
    while cells[-1] != s_cell:
        cells.append(parent[cells[-1]])
    cells.reverse()
    path = np.array([[xs[i], ys[j]] for i, j in cells])
    path[0], path[-1] = start, goal
    return shortcut(path, centres, radii, default_points, max_dev_gain=0.02)


def shortcut(path: np.ndarray, centres: np.ndarray, radii: np.ndarray, default_points,
             max_dev_gain: float = 0.02) -> np.ndarray:
    """String pulling: from each kept vertex, jump to the farthest later vertex in line of
    sight (clear of the discs) whose straight segment strays no farther from the default path
    than the cell path does (plus `max_dev_gain`)."""
    out = [path[0]]
    i = 0
    n = len(path)
    devs = np.array([distance_to_polyline(p, default_points) for p in path])
    while i < n - 1:
        j_best = i + 1
        for j in range(n - 1, i + 1, -1):
            a, b = path[i], path[j]
            if not segment_clear(a, b, centres, radii):
                continue
            mids = a + (b - a) * np.linspace(0.0, 1.0, 9)[1:-1, None]
            limit = max(devs[i:j + 1].max(), 0.0) + max_dev_gain
            if all(distance_to_polyline(m, default_points) <= limit for m in mids):
                j_best = j
                break
        out.append(path[j_best])
        i = j_best
    return np.asarray(out)
