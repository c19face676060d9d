"""The particle system: state in Taichi fields and the force evaluation.

Everything an integrator may do with the physics goes through one seam,
:meth:`ParticleSystem.eval_acceleration`, evaluated on whatever trial fields
the integrator holds. Springs are evaluated once each (one square root per
spring) into a per-spring force field and then gathered per particle over a
CSR adjacency, so no atomics are needed and results are deterministic.
"""


import numpy as np
import taichi as ti

from . import runtime
from .build import SystemArrays

__all__ = ["ParticleSystem", "ForceTerm", "SERIAL_PARTICLES", "SERIAL_FORCE_PARTICLES"]

#: up to this many particles, light per-particle loops run serially on the CPU
SERIAL_PARTICLES = 65536
#: up to this many particles, the force passes run serially on the CPU
SERIAL_FORCE_PARTICLES = 4096


class ForceTerm:
    """An extra force seen by every acceleration evaluation (repulsion, wind, mouse).

    Implementations add ``f / m`` (use ``system.inv_mass``, zero for pinned
    particles) to ``a`` in a Taichi kernel; they must not overwrite it.
    """

    def add_acceleration(self, system, x, v, a, t: float) -> None:
        raise NotImplementedError


@ti.data_oriented
class ParticleSystem:
    """Particles and springs in Taichi fields, allocated once.

    Attributes:
        n, n_springs: number of particles and springs.
        x, v: positions [m] and velocities [m/s], ``ti.Vector.field(3)``.
        mass, inv_mass: [kg] and [1/kg]; ``inv_mass == 0`` marks a pinned particle.
        a: acceleration scratch field [m/s^2] for integrators that need one.
        springs: one struct per spring (``i``, ``j``, ``rest``, ``ks``, ``kd``, ``k_scale``), packed so
            the force pass reads one cache line per spring; ``rest_length``, ``ks``, ``kd``
            are views of its members. ``k_scale`` is ``1 / l0`` for the strain
            model and 1 for hooke.
        spring_force: force of each spring on its first end [N].
        gravity, drag: global parameters, runtime kernel arguments.
        force_terms: extra :class:`ForceTerm` objects (constraints, viewer).
        bodies: the :class:`~sandbox.build.BodyLayout` of each body.
    """

    def __init__(self, arrays: SystemArrays, gravity=(0.0, -9.81, 0.0), drag: float = 0.0):
        fp = runtime.float_type()
        self.dtype = fp
        self.n = len(arrays.positions)
        self.n_springs = len(arrays.springs)
        self.bodies = arrays.bodies
        self.arrays = arrays
        self.gravity = tuple(float(g) for g in gravity)
        self.drag = float(drag)
        self.time = 0.0
        self.force_terms: list[ForceTerm] = []
        # On the CPU, launching a parallel loop costs tens of microseconds (50-120 us measured
        # on the 2-core development VM), more than a small system's whole loop body: loops of
        # small systems run serially (and stay parallel on GPUs). Kernels read these flags at
        # compile time with ti.loop_config(serialize=...); see benchmarks/scene_rates.py.
        on_cpu = runtime.backend() in ("x64", "arm64")
        #: serialize per-particle updates and constraint passes (cheap per element)
        self.serial = on_cpu and self.n <= SERIAL_PARTICLES
        #: serialize the spring and gather passes (about ten times the work per particle)
        self.serial_forces = on_cpu and self.n <= SERIAL_FORCE_PARTICLES

        n, s = self.n, max(self.n_springs, 1)
        self.x = ti.Vector.field(3, fp, n)
        self.v = ti.Vector.field(3, fp, n)
        self.a = ti.Vector.field(3, fp, n)
        self.mass = ti.field(fp, n)
        self.inv_mass = ti.field(fp, n)
        self.springs = ti.types.struct(i=ti.i32, j=ti.i32, rest=fp, ks=fp, kd=fp, k_scale=fp).field(shape=s)
        self.rest_length, self.ks, self.kd = self.springs.rest, self.springs.ks, self.springs.kd
        self.spring_force = ti.Vector.field(3, fp, s)
        self._sum3 = ti.Vector.field(3, fp, ())
        # CSR adjacency: particle p owns entries adj_start[p] .. adj_start[p + 1] - 1, each
        # +(s + 1) where p is spring s's first end and -(s + 1) where it is the second
        self.adj_start = ti.field(ti.i32, n + 1)
        self.adj = ti.field(ti.i32, max(2 * self.n_springs, 1))
        self._upload(arrays)

    # -- set-up ---------------------------------------------------------------

    def to_float(self, array) -> np.ndarray:
        """``array`` as numpy floats of this system's precision (for ``from_numpy``)."""
        return np.ascontiguousarray(array, dtype=np.float32 if self.dtype == ti.f32 else np.float64)

    def _upload(self, arrays: SystemArrays):
        fp = self.to_float
        self.x.from_numpy(fp(arrays.positions))
        self.v.from_numpy(fp(np.where(arrays.pinned[:, None], 0.0, arrays.velocities)))
        self.mass.from_numpy(fp(arrays.masses))
        self.inv_mass.from_numpy(fp(np.where(arrays.pinned, 0.0, 1.0 / arrays.masses)))
        if self.n_springs:
            self.springs.i.from_numpy(arrays.springs[:, 0].copy())
            self.springs.j.from_numpy(arrays.springs[:, 1].copy())
            self.rest_length.from_numpy(fp(arrays.rest_lengths))
            self.ks.from_numpy(fp(arrays.ks))
            self.kd.from_numpy(fp(arrays.kd))
            self.springs.k_scale.from_numpy(fp(np.where(arrays.strain, 1.0 / arrays.rest_lengths, 1.0)))
            ends = arrays.springs
            owner = np.concatenate([ends[:, 0], ends[:, 1]])
            spring = np.concatenate([np.arange(self.n_springs)] * 2)
            signed = np.concatenate([np.arange(1, self.n_springs + 1), -np.arange(1, self.n_springs + 1)])
            order = np.lexsort((spring, owner))
            start = np.zeros(self.n + 1, dtype=np.int32)
            np.add.at(start, owner + 1, 1)
            self.adj_start.from_numpy(np.cumsum(start).astype(np.int32))
            self.adj.from_numpy(signed[order].astype(np.int32))
        else:
            self.adj_start.fill(0)

    def reset(self):
        """Back to the initial state of the scene (positions, velocities, pins)."""
        self._upload(self.arrays)
        self.time = 0.0

    # -- forces ---------------------------------------------------------------

    @ti.kernel
    def _spring_forces(self, x: ti.template(), v: ti.template(), count: ti.i32):
        ti.loop_config(serialize=self.serial_forces)
        for s in range(count):
            spring = self.springs[s]
            d = x[spring.j] - x[spring.i]
            length2 = d.norm_sqr()
            f = ti.Vector.zero(self.dtype, 3)
            if length2 > 1e-24:  # coincident ends: no defined direction, no force
                inv_length = ti.rsqrt(length2)  # the one square root of the spring
                r = d * inv_length
                # f_ij = ks (|d| - l0) r + kd ((v_j - v_i) . r) r on i; strain: ks / l0
                f = (spring.ks * spring.k_scale * (length2 * inv_length - spring.rest)
                     + spring.kd * (v[spring.j] - v[spring.i]).dot(r)) * r
            self.spring_force[s] = f

    @ti.kernel
    def _gather(self, v: ti.template(), a: ti.template(), gx: float, gy: float, gz: float, drag: float):
        # vector-typed kernel arguments would freeze their precision at import, so gravity is 3 scalars
        gravity = ti.Vector([gx, gy, gz])
        ti.loop_config(serialize=self.serial_forces)
        for p in range(a.shape[0]):
            f = -drag * v[p]
            for k in range(self.adj_start[p], self.adj_start[p + 1]):
                e = self.adj[k]
                if e > 0:
                    f += self.spring_force[e - 1]
                else:
                    f -= self.spring_force[-e - 1]
            w = self.inv_mass[p]
            a[p] = ti.Vector.zero(self.dtype, 3)
            if w > 0:
                a[p] = f * w + gravity

    def eval_acceleration(self, x, v, a, t: float | None = None):
        """Write the acceleration of every particle at state ``(x, v)`` and time ``t`` into ``a``.

        Sums gravity, springs with dampers, linear drag and every extra force
        term; zero for pinned particles. ``x``, ``v``, ``a`` are fields of the
        same shape as :attr:`x` (the integrator's own trial fields).
        """
        if self.n_springs:
            self._spring_forces(x, v, self.n_springs)
        self._gather(v, a, *self.gravity, self.drag)
        if self.force_terms:
            t = self.time if t is None else t
            for term in self.force_terms:
                term.add_acceleration(self, x, v, a, t)

    # -- diagnostics ----------------------------------------------------------

    @ti.kernel
    def _kinetic(self) -> float:
        e = 0.0
        for p in self.v:
            e += 0.5 * self.mass[p] * self.v[p].norm_sqr()
        return e

    @ti.kernel
    def _potential_gravity(self, gx: float, gy: float, gz: float) -> float:
        gravity = ti.Vector([gx, gy, gz])
        e = 0.0
        for p in self.x:
            e -= self.mass[p] * gravity.dot(self.x[p])
        return e

    @ti.kernel
    def _potential_springs(self, count: ti.i32) -> float:
        e = 0.0
        for s in range(count):
            spring = self.springs[s]
            stretch = (self.x[spring.j] - self.x[spring.i]).norm() - spring.rest
            e += 0.5 * spring.ks * spring.k_scale * stretch * stretch
        return e

    @ti.kernel
    def _momentum(self):
        self._sum3[None] = ti.Vector.zero(self.dtype, 3)
        for q in self.v:
            self._sum3[None] += self.mass[q] * self.v[q]

    def energy(self) -> dict[str, float]:
        """Kinetic, gravitational and spring energy and their total [J]."""
        kinetic = float(self._kinetic())
        gravity = float(self._potential_gravity(*self.gravity))
        spring = float(self._potential_springs(self.n_springs)) if self.n_springs else 0.0
        return {"kinetic": kinetic, "gravity": gravity, "spring": spring,
                "total": kinetic + gravity + spring}

    def momentum(self) -> np.ndarray:
        """Total linear momentum [kg m/s]."""
        self._momentum()
        return self._sum3.to_numpy().astype(np.float64)

    @ti.kernel
    def _count_nonfinite(self) -> ti.i32:
        bad = 0
        for p in self.x:
            for c in ti.static(range(3)):
                for value in ti.static((self.x[p][c], self.v[p][c])):
                    if ti.math.isnan(value) or ti.math.isinf(value):
                        bad += 1
        return bad

    def state_is_finite(self) -> bool:
        """True if every position and velocity is a finite number (a reduction, no copy)."""
        return self._count_nonfinite() == 0

    # -- copies ---------------------------------------------------------------

    @ti.kernel
    def copy_state(self, x_from: ti.template(), v_from: ti.template(), x_to: ti.template(), v_to: ti.template()):
        for p in x_from:
            x_to[p] = x_from[p]
            v_to[p] = v_from[p]
