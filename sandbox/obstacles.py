"""Obstacles: scene geometry that particles collide with, and that the viewer draws.

Each :class:`Obstacle` is a shape described in its own body frame plus a
kinematic :class:`~sandbox.motion.MotionPath`. :meth:`Obstacle.pose_at`
gives the pose at a time: ``x_world = center + rotation @ q_body``. Body
frames are aligned with the world at t = 0 (a box is axis-aligned until a
turning motion turns it). The collision kernels live beside this module,
in :mod:`sandbox.collision`; the numpy :meth:`Obstacle.signed_distance`
here is the same geometry for tests, tools and the viewer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .motion import MotionPath

__all__ = ["Obstacle", "ObstaclePose", "obstacles_from_scene", "SPHERE", "PLANE", "BOX", "CAPSULE", "KINDS"]

SPHERE, PLANE, BOX, CAPSULE = 0, 1, 2, 3
KINDS = {"sphere": SPHERE, "plane": PLANE, "box": BOX, "capsule": CAPSULE}


@dataclass(frozen=True)
class ObstaclePose:
    """Where an obstacle is: ``x_world = center + rotation @ q_body``."""

    center: np.ndarray    # (3,) [m]
    rotation: np.ndarray  # (3, 3), world from body


class Obstacle:
    """One obstacle of a scene.

    Attributes:
        spec: the frozen scene entry (collision parameters, motion).
        type: ``sphere``, ``plane``, ``box`` or ``capsule``; ``kind`` is its number.
        center: body origin at t = 0 [m]: sphere and box centre, plane point, capsule midpoint.
        axis: plane normal or capsule axis in the body frame (unit vector).
        half: box half edge lengths; for a capsule ``(half length, 0, 0)`` [m].
        radius: sphere or capsule radius [m] (0 otherwise).
        path: the obstacle's motion.
    """

    def __init__(self, spec):
        self.spec, self.type, self.kind = spec, spec.type, KINDS[spec.type]
        self.name = spec.name or spec.type
        self.axis = np.array([0.0, 1.0, 0.0])
        self.half = np.zeros(3)
        self.radius = float(getattr(spec, "radius", 0.0))
        if spec.type == "plane":
            self.center = np.array(spec.point, dtype=np.float64)
            self.axis = np.array(spec.normal, dtype=np.float64) / np.linalg.norm(spec.normal)
        elif spec.type == "capsule":
            a, b = np.array(spec.a, dtype=np.float64), np.array(spec.b, dtype=np.float64)
            self.center = 0.5 * (a + b)
            self.axis = (b - a) / np.linalg.norm(b - a)
            self.half = np.array([0.5 * np.linalg.norm(b - a), 0.0, 0.0])
        else:
            self.center = np.array(spec.center, dtype=np.float64)
            if spec.type == "box":
                self.half = 0.5 * np.array(spec.size, dtype=np.float64)
        self.path = MotionPath(spec.motion, self.center)

    @property
    def moving(self) -> bool:
        return self.path.moving

    def pose_at(self, t: float) -> ObstaclePose:
        """The pose at time ``t`` [s]."""
        rot, d = self.path.transform(t)
        return ObstaclePose(rot @ self.center + d, rot)

    def signed_distance(self, points, t: float = 0.0) -> np.ndarray:
        """Signed distance [m] of world ``points`` (N×3) from the surface at time ``t``: < 0 inside."""
        pose = self.pose_at(t)
        q = (np.atleast_2d(np.asarray(points, dtype=np.float64)) - pose.center) @ pose.rotation
        if self.kind == SPHERE:
            return np.linalg.norm(q, axis=1) - self.radius
        if self.kind == PLANE:
            return q @ self.axis
        if self.kind == BOX:
            e = np.abs(q) - self.half
            return np.linalg.norm(np.maximum(e, 0.0), axis=1) + np.minimum(e.max(axis=1), 0.0)
        s = np.clip(q @ self.axis, -self.half[0], self.half[0])
        return np.linalg.norm(q - s[:, None] * self.axis, axis=1) - self.radius


def obstacles_from_scene(scene) -> list[Obstacle]:
    return [Obstacle(spec) for spec in scene.obstacles]
