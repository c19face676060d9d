"""Kinematic motion shared by pins and obstacles: a rigid transform of time.

A motion maps an object's initial points ``x0`` to ``x(t) = R(t) x0 + d(t)``
(rotation ``R``, translation ``d``), with ``x(0) = x0`` for orbits and
oscillations (keyframes start wherever their first key says). The math is
host-side numpy, evaluated once per step per moving object; the per-particle
work is one small kernel over the moving pins (:class:`PinDriver`).

Pins are driven in two halves around the integrator, so every method sees a
pin move along its path within the step:

1. :meth:`PinDriver.drive` before the step: ``x = x(t)`` and
   ``v = (x(t + dt) - x(t)) / dt``. A pinned particle has no acceleration, so
   every integrator then moves it to ``x(t + dt)`` up to round-off.
2. :meth:`PinDriver.place` after the step: ``x = x(t + dt)`` exactly, with
   the same velocity (Verlet extrapolates from its own history, which lags a
   turning path by a step).
"""

import math

import numpy as np
import taichi as ti

from .scene import KeyframeMotion, Motion, OrbitMotion, OscillateMotion

__all__ = ["MotionPath", "PinDriver", "rotation_matrix", "pin_groups"]


def rotation_matrix(axis, angle: float) -> np.ndarray:
    """Rotation by ``angle`` [rad] about the unit vector along ``axis`` (Rodrigues)."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * kx + (1.0 - math.cos(angle)) * (kx @ kx)


class MotionPath:
    """The rigid transform of one object under a scene ``motion``.

    Args:
        spec: an :class:`~sandbox.scene.OrbitMotion`, ``OscillateMotion`` or
            ``KeyframeMotion``; None for an object at rest.
        reference: the object's centre at t = 0 [m] (a sphere's centre, the
            centroid of a pin group): the pivot of keyframe rotations and the
            point that a non-turning orbit carries around the circle.
    """

    def __init__(self, spec: Motion | None, reference):
        self.spec = spec
        self.reference = np.asarray(reference, dtype=np.float64)

    @property
    def moving(self) -> bool:
        return self.spec is not None

    def transform(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(R, d)`` such that a point starting at ``x0`` is at ``R x0 + d`` at time ``t`` [s]."""
        spec, ref = self.spec, self.reference
        if spec is None:
            return np.eye(3), np.zeros(3)
        if isinstance(spec, OrbitMotion):
            rot = rotation_matrix(spec.axis, self._orbit_angle(spec, t))
            c = np.asarray(spec.center, dtype=np.float64)
            if spec.turn:  # a rigid rotation about the axis: x = c + R (x0 - c)
                return rot, c - rot @ c
            return np.eye(3), rot @ (ref - c) - (ref - c)
        if isinstance(spec, OscillateMotion):
            # d = A (1 - cos(2 pi t / T)) / 2: starts at rest, reaches A at T/2
            return np.eye(3), np.asarray(spec.amplitude) * (0.5 - 0.5 * math.cos(2.0 * math.pi * t / spec.period))
        if isinstance(spec, KeyframeMotion):
            offset, angle = self._keyframe(spec, t)
            rot = rotation_matrix(spec.axis, math.radians(angle))
            pivot = ref if spec.pivot is None else np.asarray(spec.pivot, dtype=np.float64)
            return rot, pivot + offset - rot @ pivot
        raise TypeError(f"unknown motion {spec!r}")

    def apply(self, points, t: float) -> np.ndarray:
        """``points`` (N×3, at t = 0) moved to time ``t``."""
        rot, d = self.transform(t)
        return np.asarray(points, dtype=np.float64) @ rot.T + d

    @staticmethod
    def _orbit_angle(spec: OrbitMotion, t: float) -> float:
        omega = 2.0 * math.pi / spec.period
        ramp = spec.spin_up
        if t < ramp:  # constant angular acceleration from rest: no jolt at the start
            return 0.5 * omega * t * t / ramp
        return omega * (t - 0.5 * ramp)

    @staticmethod
    def _keyframe(spec: KeyframeMotion, t: float) -> tuple[np.ndarray, float]:
        times = np.array([k.time for k in spec.keys])
        if spec.loop and len(times) > 1 and t > times[-1]:
            t = times[0] + (t - times[0]) % (times[-1] - times[0])
        offsets = np.array([k.offset for k in spec.keys], dtype=np.float64)
        angles = np.array([k.angle for k in spec.keys], dtype=np.float64)
        # np.interp holds the end values outside the keys
        offset = np.array([np.interp(t, times, offsets[:, c]) for c in range(3)])
        return offset, float(np.interp(t, times, angles))


def pin_groups(scene, arrays) -> list[tuple[np.ndarray, MotionPath]]:
    """Global particle indices and path of every pin group with a ``motion``."""
    from .build import cloth_pin_indices
    from .scene import ClothBody, PinGroup

    groups = []
    for body, layout in zip(scene.bodies, arrays.bodies):
        if isinstance(body, ClothBody):
            moving = [(cloth_pin_indices(body, [pin]), pin.motion) for pin in body.pins
                      if isinstance(pin, PinGroup) and pin.motion is not None]
        else:
            moving = [([k], q.motion) for k, q in enumerate(body.particles) if q.motion is not None]
        for local, spec in moving:
            index = np.asarray(local, dtype=np.int64) + layout.first_particle
            centre = arrays.positions[index].mean(axis=0)
            groups.append((index, MotionPath(spec, centre)))
    return groups


@ti.data_oriented
class PinDriver:
    """Moves pinned particles along their motions; see the module docstring.

    Args:
        system: the :class:`~sandbox.system.ParticleSystem`.
        groups: ``(global indices, MotionPath)`` per pin group, from :func:`pin_groups`.
    """

    def __init__(self, system, groups: list[tuple[np.ndarray, MotionPath]]):
        self.system = system
        self.paths = [path for _, path in groups]
        count, n_groups = max(sum(len(index) for index, _ in groups), 1), max(len(groups), 1)
        self.index = ti.field(ti.i32, count)
        self.group = ti.field(ti.i32, count)
        self.x0 = ti.Vector.field(3, system.dtype, count)
        # transforms of each group at the start and the end of the step; fields, not kernel
        # arguments, because vector-typed arguments freeze their precision at import
        self.rot0, self.rot1 = ti.Matrix.field(3, 3, system.dtype, n_groups), ti.Matrix.field(3, 3, system.dtype, n_groups)
        self.off0, self.off1 = ti.Vector.field(3, system.dtype, n_groups), ti.Vector.field(3, system.dtype, n_groups)
        if groups:
            index = np.concatenate([index for index, _ in groups])
            self.index.from_numpy(index.astype(np.int32))
            self.group.from_numpy(np.concatenate([np.full(len(i), g) for g, (i, _) in enumerate(groups)]).astype(np.int32))
            self.x0.from_numpy(system.to_float(system.arrays.positions[index]))

    def __bool__(self) -> bool:
        return bool(self.paths)

    def _upload(self, t0: float, t1: float) -> None:
        # one kernel with an ndarray argument instead of four from_numpy calls per step
        poses = np.empty((2, len(self.paths), 12))
        for k, time in enumerate((t0, t1)):
            for g, path in enumerate(self.paths):
                r, d = path.transform(time)
                poses[k, g, :9], poses[k, g, 9:] = np.asarray(r).ravel(), d
        self._load(self.system.to_float(poses))

    @ti.kernel
    def _load(self, poses: ti.types.ndarray()):
        # poses[0]: transforms at t, poses[1]: at t + dt; rotation row-major, then offset
        for g in range(poses.shape[1]):
            for i in ti.static(range(3)):
                self.off0[g][i] = poses[0, g, 9 + i]
                self.off1[g][i] = poses[1, g, 9 + i]
                for j in ti.static(range(3)):
                    self.rot0[g][i, j] = poses[0, g, 3 * i + j]
                    self.rot1[g][i, j] = poses[1, g, 3 * i + j]

    @ti.kernel
    def _drive(self, x: ti.template(), v: ti.template(), inv_dt: float):
        ti.loop_config(serialize=self.system.serial)
        for k in range(self.index.shape[0]):
            p, g = self.index[k], self.group[k]
            if self.system.inv_mass[p] == 0:  # unpinned in the viewer: no longer driven
                start = self.rot0[g] @ self.x0[k] + self.off0[g]
                x[p] = start
                v[p] = (self.rot1[g] @ self.x0[k] + self.off1[g] - start) * inv_dt

    @ti.kernel
    def _place(self, x: ti.template(), v: ti.template(), inv_dt: float):
        ti.loop_config(serialize=self.system.serial)
        for k in range(self.index.shape[0]):
            p, g = self.index[k], self.group[k]
            if self.system.inv_mass[p] == 0:
                end = self.rot1[g] @ self.x0[k] + self.off1[g]
                v[p] = (end - (self.rot0[g] @ self.x0[k] + self.off0[g])) * inv_dt
                x[p] = end

    def drive(self, system, t: float, dt: float) -> None:
        """Before the step: pins at ``x(t)`` with the velocity of the coming step."""
        self._upload(t, t + dt)
        self._drive(system.x, system.v, 1.0 / dt)

    def place(self, system, dt: float) -> None:
        """After the step: pins exactly at the end of their path's step, with its velocity."""
        self._place(system.x, system.v, 1.0 / dt)
