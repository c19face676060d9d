"""The particle system: state in Taichi fields and the force evaluation.

Everything an integrator may do with the physics goes through one seam, the
acceleration of every particle at a trial state: :meth:`ParticleSystem.accelerations`
inside a compiled step (a ``ti.func``), :meth:`ParticleSystem.eval_acceleration`
from Python. Two spring paths give the same forces:

- the **grid path** for ``type: cloth``: a cloth's springs are implicit in its
  grid, so each particle gathers its twelve neighbours by offsets (the stencil
  of Taichi's ``mass_spring_3d_ggui.py``), one family table per cloth, and
  nothing is read per spring;
- the **general path** for ``type: particles``: springs are packed records,
  evaluated once each (one square root per spring) into a per-spring force
  field and gathered per particle over a signed CSR adjacency.

Neither needs atomics, so results are deterministic.
"""


import numpy as np
import taichi as ti

from . import runtime
from .build import BENDING, SHEAR, STRUCTURAL, SystemArrays

__all__ = ["ParticleSystem", "ForceTerm", "is_fused_term", "SERIAL_PARTICLES", "SERIAL_FORCE_PARTICLES", "GRID_OFFSETS"]

#: up to this many particles, light per-particle loops run serially on the CPU
SERIAL_PARTICLES = 65536
#: up to this many particles, the force passes run serially on the CPU (and a frame is one kernel)
SERIAL_FORCE_PARTICLES = 4096

#: the grid path's stencil: (column offset, row offset, spring family) of a particle's neighbours
GRID_OFFSETS = ((1, 0, STRUCTURAL), (-1, 0, STRUCTURAL), (0, 1, STRUCTURAL), (0, -1, STRUCTURAL),
                (1, 1, SHEAR), (-1, -1, SHEAR), (-1, 1, SHEAR), (1, -1, SHEAR),
                (2, 0, BENDING), (-2, 0, BENDING), (0, 2, BENDING), (0, -2, BENDING))


@ti.data_oriented
class ForceTerm:
    """An extra force seen by every acceleration evaluation (repulsion, wind, ...).

    Two ways to write one:

    - **fused** (fast): define ``@ti.func acceleration(self, x, v, p, t)`` that
      returns the term's acceleration ``f / m`` [m/s^2] of the free particle
      ``p`` at the trial state ``x, v`` and time ``t``. The compiled step
      inlines it into the force loop; :meth:`add_acceleration` then works too.
      Runtime parameters live in fields (a kernel reads Python values only
      once, when it compiles).
    - **Python-level** (slow): override :meth:`add_acceleration` and add
      ``f / m`` to ``a`` in a kernel of your own (never overwrite ``a``; use
      ``system.inv_mass``, zero for pinned particles). A simulation with such
      a term runs every step from Python.
    """

    #: ``@ti.func acceleration(self, x, v, p, t) -> ti.Vector`` in fused terms
    acceleration = None

    def add_acceleration(self, system, x, v, a, t: float) -> None:
        if not is_fused_term(self):
            raise NotImplementedError(f"{type(self).__name__} defines neither acceleration() nor add_acceleration()")
        self._add_fused(x, v, a, system.inv_mass, t, system.serial)

    @ti.kernel
    def _add_fused(self, x: ti.template(), v: ti.template(), a: ti.template(), inv_mass: ti.template(),
                   t: float, serial: ti.template()):
        ti.loop_config(serialize=serial)
        for p in range(x.shape[0]):
            if inv_mass[p] > 0:
                a[p] += self.acceleration(x, v, p, t)


def is_fused_term(term) -> bool:
    """True if ``term`` defines the ``ti.func`` :meth:`ForceTerm.acceleration` (compiled steps inline it)."""
    return getattr(type(term), "acceleration", None) is not None


@ti.data_oriented
class ParticleSystem:
    """Particles and springs in Taichi fields, allocated once.

    Stable attributes (plugin API):
        n, n_springs: number of particles and springs.
        dtype: the Taichi float type of the run (``ti.f32`` or ``ti.f64``).
        x, v: positions [m] and velocities [m/s], ``ti.Vector.field(3)``.
        mass, inv_mass: [kg] and [1/kg]; ``inv_mass == 0`` marks a pinned particle.
        a: acceleration scratch field [m/s^2] for integrators that need one.
        springs: one struct per spring (``i``, ``j``, ``rest``, ``ks``, ``kd``, ``k_scale``);
            ``rest_length``, ``ks``, ``kd`` are views of its members. ``k_scale`` is
            ``1 / l0`` for the strain model and 1 for hooke.
        gravity, drag: runtime parameters (assigning them takes effect at the next step).
        time: simulated time [s].
        serial: True where light per-particle loops run serially (small systems on the CPU);
            put ``ti.loop_config(serialize=system.serial)`` before a particle loop.
        force_terms: extra :class:`ForceTerm` objects (constraints, wind).
        bodies: the :class:`~sandbox.build.BodyLayout` of each body.
        arrays: the host-side :class:`~sandbox.build.SystemArrays` the fields were filled from.

    Args:
        arrays: the flattened scene.
        gravity, drag: [m/s^2] and [N s/m].
        grid: use the grid path for cloth bodies (False: the general path for every spring).
    """

    def __init__(self, arrays: SystemArrays, gravity=(0.0, -9.81, 0.0), drag: float = 0.0, grid: bool = True):
        fp = runtime.float_type()
        self.dtype = fp
        self.n = len(arrays.positions)
        self.n_springs = len(arrays.springs)
        self.bodies = arrays.bodies
        self.arrays = arrays
        self.time = 0.0
        self.force_terms: list[ForceTerm] = []
        # On the CPU, launching a parallel loop costs tens of microseconds (50-120 us measured
        # on the 2-core development VM), more than a small system's whole loop body: loops of
        # small systems run serially (and stay parallel on GPUs). Kernels read these flags at
        # compile time with ti.loop_config(serialize=...); see benchmarks/scene_rates.py.
        on_cpu = runtime.backend() in ("x64", "arm64")
        #: serialize per-particle updates and constraint passes (cheap per element)
        self.serial = on_cpu and self.n <= SERIAL_PARTICLES
        #: serialize the force passes (about ten times the work per particle); a compiled frame is one kernel
        self.serial_forces = on_cpu and self.n <= SERIAL_FORCE_PARTICLES

        n, s = self.n, max(self.n_springs, 1)
        self.x = ti.Vector.field(3, fp, n)
        self.v = ti.Vector.field(3, fp, n)
        self.a = ti.Vector.field(3, fp, n)
        self.mass = ti.field(fp, n)
        self.inv_mass = ti.field(fp, n)
        record = ti.types.struct(i=ti.i32, j=ti.i32, rest=fp, ks=fp, kd=fp, k_scale=fp)
        self.springs = record.field(shape=s)
        self.rest_length, self.ks, self.kd = self.springs.rest, self.springs.ks, self.springs.kd
        self._gravity = ti.Vector.field(3, fp, ())
        self._drag = ti.field(fp, ())
        self.gravity, self.drag = gravity, drag
        self._sum3 = ti.Vector.field(3, fp, ())

        # the grid path: one (nx, ny, first particle) per cloth, a table of its 12 stencil springs
        self.grids = [b for b in arrays.bodies if b.type == "cloth"] if grid else []
        self._grid_spring = record.field(shape=(max(len(self.grids), 1), len(GRID_OFFSETS)))
        self._grid_offset = ti.Vector.field(2, ti.i32, len(GRID_OFFSETS))
        offsets = np.array([o[:2] for o in GRID_OFFSETS], dtype=np.int32)
        runtime.write(lambda: self._grid_offset.from_numpy(offsets))
        # the general path: the springs of every other body, and the particles that gather them
        gridded = np.zeros(self.n, dtype=bool)
        on_grid = np.zeros(self.n_springs, dtype=bool)
        for body in self.grids:
            gridded[body.first_particle:body.first_particle + body.particle_count] = True
            on_grid[body.first_spring:body.first_spring + body.spring_count] = True
        self._csr_index = np.flatnonzero(~on_grid)
        self.n_csr_springs = len(self._csr_index)
        loose = np.flatnonzero(~gridded)
        self.n_loose = len(loose)
        self._all_loose = self.n_loose == self.n
        self._csr = self.springs if self.n_csr_springs == self.n_springs else record.field(
            shape=max(self.n_csr_springs, 1))
        self.spring_force = ti.Vector.field(3, fp, max(self.n_csr_springs, 1))
        self._loose = ti.field(ti.i32, max(self.n_loose, 1))
        if self.n_loose and not self._all_loose:
            runtime.write(lambda: self._loose.from_numpy(loose.astype(np.int32)))
        # CSR adjacency: particle p owns entries adj_start[p] .. adj_start[p + 1] - 1, each
        # +(s + 1) where p is spring s's first end and -(s + 1) where it is the second
        self.adj_start = ti.field(ti.i32, n + 1)
        self.adj = ti.field(ti.i32, max(2 * self.n_csr_springs, 1))
        runtime.write(lambda: self._upload(arrays))

    # -- runtime parameters -----------------------------------------------------

    @property
    def gravity(self) -> tuple[float, float, float]:
        """Gravity [m/s^2]."""
        return self._gravity_value

    @gravity.setter
    def gravity(self, value) -> None:
        value = tuple(float(g) for g in value)
        if value != getattr(self, "_gravity_value", None):
            self._gravity_value = value
            runtime.write(lambda: self._gravity.__setitem__(None, value))

    @property
    def drag(self) -> float:
        """Linear air drag [N s/m]: ``f = -drag v``."""
        return self._drag_value

    @drag.setter
    def drag(self, value) -> None:
        value = float(value)
        if value != getattr(self, "_drag_value", None):
            self._drag_value = value
            runtime.write(lambda: self._drag.__setitem__(None, value))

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
            self.springs.k_scale.from_numpy(fp(np.where(arrays.strain, 1.0 / arrays.rest_lengths, 1.0)))
        if self.n_csr_springs and self._csr is not self.springs:
            sub = self._csr_index
            self._csr.i.from_numpy(arrays.springs[sub, 0].copy())
            self._csr.j.from_numpy(arrays.springs[sub, 1].copy())
            self._csr.rest.from_numpy(fp(arrays.rest_lengths[sub]))
            self._csr.k_scale.from_numpy(fp(np.where(arrays.strain[sub], 1.0 / arrays.rest_lengths[sub], 1.0)))
        self.scale_springs(1.0, 1.0)
        if self.n_csr_springs:
            ends = arrays.springs[self._csr_index]
            count = len(ends)
            owner = np.concatenate([ends[:, 0], ends[:, 1]])
            spring = np.concatenate([np.arange(count)] * 2)
            signed = np.concatenate([np.arange(1, count + 1), -np.arange(1, count + 1)])
            order = np.lexsort((spring, owner))
            start = np.zeros(self.n + 1, dtype=np.int32)
            np.add.at(start, owner + 1, 1)
            self.adj_start.from_numpy(np.cumsum(start).astype(np.int32))
            self.adj.from_numpy(signed[order].astype(np.int32))
        else:
            self.adj_start.fill(0)

    def _grid_table(self, ks_scale: float, kd_scale: float) -> dict[str, np.ndarray]:
        """The stencil springs of every cloth: rest length, ks, kd, k_scale per offset."""
        arrays, shape = self.arrays, (max(len(self.grids), 1), len(GRID_OFFSETS))
        table = {key: np.zeros(shape) for key in ("rest", "ks", "kd", "k_scale")}
        table["k_scale"][:] = 1.0
        for g, body in enumerate(self.grids):
            nx, ny = body.grid
            first, springs = body.first_particle, slice(body.first_spring, body.first_spring + body.spring_count)
            pos = arrays.positions
            across = pos[first + 1] - pos[first] if nx > 1 else np.zeros(3)
            down = pos[first + nx] - pos[first] if ny > 1 else np.zeros(3)
            family = arrays.family[springs]
            for o, (di, dj, fam) in enumerate(GRID_OFFSETS):
                members = np.flatnonzero(family == fam)
                if not len(members):
                    continue  # too small a grid for this family
                k = springs.start + members[0]  # a family shares its parameters across the cloth
                rest = float(np.linalg.norm(di * across + dj * down))
                table["rest"][g, o] = rest
                table["ks"][g, o] = arrays.ks[k] * ks_scale
                table["kd"][g, o] = arrays.kd[k] * kd_scale
                table["k_scale"][g, o] = 1.0 / rest if arrays.strain[k] else 1.0
        return table

    def scale_springs(self, ks_scale: float = 1.0, kd_scale: float = 1.0) -> None:
        """Every spring's stiffness and damping set to its scene value times these factors."""
        fp, arrays = self.to_float, self.arrays
        if self.n_springs:
            self.ks.from_numpy(fp(arrays.ks * ks_scale))
            self.kd.from_numpy(fp(arrays.kd * kd_scale))
        if self.n_csr_springs and self._csr is not self.springs:
            self._csr.ks.from_numpy(fp(arrays.ks[self._csr_index] * ks_scale))
            self._csr.kd.from_numpy(fp(arrays.kd[self._csr_index] * kd_scale))
        if self.grids:
            table = self._grid_table(ks_scale, kd_scale)
            for key, values in table.items():
                getattr(self._grid_spring, key).from_numpy(fp(values))

    def reset(self):
        """Back to the initial state of the scene (positions, velocities, pins)."""
        self.x.from_numpy(self.to_float(self.arrays.positions))
        self.v.from_numpy(self.to_float(np.where(self.arrays.pinned[:, None], 0.0, self.arrays.velocities)))
        self.inv_mass.from_numpy(self.to_float(np.where(self.arrays.pinned, 0.0, 1.0 / self.arrays.masses)))
        self.time = 0.0

    # -- forces ---------------------------------------------------------------

    @ti.func
    def _spring_on_first(self, spring, xi, xj, vi, vj):
        """Force of a spring with damper on its first end [N]; none for coincident ends."""
        d = xj - xi
        length2 = d.norm_sqr()
        f = ti.Vector.zero(self.dtype, 3)
        if length2 > 1e-24:  # coincident ends: no defined direction, no force
            inv_length = ti.rsqrt(length2)  # the one square root of the spring
            r = d * inv_length
            # f_ij = ks (|d| - l0) r + kd ((v_j - v_i) . r) r on i; strain: ks / l0
            f = (spring.ks * spring.k_scale * (length2 * inv_length - spring.rest)
                 + spring.kd * (vj - vi).dot(r)) * r
        return f

    @ti.func
    def _free_acceleration(self, x, v, p, f, t):
        """Acceleration of particle ``p`` from the spring force ``f`` plus gravity, drag and force terms."""
        acc = ti.Vector.zero(self.dtype, 3)
        w = self.inv_mass[p]
        if w > 0:
            acc = (f - self._drag[None] * v[p]) * w + self._gravity[None]
            for term in ti.static(self.fused_terms()):
                acc += term.acceleration(x, v, p, t)
        return acc

    @ti.func
    def accelerations(self, x, v, a, t):
        """``a = a(x, v, t)`` for every particle, in a compiled step (a ``ti.func`` with its own loops).

        Sums gravity, springs with dampers, linear drag and every fused force
        term; zero for pinned particles. ``x``, ``v``, ``a`` are fields of the
        shape of :attr:`x` (the integrator's own trial fields).
        """
        if ti.static(self.n_csr_springs > 0):
            ti.loop_config(serialize=self.serial_forces)
            for s in range(self.n_csr_springs):
                spring = self._csr[s]
                self.spring_force[s] = self._spring_on_first(spring, x[spring.i], x[spring.j],
                                                             v[spring.i], v[spring.j])
        for g in ti.static(range(len(self.grids))):
            nx, ny = ti.static(self.grids[g].grid)
            first = ti.static(self.grids[g].first_particle)
            ti.loop_config(serialize=self.serial_forces)
            for k in range(nx * ny):
                p = first + k
                f = ti.Vector.zero(self.dtype, 3)
                if self.inv_mass[p] > 0:
                    i, j = k % nx, k // nx
                    xp, vp = x[p], v[p]
                    # a runtime loop over the stencil: the same speed as unrolled, a twelfth of the code
                    for o in range(ti.static(len(GRID_OFFSETS))):
                        di, dj = self._grid_offset[o][0], self._grid_offset[o][1]
                        if 0 <= i + di < nx and 0 <= j + dj < ny:
                            q = p + dj * nx + di
                            f += self._spring_on_first(self._grid_spring[g, o], xp, x[q], vp, v[q])
                a[p] = self._free_acceleration(x, v, p, f, t)
        if ti.static(self.n_loose > 0):
            ti.loop_config(serialize=self.serial_forces)
            for k in range(self.n_loose):
                p = k
                if ti.static(not self._all_loose):
                    p = self._loose[k]
                f = ti.Vector.zero(self.dtype, 3)
                for e in range(self.adj_start[p], self.adj_start[p + 1]):
                    s = self.adj[e]
                    if s > 0:
                        f += self.spring_force[s - 1]
                    else:
                        f -= self.spring_force[-s - 1]
                a[p] = self._free_acceleration(x, v, p, f, t)

    def fused_terms(self) -> list[ForceTerm]:
        """The force terms that compiled steps inline (in order)."""
        return [term for term in self.force_terms if is_fused_term(term)]

    def eval_acceleration(self, x, v, a, t: float | None = None):
        """Write the acceleration of every particle at state ``(x, v)`` and time ``t`` into ``a``.

        The Python-level seam: one kernel for springs, gravity, drag and the
        fused force terms, then each Python-level term's ``add_acceleration``.
        """
        t = self.time if t is None else t
        key = tuple(id(term) for term in self.fused_terms())
        if getattr(self, "_evaluator", None) is None or self._evaluator.key != key:
            # a kernel inlines the terms present when it compiles: a changed list gets a new one
            self._evaluator = _Evaluator(self, key)
        self._evaluator.run(x, v, a, t)
        for term in self.force_terms:
            if not is_fused_term(term):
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

    @ti.kernel
    def _health(self, count: ti.i32) -> ti.types.vector(2, float):
        # (non-finite values in x and v, kinetic + spring energy) in one launch
        bad, e = 0, 0.0
        for p in self.x:
            e += 0.5 * self.mass[p] * self.v[p].norm_sqr()
            for c in ti.static(range(3)):
                for value in ti.static((self.x[p][c], self.v[p][c])):
                    if ti.math.isnan(value) or ti.math.isinf(value):
                        bad += 1
        for s in range(count):
            spring = self.springs[s]
            stretch = (self.x[spring.j] - self.x[spring.i]).norm() - spring.rest
            e += 0.5 * spring.ks * spring.k_scale * stretch * stretch
        return ti.Vector([ti.cast(bad, float), e])

    def health(self) -> tuple[bool, float]:
        """``(every position and velocity is finite, kinetic + spring energy [J])``, one reduction."""
        bad, energy = self._health(self.n_springs)
        return bad == 0, float(energy)

    def state_is_finite(self) -> bool:
        """True if every position and velocity is a finite number (a reduction, no copy)."""
        return self._count_nonfinite() == 0

    # -- copies ---------------------------------------------------------------

    @ti.kernel
    def _set_particle(self, p: ti.i32, px: float, py: float, pz: float, vx: float, vy: float, vz: float):
        # scalars, not vector arguments: a vector type would freeze its precision at import
        self.x[p] = ti.Vector([px, py, pz])
        self.v[p] = ti.Vector([vx, vy, vz])

    def set_particle(self, p: int, position, velocity) -> None:
        """Put particle ``p`` at ``position`` [m] with ``velocity`` [m/s]."""
        self._set_particle(p, *[float(c) for c in position], *[float(c) for c in velocity])

    @ti.kernel
    def copy_state(self, x_from: ti.template(), v_from: ti.template(), x_to: ti.template(), v_to: ti.template()):
        for p in x_from:
            x_to[p] = x_from[p]
            v_to[p] = v_from[p]


@ti.data_oriented
class _Evaluator:
    """One kernel around :meth:`ParticleSystem.accelerations` for a given set of fused terms."""

    def __init__(self, system, key):
        self.system, self.key = system, key

    @ti.kernel
    def _run(self, x: ti.template(), v: ti.template(), a: ti.template(), t: float):
        self.system.accelerations(x, v, a, t)

    def run(self, x, v, a, t: float) -> None:
        self._run(x, v, a, t)
