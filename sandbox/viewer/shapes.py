"""Triangle meshes of the obstacle shapes in their body frames (host side, built once)."""

from __future__ import annotations

import numpy as np

__all__ = ["obstacle_mesh"]


def _sphere(radius: float, rings: int = 16, segments: int = 32, stretch=None):
    """UV sphere; ``stretch(points)`` may move the two hemispheres apart (a capsule)."""
    theta = np.linspace(0.0, np.pi, rings + 1)
    phi = np.linspace(0.0, 2 * np.pi, segments + 1)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    normals = np.stack([np.sin(t) * np.cos(p), np.cos(t), np.sin(t) * np.sin(p)], axis=-1).reshape(-1, 3)
    points = radius * normals
    if stretch is not None:
        points = stretch(points, normals)
    idx = np.arange((rings + 1) * (segments + 1)).reshape(rings + 1, segments + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    tris = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return points, normals, tris


def _box(half):
    points, normals, tris = [], [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            n = np.zeros(3)
            n[axis] = sign
            u, v = np.eye(3)[(axis + 1) % 3], np.eye(3)[(axis + 2) % 3]
            corners = [n * half + su * u * half + sv * v * half for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            base = len(points)
            points += corners
            normals += [n] * 4
            tris += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    return np.array(points), np.array(normals), np.array(tris)


def obstacle_mesh(obstacle, extent: float):
    """``(points, normals, triangles)`` of an :class:`~sandbox.obstacles.Obstacle` in its body frame.

    Args:
        obstacle: the obstacle.
        extent: size of the scene [m]; an infinite plane is drawn as a square this many times across.
    """
    kind = obstacle.type
    if kind == "sphere":
        return _sphere(obstacle.radius)
    if kind == "box":
        return _box(obstacle.half)
    if kind == "capsule":
        axis, half = obstacle.axis, obstacle.half[0]
        # a sphere whose upper and lower halves (along the capsule axis) move apart by the axis length
        rot = _frame(axis)

        def stretch(points, normals):
            along = normals @ rot[:, 1]
            return points @ rot.T + np.sign(along)[:, None] * half * axis
        points, normals, tris = _sphere(obstacle.radius, rings=17, stretch=stretch)
        return points, normals @ rot.T, tris
    # plane: a square around the point, facing along the normal
    n = obstacle.axis
    rot = _frame(n)
    u, v = rot[:, 0], rot[:, 2]
    s = 2.0 * extent
    points = np.array([(-u - v), (u - v), (u + v), (-u + v)]) * s
    return points, np.tile(n, (4, 1)), np.array([[0, 1, 2], [0, 2, 3]])


def _frame(y_axis) -> np.ndarray:
    """A rotation whose second column is ``y_axis``."""
    y = np.asarray(y_axis, dtype=np.float64) / np.linalg.norm(y_axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    x = np.cross(y, helper)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=1)
