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

from . import runtime
from .kernels import mat_vec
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

    def transforms(self, times) -> np.ndarray:
        """``(R, d)`` at each of ``times``, packed as a ``(len(times), 12)`` array: R row-major, then d.

        Vectorised for orbits and oscillations (one frame's substeps at once).
        """
        times = np.asarray(times, dtype=np.float64)
        out = np.zeros((len(times), 12))
        spec, ref = self.spec, self.reference
        if spec is None:
            out[:, [0, 4, 8]] = 1.0
        elif isinstance(spec, OrbitMotion):
            omega, ramp = 2.0 * math.pi / spec.period, spec.spin_up
            angle = np.where(times < ramp, 0.5 * omega * times * times / max(ramp, 1e-300),
                             omega * (times - 0.5 * ramp))
            k = np.asarray(spec.axis, dtype=np.float64)
            k = k / np.linalg.norm(k)
            kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
            rot = (np.eye(3) + np.sin(angle)[:, None, None] * kx
                   + (1.0 - np.cos(angle))[:, None, None] * (kx @ kx))
            c = np.asarray(spec.center, dtype=np.float64)
            if spec.turn:  # x = c + R (x0 - c)
                out[:, :9], out[:, 9:] = rot.reshape(-1, 9), c - rot @ c
            else:
                out[:, [0, 4, 8]] = 1.0
                out[:, 9:] = rot @ (ref - c) - (ref - c)
        elif isinstance(spec, OscillateMotion):
            out[:, [0, 4, 8]] = 1.0
            out[:, 9:] = np.outer(0.5 - 0.5 * np.cos(2.0 * math.pi * times / spec.period), spec.amplitude)
        else:
            for k, t in enumerate(times):
                rot, d = self.transform(float(t))
                out[k, :9], out[k, 9:] = np.asarray(rot).ravel(), d
        return out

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


def pin_groups(arrays) -> list[tuple[np.ndarray, MotionPath]]:
    """Global particle indices and path of every moving pin group (resolved once, by ``build_arrays``)."""
    return [(index, MotionPath(spec, arrays.positions[index].mean(axis=0))) for index, spec in arrays.moving_pins]


@ti.data_oriented
class Kinematics:
    """The transforms of every moving pin group and obstacle, at the start and the end of a step.

    ``rot[0, k], off[0, k]`` is path ``k``'s ``(R, d)`` at ``t``, ``rot[1, k], off[1, k]`` at
    ``t + dt``. The host evaluates the paths (numpy, vectorised over a frame's substeps) into
    a table of ``(steps + 1, paths, 12)`` and the step loads row ``k`` and ``k + 1`` in the
    kernel (:meth:`load`), so a frame uploads its poses once. The slow path uploads one
    step's two rows per step (:meth:`upload`).

    Args:
        paths: the :class:`MotionPath` of each moving object.
        dtype: the system's float type.
    """

    def __init__(self, paths: list[MotionPath], dtype):
        self.paths = list(paths)
        self.dtype = dtype
        m = max(len(self.paths), 1)
        # fields, not kernel arguments (see sandbox.kernels, rule 1)
        self.rot = ti.Matrix.field(3, 3, dtype, (2, m))
        self.off = ti.Vector.field(3, dtype, (2, m))
        self._empty = np.zeros((2, 1, 12), dtype=np.float32 if dtype == ti.f32 else np.float64)

    def __len__(self) -> int:
        return len(self.paths)

    def index(self, path: MotionPath) -> int:
        return next(k for k, p in enumerate(self.paths) if p is path)

    def table(self, t0: float, dt: float, steps: int) -> np.ndarray:
        """Transforms at ``t0 + k dt`` for ``k = 0 .. steps``: ``(steps + 1, paths, 12)``."""
        if not self.paths:
            return self._empty
        times = t0 + dt * np.arange(steps + 1)
        table = np.stack([path.transforms(times) for path in self.paths], axis=1)
        return np.ascontiguousarray(table, dtype=self._empty.dtype)

    @ti.func
    def load(self, poses: ti.template(), k):
        """Rows ``k`` (start of the step) and ``k + 1`` (its end) of a :meth:`table` into the fields."""
        for g in range(ti.static(len(self.paths))):
            for end in ti.static(range(2)):
                for i in ti.static(range(3)):
                    self.off[end, g][i] = poses[k + end, g, 9 + i]
                    for j in ti.static(range(3)):
                        self.rot[end, g][i, j] = poses[k + end, g, 3 * i + j]

    @ti.kernel
    def _load(self, poses: ti.types.ndarray()):
        self.load(poses, 0)

    def upload(self, t: float, dt: float) -> None:
        """Load the transforms at ``t`` and ``t + dt`` (one kernel with an ndarray argument)."""
        if self.paths:
            self._load(self.table(t, dt, 1))


@ti.data_oriented
class PinDriver:
    """Moves pinned particles along their motions; see the module docstring.

    Args:
        system: the :class:`~sandbox.system.ParticleSystem`.
        groups: ``(global indices, MotionPath)`` per pin group, from :func:`pin_groups`.
        kinematics: the :class:`Kinematics` that holds the groups' paths.
    """

    def __init__(self, system, groups: list[tuple[np.ndarray, MotionPath]], kinematics: Kinematics):
        self.system = system
        self.kinematics = kinematics
        self.paths = [path for _, path in groups]
        self.count = sum(len(index) for index, _ in groups)
        m = max(self.count, 1)
        self.index = ti.field(ti.i32, m)
        self.slot = ti.field(ti.i32, m)   # the group's path in the kinematics table
        self.x0 = ti.Vector.field(3, system.dtype, m)
        if groups:
            index = np.concatenate([index for index, _ in groups])
            slots = np.concatenate([np.full(len(i), kinematics.index(path)) for i, path in groups])

            runtime.upload(self.index, index)
            runtime.upload(self.slot, slots)
            runtime.upload(self.x0, system.arrays.positions[index])

    def __bool__(self) -> bool:
        return bool(self.paths)

    @ti.func
    def _at(self, k, end):
        g = self.slot[k]
        return mat_vec(self.kinematics.rot[end, g], self.x0[k]) + self.kinematics.off[end, g]

    @ti.func
    def drive(self, dt):
        """Before the step: pins at ``x(t)`` with the velocity of the coming step."""
        x, v, w = ti.static(self.system.x, self.system.v, self.system.inv_mass)
        ti.loop_config(serialize=self.system.serial)
        for k in range(ti.static(self.count)):
            p = self.index[k]
            if w[p] == 0:  # unpinned in the viewer: no longer driven
                start = self._at(k, 0)
                x[p] = start
                v[p] = (self._at(k, 1) - start) / dt

    @ti.func
    def place(self, dt):
        """After the step: pins exactly at the end of their path's step, with its velocity."""
        x, v, w = ti.static(self.system.x, self.system.v, self.system.inv_mass)
        ti.loop_config(serialize=self.system.serial)
        for k in range(ti.static(self.count)):
            p = self.index[k]
            if w[p] == 0:
                end = self._at(k, 1)
                v[p] = (end - self._at(k, 0)) / dt
                x[p] = end

    @ti.kernel
    def _drive(self, dt: float):
        self.drive(dt)

    @ti.kernel
    def _place(self, dt: float):
        self.place(dt)
