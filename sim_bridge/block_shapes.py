"""Block meshes: moon, cube, star and pentagon as extruded outlines.

Visual meshes are the exact (possibly concave) prisms so the four shapes look different in the
camera; collision uses the convex hull of the same vertices, which is what pybullet does for any
dynamic mesh body (Language-Table's own .obj blocks included).
"""
from __future__ import annotations

import math

import numpy as np

from sim_bridge import constants as C


def _scale_to_footprint(outline: np.ndarray, size: tuple[float, float]) -> np.ndarray:
    """Scale an (N, 2) outline to the footprint size and centre its area centroid on 0."""
    span = outline.max(axis=0) - outline.min(axis=0)
    pts = outline * (np.asarray(size) / span)
    x, y = pts[:, 0], pts[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2.0
    cx = ((x + xn) * cross).sum() / (6.0 * area)
    cy = ((y + yn) * cross).sum() / (6.0 * area)
    return pts - np.array([cx, cy])


def outline(shape: str) -> tuple[np.ndarray, str]:
    """(N, 2) counter-clockwise outline of a block footprint and its triangulation kind."""
    size = C.BLOCK_FOOTPRINTS[shape]
    if shape == "cube":
        pts = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
        return _scale_to_footprint(pts, size), "fan"
    if shape == "pentagon":
        a = [math.pi / 2 + 2 * math.pi * k / 5 for k in range(5)]
        pts = np.array([[math.cos(t), math.sin(t)] for t in a])
        return _scale_to_footprint(pts, size), "fan"
    if shape == "star":
        a = [math.pi / 2 + math.pi * k / 5 for k in range(10)]
        r = [1.0 if k % 2 == 0 else 0.45 for k in range(10)]
        pts = np.array([[ri * math.cos(t), ri * math.sin(t)] for t, ri in zip(a, r)])
        return _scale_to_footprint(pts, size), "fan"
    if shape == "moon":
        # Crescent: outer half-ellipse, then inner half-ellipse back; horns at +-x.
        n = 12
        t = np.linspace(0.0, math.pi, n)
        outer = np.stack([np.cos(t), np.sin(t)], axis=1)
        inner = np.stack([np.cos(t[::-1]) * 0.999, 0.45 * np.sin(t[::-1])], axis=1)
        pts = np.concatenate([outer, inner])  # ccw outer arc, then the inner arc back
        return _scale_to_footprint(pts, size), "strip"
    raise ValueError(f"unknown block shape {shape!r}; valid: {C.SHAPES}")


def _triangles(n: int, kind: str) -> list[tuple[int, int, int]]:
    """Top-face triangles over outline indices (fan from a centre vertex n, or crescent strip)."""
    if kind == "fan":
        return [(n, i, (i + 1) % n) for i in range(n)]
    half = n // 2  # outer i pairs with inner n-1-i
    tris = []
    for i in range(half - 1):
        o0, o1, i0, i1 = i, i + 1, n - 1 - i, n - 2 - i
        tris += [(o0, o1, i1), (o0, i1, i0)]
    return tris


def prism_mesh(shape: str) -> dict:
    """Visual mesh of the extruded block: vertices, indices, normals (flat-shaded top and sides)."""
    pts, kind = outline(shape)
    h = C.BLOCK_HEIGHT / 2.0
    n = len(pts)
    verts, normals, idx = [], [], []
    top = [[x, y, h] for x, y in pts] + [[0.0, 0.0, h]]
    verts += top
    normals += [[0.0, 0.0, 1.0]] * len(top)
    for a, b, c in _triangles(n, kind):
        # orient each top triangle upward whatever the outline winding
        pa, pb, pc = (np.array(top[k]) for k in (a, b, c))
        up = np.cross(pb - pa, pc - pa)[2] > 0
        idx += [a, b, c] if up else [a, c, b]
    for i in range(n):
        p0, p1 = pts[i], pts[(i + 1) % n]
        edge = p1 - p0
        nrm = np.array([edge[1], -edge[0]])
        nrm = nrm / (np.linalg.norm(nrm) + 1e-12)
        mid = (p0 + p1) / 2
        if np.dot(nrm, mid) < 0:  # outward for star-shaped outlines
            nrm = -nrm
        base = len(verts)
        verts += [[p0[0], p0[1], h], [p1[0], p1[1], h], [p1[0], p1[1], -h], [p0[0], p0[1], -h]]
        normals += [[nrm[0], nrm[1], 0.0]] * 4
        idx += [base, base + 2, base + 1, base, base + 3, base + 2]
        idx += [base, base + 1, base + 2, base, base + 2, base + 3]  # two-sided: no culling holes
    return {"vertices": verts, "indices": idx, "normals": normals}


def hull_vertices(shape: str) -> list[list[float]]:
    """Prism corner vertices for the (convex-hull) collision shape."""
    pts, _ = outline(shape)
    h = C.BLOCK_HEIGHT / 2.0
    return [[x, y, z] for x, y in pts for z in (-h, h)]


def footprint_polygon(shape: str, xy, yaw: float) -> np.ndarray:
    """(N, 2) convex hull of the block footprint placed at xy with yaw (what collides)."""
    pts, _ = outline(shape)
    hull = _convex_hull(pts)
    c, s = np.cos(yaw), np.sin(yaw)
    return hull @ np.array([[c, s], [-s, c]]) + np.asarray(xy, dtype=np.float64)


def _convex_hull(pts: np.ndarray) -> np.ndarray:
    """Monotone-chain convex hull, counter-clockwise."""
    order = sorted(map(tuple, pts))

    def half(points):
        out = []
        for p in points:
            while len(out) >= 2 and _cross(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out[:-1]

    return np.array(half(order) + half(order[::-1]))


def _cross(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def polygons_overlap(a: np.ndarray, b: np.ndarray, margin: float = 0.0) -> bool:
    """Separating-axis test for convex polygons: True unless a gap wider than margin exists."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True) + 1e-12
        pa, pb = a @ normals.T, b @ normals.T  # (Na, E), (Nb, E) projections
        gap = np.maximum(pb.min(0) - pa.max(0), pa.min(0) - pb.max(0))  # (E,)
        if np.any(gap > margin):
            return False
    return True
