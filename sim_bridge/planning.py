"""Grid A* in the table plane, used by the experts to route around blocks.

Obstacles are discs. Cells inside a disc are not forbidden but expensive, so a plan always
exists (a start or goal inside a disc simply leaves or enters it by the shortest way) and free
space is preferred whenever there is any.
"""
from __future__ import annotations

import heapq
import math

import numpy as np

RESOLUTION = 0.02
INSIDE_COST = 6.0  # cost multiplier inside an obstacle disc: detours up to ~6x shorter than a pass-through
BOUNDS = ((0.10, 0.65), (-0.35, 0.35))  # blocks can sit slightly outside the effector's board

_NEIGHBOURS = [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)]


class Grid:
    def __init__(self, bounds=BOUNDS, resolution: float = RESOLUTION):
        (self.x0, x1), (self.y0, y1) = bounds
        self.res = resolution
        self.nx = int(math.ceil((x1 - self.x0) / resolution)) + 1
        self.ny = int(math.ceil((y1 - self.y0) / resolution)) + 1
        gx, gy = np.meshgrid(np.arange(self.nx), np.arange(self.ny), indexing="ij")
        self.centres = np.stack([self.x0 + gx * resolution, self.y0 + gy * resolution], axis=-1)  # (nx, ny, 2)

    def cell(self, xy) -> tuple[int, int]:
        i = int(round((xy[0] - self.x0) / self.res))
        j = int(round((xy[1] - self.y0) / self.res))
        return min(max(i, 0), self.nx - 1), min(max(j, 0), self.ny - 1)

    def point(self, cell) -> np.ndarray:
        return self.centres[cell[0], cell[1]].copy()

    def cost_map(self, obstacles, box=None) -> np.ndarray:
        """(nx, ny) per-cell cost: 1 in free space, INSIDE_COST inside any obstacle disc or
        outside `box` ((x0, x1), (y0, y1)) when one is given."""
        inside = np.zeros((self.nx, self.ny), dtype=bool)
        if box is not None:
            (bx0, bx1), (by0, by1) = box
            x, y = self.centres[..., 0], self.centres[..., 1]
            inside |= (x < bx0) | (x > bx1) | (y < by0) | (y > by1)
        for xy, radius in obstacles:
            d2 = ((self.centres - np.asarray(xy)) ** 2).sum(axis=-1)
            inside |= d2 < radius * radius
        return np.where(inside, INSIDE_COST, 1.0)


GRID = Grid()


def segment_clear(a, b, obstacles, step: float = 0.005, box=None) -> bool:
    """True when the straight segment a->b stays outside every obstacle disc (and in `box`)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = max(2, int(np.linalg.norm(b - a) / step) + 1)
    pts = a + (b - a) * np.linspace(0.0, 1.0, n)[:, None]  # (n, 2)
    if box is not None:
        (bx0, bx1), (by0, by1) = box
        # only the part of the segment leaving the box counts (start or goal may lie outside)
        outside = (pts[:, 0] < bx0) | (pts[:, 0] > bx1) | (pts[:, 1] < by0) | (pts[:, 1] > by1)
        ends_out = outside[0] or outside[-1]
        if outside[1:-1].any() and not ends_out:
            return False
    for xy, radius in obstacles:
        if np.any(((pts - np.asarray(xy)) ** 2).sum(axis=1) < radius * radius):
            return False
    return True


def plan_path(start, goal, obstacles, grid: Grid = GRID, box=None) -> list[np.ndarray]:
    """Waypoints from start to goal (start excluded, goal included) around obstacle discs,
    preferring to stay inside `box` when one is given."""
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    if segment_clear(start, goal, obstacles, box=box):
        return [goal]
    cost = grid.cost_map(obstacles, box)
    s, g = grid.cell(start), grid.cell(goal)
    best = {s: 0.0}
    parent = {s: None}
    frontier = [(0.0, s)]
    while frontier:
        _, cur = heapq.heappop(frontier)
        if cur == g:
            break
        base = best[cur]
        for di, dj in _NEIGHBOURS:
            ni, nj = cur[0] + di, cur[1] + dj
            if not (0 <= ni < grid.nx and 0 <= nj < grid.ny):
                continue
            step = math.sqrt(di * di + dj * dj) * cost[ni, nj]
            new = base + step
            if new < best.get((ni, nj), math.inf):
                best[(ni, nj)] = new
                parent[(ni, nj)] = cur
                h = math.hypot(ni - g[0], nj - g[1])
                heapq.heappush(frontier, (new + h, (ni, nj)))
    if g not in parent:
        return [goal]
    cells = []
    cur = g
    while cur is not None:
        cells.append(cur)
        cur = parent[cur]
    points = [grid.point(c) for c in reversed(cells)][1:-1] + [goal]
    return _shortcut(start, points, obstacles, box)


def _shortcut(start, points, obstacles, box=None) -> list[np.ndarray]:
    """Drop waypoints reachable in a straight obstacle-free line (greedy from the start)."""
    out, here, k = [], start, 0
    while k < len(points):
        far = k
        for m in range(len(points) - 1, k, -1):
            if segment_clear(here, points[m], obstacles, box=box):
                far = m
                break
        out.append(points[far])
        here, k = points[far], far + 1
    return out
