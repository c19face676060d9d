"""The particle system: state in Taichi fields, filled from the built scene, and its diagnostics.

:class:`ParticleSystem` holds positions, velocities, masses and the spring records, uploads them
from :class:`~sandbox.build.SystemArrays` in one kernel, and measures energy, momentum and
health in one reduction. The force evaluation, the one seam through which an integrator sees
the physics (:meth:`~sandbox.forces.SpringForces.accelerations` inside a compiled step,
``eval_acceleration`` from Python), is its base class in :mod:`sandbox.forces`.
"""


import os

import numpy as np
import taichi as ti

from . import runtime
from .build import SystemArrays
from .forces import GRID_OFFSETS, STRIP, STRIP_COLUMNS, ForceTerm, SpringForces, is_fused_term
from .kernels import Launch, copy, norm3, norm_sqr3, zeros

__all__ = ["ParticleSystem", "ForceTerm", "is_fused_term", "SERIAL_PARTICLES", "SERIAL_FORCE_PARTICLES", "GRID_OFFSETS"]

#: up to this many particles, light per-particle loops run serially on the CPU
SERIAL_PARTICLES = 65536
#: up to this many particles, the force passes run serially on the CPU (and a frame is one kernel)
SERIAL_FORCE_PARTICLES = 4096
#: with this many CPU threads or fewer, everything runs serially whatever the size: a serial loop
#: runs about 1.7x faster per element than Taichi's parallel loop, which two threads do not make up
#: (128x128 cloth, 2-core VM: 492 us a step serially, 690 us in parallel)
SERIAL_CPU_THREADS = 2

# what ParticleSystem._upload fills
STATE, SPRINGS, TOPOLOGY = 1, 2, 4



def _threads() -> int:
    """CPU threads this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


@ti.func
def _set_record(records: ti.template(), at, values: ti.template(), row):
    """A spring record's ``(rest_length, ks, kd, k_scale)`` from row ``row`` of an ``(S, 4)`` array."""
    records[at].rest_length, records[at].ks = values[row, 0], values[row, 1]
    records[at].kd, records[at].k_scale = values[row, 2], values[row, 3]


@ti.data_oriented
class ParticleSystem(SpringForces):
    """Particles and springs in Taichi fields, allocated once.

    Stable attributes (plugin API):
        n, n_springs: number of particles and springs.
        dtype: the Taichi float type of the run (``ti.f32`` or ``ti.f64``).
        x, v: positions [m] and velocities [m/s], ``ti.Vector.field(3)``, in the layout ``layout``
            (a structure of arrays on the CPU when the system has a cloth, else Taichi's default).
        mass, inv_mass: [kg] and [1/kg]; ``inv_mass == 0`` marks a pinned particle.
        a: acceleration scratch field [m/s^2] for integrators that need one.
        vector_field(): a new per-particle ``ti.Vector.field(3)`` in the layout of ``x``: for an
            integrator's trial states, which the force pass reads fastest in that layout.
        springs: one struct per spring (``i``, ``j``, ``rest_length``, ``ks``, ``kd``, ``k_scale``);
            ``rest_length``, ``ks``, ``kd`` are views of its members. ``k_scale`` is
            ``1 / l0`` for the strain model and 1 for hooke.
        gravity, drag: runtime parameters (assigning them takes effect at the next step).
        tearing, spring_alive: True when springs can break; then ``spring_alive`` is 1 for an intact
            spring, 0 for a broken one, by global spring index (else it has one element).
            ``enable_tearing()``, called in a constraint's ``bind``, turns tearing on.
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
        #: numpy's type of this precision
        self.numpy_dtype = np.float32 if fp == ti.f32 else np.float64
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
        self.serial = on_cpu and (self.n <= SERIAL_PARTICLES or _threads() <= SERIAL_CPU_THREADS)
        #: serialize the force passes (about ten times the work per particle); a compiled frame is one kernel
        self.serial_forces = on_cpu and (self.n <= SERIAL_FORCE_PARTICLES or _threads() <= SERIAL_CPU_THREADS)

        #: the grid path in strips of columns that LLVM vectorises (see SpringForces._grid_strips), where
        #: the force passes run serially on the CPU (a GPU's threads are its lanes, and a parallel CPU
        #: loop wants more items than a cloth has strips)
        self.grid_strips = self.serial_forces
        has_grid = grid and any(b.type == "cloth" for b in arrays.bodies)
        #: the layout of x, v and :meth:`vector_field`: a structure of arrays where the strips read
        #: neighbours column by column (one vector load, not three interleaved: 128x128 cloth on the
        #: 2-core VM, a force pass 436 us against 707), else Taichi's default
        self.layout = ti.Layout.SOA if self.grid_strips and has_grid else ti.Layout.AOS

        n, s = self.n, max(self.n_springs, 1)
        self.x = self.vector_field()
        self.v = self.vector_field()
        self.a = self.vector_field()
        self.mass = ti.field(fp, n)
        self.inv_mass = ti.field(fp, n)
        record = ti.types.struct(i=ti.i32, j=ti.i32, rest_length=fp, ks=fp, kd=fp, k_scale=fp)
        self.springs = record.field(shape=s)
        self.rest_length, self.ks, self.kd = self.springs.rest_length, self.springs.ks, self.springs.kd
        self._env = ti.field(fp, 4)  # gravity x, y, z [m/s^2] and drag [N s/m]: runtime values
        self._gravity_value, self._drag_value = tuple(float(g) for g in gravity), float(drag)
        runtime.upload(self._env, np.array([*self._gravity_value, self._drag_value]))
        self._sum3 = ti.Vector.field(3, fp, ())
        # the lanes of the general path's chunks and of the grid path's strips, as runtime values: a
        # constant trip count would be unrolled, not vectorised
        self._lanes = ti.field(ti.i32, 2)
        runtime.upload(self._lanes, np.array([STRIP, STRIP_COLUMNS]))

        # the grid path: one (nx, ny, first particle) per cloth, a table of its 12 stencil springs
        self.grids = [b for b in arrays.bodies if b.type == "cloth"] if grid else []
        self._grid_spring = record.field(shape=(max(len(self.grids), 1), len(GRID_OFFSETS)))
        # the general path: the springs of every other body, and the particles that gather them
        gridded = np.zeros(self.n, dtype=bool)
        on_grid = np.zeros(self.n_springs, dtype=bool)
        for body in self.grids:
            gridded[body.first_particle:body.first_particle + body.n] = True
            on_grid[body.first_spring:body.first_spring + body.n_springs] = True
        self._csr_index = np.flatnonzero(~on_grid)
        self.n_csr_springs = len(self._csr_index)
        loose = np.flatnonzero(~gridded)
        self.n_loose = len(loose)
        self._all_loose = self.n_loose == self.n
        self._csr = self.springs if self.n_csr_springs == self.n_springs else record.field(
            shape=max(self.n_csr_springs, 1))
        self.spring_force = ti.Vector.field(3, fp, max(self.n_csr_springs, 1))
        self._loose = ti.field(ti.i32, max(self.n_loose, 1))
        self._loose_index = loose
        # CSR adjacency: particle p owns entries adj_start[p] .. adj_start[p + 1] - 1, each
        # +(s + 1) where p is spring s's first end and -(s + 1) where it is the second
        self.adj_start = ti.field(ti.i32, n + 1)
        self.adj = ti.field(ti.i32, max(2 * self.n_csr_springs, 1))
        self._scales = (1.0, 1.0)
        tear_at = arrays.tear_at if arrays.tear_at is not None else np.full(self.n_springs, np.inf)
        #: True if some spring has a ``tear_at`` or a constraint breaks springs (see :meth:`enable_tearing`):
        #: the force passes then check and skip broken springs
        self.tearing = bool(np.isfinite(tear_at).any())
        self._tear_at = tear_at
        self._allocate_tearing()
        runtime.write(lambda: self._upload(STATE | SPRINGS | TOPOLOGY))
        self._copy_positions = Launch(self, "_positions")

    def vector_field(self):
        """A new ``ti.Vector.field(3)`` of one vector per particle, in :attr:`x`'s layout (for an
        integrator's trial states: the force pass reads them fastest in that layout)."""
        return ti.Vector.field(3, self.dtype, self.n, layout=self.layout)

    def _allocate_tearing(self) -> None:
        # 1 for an intact spring, 0 for a broken one, by global spring index; each spring's breaking
        # length squared; and where each force-path spring finds its index (one element each unless tearing)
        t = self.n_springs if self.tearing else 1
        self.spring_alive = ti.field(self.dtype, max(t, 1))
        self._break_length2 = ti.field(self.dtype, max(t, 1))
        self._grid_id = ti.field(ti.i32, (self.n if self.tearing and self.grids else 1, len(GRID_OFFSETS) // 2))
        self._csr_id = ti.field(ti.i32, max(self.n_csr_springs, 1) if self.tearing else 1)
        self._allocate_grid_force()

    def _allocate_grid_force(self) -> None:
        # the per-particle grid path's force of the spring from each cloth particle towards each of
        # the six +offsets [N]: only where that path runs (a GPU, a cloth that can tear); the CPU's
        # strips keep their springs in local arrays
        full = self.grids and (not self.grid_strips or self.tearing)
        self._grid_force = ti.Vector.field(3, self.dtype, (self.n if full else 1, len(GRID_OFFSETS) // 2))

    def enable_tearing(self) -> None:
        """Give every spring a broken flag, for a constraint that breaks the springs it holds (a
        ``distance`` constraint's ``tear_at``): call it in ``bind``, before a step compiles. The force
        passes then skip a broken spring and the drawn mesh splits along it, as for a spring's own
        ``tear_at``; springs without one never break in the force pass."""
        if self.tearing:
            return
        self.tearing = True
        self._allocate_tearing()   # (the one-element placeholders stay, unused)
        runtime.write(lambda: self._upload_tearing(STATE | TOPOLOGY))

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
            runtime.write(self._set_env)

    @property
    def drag(self) -> float:
        """Linear air drag [N s/m]: ``f = -drag v``."""
        return self._drag_value

    @drag.setter
    def drag(self, value) -> None:
        value = float(value)
        if value != getattr(self, "_drag_value", None):
            self._drag_value = value
            runtime.write(self._set_env)

    # -- set-up ---------------------------------------------------------------

    def to_float(self, array) -> np.ndarray:
        """``array`` as numpy floats of this system's precision (for ``from_numpy``)."""
        return np.ascontiguousarray(array, dtype=self.numpy_dtype)

    def _set_env(self) -> None:
        self._load_env(*self._gravity_value, self._drag_value)

    @ti.kernel
    def _load_env(self, gx: float, gy: float, gz: float, drag: float):
        self._env[0], self._env[1], self._env[2], self._env[3] = gx, gy, gz, drag

    def _spring_table(self, index=None) -> tuple[np.ndarray, np.ndarray]:
        """Ends ``(S, 2)`` and ``(rest_length, ks, kd, k_scale)`` ``(S, 4)`` of the springs (or those at ``index``)."""
        a = self.arrays
        index = slice(None) if index is None else index
        fks, fkd = self._scales
        rest = a.rest_lengths[index]
        values = np.stack([rest, a.ks[index] * fks, a.kd[index] * fkd,
                           np.where(a.strain[index], 1.0 / np.where(rest > 0, rest, 1.0), 1.0)], axis=1)
        return a.springs[index].astype(np.int32).reshape(-1, 2), values

    def _grid_table(self) -> np.ndarray:
        """The stencil springs of every cloth: ``(cloths, 12, 4)`` of rest length, ks, kd, k_scale."""
        arrays, (fks, fkd) = self.arrays, self._scales
        table = np.zeros((max(len(self.grids), 1), len(GRID_OFFSETS), 4))
        table[:, :, 3] = 1.0
        for g, body in enumerate(self.grids):
            nx, ny = body.grid
            first, springs = body.first_particle, slice(body.first_spring, body.first_spring + body.n_springs)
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
                table[g, o] = (rest, arrays.ks[k] * fks, arrays.kd[k] * fkd, 1.0 / rest if arrays.strain[k] else 1.0)
        return table

    def _upload(self, what: int) -> None:
        """Fill the fields from :attr:`arrays` (``what``: STATE, SPRINGS, TOPOLOGY bits) in one kernel."""
        a, fp, none_f, none_i = self.arrays, self.to_float, np.zeros((1, 4)), np.zeros((1, 2), np.int32)
        state = fp(np.concatenate([a.positions, np.where(a.pinned[:, None], 0.0, a.velocities),
                                   a.masses[:, None], np.where(a.pinned, 0.0, 1.0 / a.masses)[:, None]], axis=1))
        ends, values = self._spring_table() if self.n_springs else (none_i, none_f)
        csr_ends, csr_values = (self._spring_table(self._csr_index) if self.n_csr_springs else (none_i, none_f))
        # CSR adjacency of the general path's springs
        count = len(self._csr_index)
        owner = np.concatenate([csr_ends[:count, 0], csr_ends[:count, 1]])
        spring = np.concatenate([np.arange(count)] * 2)
        signed = np.concatenate([np.arange(1, count + 1), -np.arange(1, count + 1)])
        order = np.lexsort((spring, owner))
        start = np.zeros(self.n + 1, dtype=np.int64)
        np.add.at(start, owner + 1, 1)
        topology = np.zeros((self.n + 1 + max(2 * count, 1) + max(self.n_loose, 1), 1), dtype=np.int32)
        topology[:self.n + 1, 0] = np.cumsum(start)
        topology[self.n + 1:self.n + 1 + 2 * count, 0] = signed[order]
        base = self.n + 1 + max(2 * count, 1)
        topology[base:base + self.n_loose, 0] = self._loose_index
        grid = fp(self._grid_table().reshape(-1, 4))
        if self.tearing and what & (STATE | TOPOLOGY):
            self._upload_tearing(what)
        self._load(what, state, ends, fp(values), csr_ends, fp(csr_values), topology, grid,
                   self._csr is not self.springs)

    @ti.kernel
    def _load(self, what: ti.i32, state: ti.types.ndarray(), ends: ti.types.ndarray(), values: ti.types.ndarray(),
              csr_ends: ti.types.ndarray(), csr_values: ti.types.ndarray(), topology: ti.types.ndarray(),
              grid: ti.types.ndarray(), separate_csr: ti.i32):
        # one launch (and one compilation) for every field of the system
        if what & STATE:
            for p in range(self.n):
                for c in ti.static(range(3)):
                    self.x[p][c] = state[p, c]
                    self.v[p][c] = state[p, 3 + c]
                self.mass[p] = state[p, 6]
                self.inv_mass[p] = state[p, 7]
        if what & SPRINGS:
            for s in range(self.n_springs):
                _set_record(self.springs, s, values, s)
            if separate_csr:
                for s in range(self.n_csr_springs):
                    _set_record(self._csr, s, csr_values, s)
            for k in range(grid.shape[0]):
                _set_record(self._grid_spring, (k // ti.static(len(GRID_OFFSETS)), k % ti.static(len(GRID_OFFSETS))),
                            grid, k)
        if what & TOPOLOGY:
            for s in range(self.n_springs):
                self.springs[s].i = ends[s, 0]
                self.springs[s].j = ends[s, 1]
            if separate_csr:
                for s in range(self.n_csr_springs):
                    self._csr[s].i = csr_ends[s, 0]
                    self._csr[s].j = csr_ends[s, 1]
            for p in range(self.n + 1):
                self.adj_start[p] = topology[p, 0]
            for e in range(2 * self.n_csr_springs):
                self.adj[e] = topology[self.n + 1 + e, 0]
            base = self.n + 1 + ti.max(2 * self.n_csr_springs, 1)
            for k in range(self.n_loose):
                self._loose[k] = topology[base + k, 0]

    def _upload_tearing(self, what: int) -> None:
        """Every spring intact (STATE); breaking lengths and the force paths' spring indices (TOPOLOGY)."""
        a = self.arrays
        grid_id = np.full((self._grid_id.shape[0], len(GRID_OFFSETS) // 2), -1, dtype=np.int32)
        if what & TOPOLOGY and self.grids:
            for body in self.grids:
                nx, ny = body.grid
                k = np.arange(nx * ny)
                i, j = k % nx, k // nx
                for h in range(len(GRID_OFFSETS) // 2):
                    di, dj, _ = GRID_OFFSETS[2 * h]
                    inside = (0 <= i + di) & (i + di < nx) & (0 <= j + dj) & (j + dj < ny)
                    p = body.first_particle + k[inside]
                    grid_id[p, h] = self.spring_index(np.stack([p, p + dj * nx + di], axis=1))
        breaking = self.to_float(np.square(a.rest_lengths * (1.0 + self._tear_at)))
        csr_id = np.ascontiguousarray(self._csr_index[:max(self.n_csr_springs, 1)], dtype=np.int32)
        if not len(csr_id):
            csr_id = np.zeros(1, np.int32)
        self._load_tearing(what, breaking, grid_id, csr_id)

    @ti.kernel
    def _load_tearing(self, what: ti.i32, breaking: ti.types.ndarray(), grid_id: ti.types.ndarray(),
                      csr_id: ti.types.ndarray()):
        if what & STATE:
            for s in range(self.n_springs):
                self.spring_alive[s] = 1.0
        if what & TOPOLOGY:
            for s in range(self.n_springs):
                self._break_length2[s] = breaking[s]
            for p, h in ti.ndrange(grid_id.shape[0], grid_id.shape[1]):
                self._grid_id[p, h] = grid_id[p, h]
            for s in range(self.n_csr_springs):
                self._csr_id[s] = csr_id[s]

    def spring_index(self, pairs) -> np.ndarray:
        """The global index of the spring joining each particle pair of ``pairs`` (K, 2), either
        order; -1 where none does (host side, for topology: the renderer's torn triangles)."""
        if getattr(self, "_pair_lookup", None) is None:
            self._pair_lookup = {(int(i), int(j)): k for k, (i, j) in enumerate(self.arrays.springs)}
        lookup = self._pair_lookup
        return np.array([lookup.get((int(i), int(j)), lookup.get((int(j), int(i)), -1)) for i, j in pairs],
                        dtype=np.int32).reshape(-1)

    def broken_springs(self) -> np.ndarray:
        """Global indices of the springs that broke (``tear_at``), ascending (a copy, when asked)."""
        if not self.tearing:
            return np.zeros(0, dtype=np.int64)
        return np.flatnonzero(self.spring_alive.to_numpy()[:self.n_springs] == 0)

    def scale_springs(self, ks_scale: float = 1.0, kd_scale: float = 1.0) -> None:
        """Every spring's stiffness and damping set to its scene value times these factors."""
        self._scales = (float(ks_scale), float(kd_scale))
        runtime.write(lambda: self._upload(SPRINGS))

    def reset(self):
        """Back to the initial state of the scene (positions, velocities, pins)."""
        self._upload(STATE)
        self.time = 0.0

    # -- diagnostics ----------------------------------------------------------

    @ti.kernel
    def _measure_into(self, count: ti.i32, out: ti.types.ndarray()):
        # (non-finite values in x and v, kinetic, gravitational, spring energy) in one launch, into an
        # ndarray (see sandbox.kernels, rule 1)
        gravity = ti.Vector([self._env[0], self._env[1], self._env[2]])
        bad, kinetic, potential, spring = 0, 0.0, 0.0, 0.0
        for p in self.x:
            kinetic += 0.5 * self.mass[p] * self.v[p].norm_sqr()
            potential -= self.mass[p] * gravity.dot(self.x[p])
            for c in ti.static(range(3)):
                for value in ti.static((self.x[p][c], self.v[p][c])):
                    if ti.math.isnan(value) or ti.math.isinf(value):
                        bad += 1
        for s in range(count):
            record = self.springs[s]
            stretch = (self.x[record.j] - self.x[record.i]).norm() - record.rest_length
            energy = 0.5 * record.ks * record.k_scale * stretch * stretch
            if ti.static(self.tearing):
                energy *= self.spring_alive[s]   # a broken spring stores nothing
            spring += energy
        out[0], out[1], out[2], out[3] = ti.cast(bad, ti.f64), kinetic, potential, spring

    @ti.func
    def may_have_diverged(self, limit):
        """1 if a value of ``x`` or ``v`` may not be finite or kinetic + spring energy exceeds ``limit``
        [J], else 0: a compiled frame's divergence check, whose alarm the host's :meth:`health` then
        decides (it never misses what :meth:`health` finds; a sum that overflows may alarm falsely).

        Serial loops that stop early: about 1,250 LLVM instructions in the cape's frame kernel,
        against 1,740 for the reductions of :meth:`health` (a kernel that every integrator switch
        compiles again).
        """
        kinetic, spring = ti.cast(0.0, self.dtype), ti.cast(0.0, self.dtype)
        values = ti.cast(0.0, self.dtype)   # every component of x and v: not finite if one is
        for p in range(self.n):
            xp, vp = self.x[p], self.v[p]
            values += xp[0] + xp[1] + xp[2] + vp[0] + vp[1] + vp[2]
            kinetic += 0.5 * self.mass[p] * norm_sqr3(vp)
            if kinetic > limit:
                break
        if kinetic <= limit:
            for s in range(self.n_springs):
                record = self.springs[s]
                stretch = norm3(self.x[record.j] - self.x[record.i]) - record.rest_length
                energy = 0.5 * record.ks * record.k_scale * stretch * stretch
                if ti.static(self.tearing):
                    energy *= self.spring_alive[s]
                spring += energy
                if kinetic + spring > limit:
                    break
        total = kinetic + spring
        return ti.cast(ti.math.isnan(values) or ti.math.isinf(values) or ti.math.isnan(total)
                       or ti.math.isinf(total) or total > limit, ti.i32)

    def _measure(self, count: int) -> np.ndarray:
        out = np.zeros(4, dtype=np.float64)
        self._measure_into(count, out)
        return out

    def health(self) -> tuple[bool, float]:
        """``(every position and velocity is finite, kinetic + spring energy [J])``, one reduction."""
        bad, kinetic, _, spring = self._measure(self.n_springs)
        return bad == 0, float(kinetic) + float(spring)

    def energy(self) -> dict[str, float]:
        """Kinetic, gravitational and spring energy and their total [J] (one reduction)."""
        _, kinetic, gravity, spring = (float(e) for e in self._measure(self.n_springs))
        return {"kinetic": kinetic, "gravity": gravity, "spring": spring,
                "total": kinetic + gravity + spring}

    def initial_energy(self) -> dict[str, float]:
        """Kinetic and spring energy [J] of the scene's initial state (what :meth:`energy` reads after
        :meth:`reset`), from :attr:`arrays` in float64 on the host: no kernel to compile for a number
        that a simulation needs once, as it starts (the reduction's compile is 35 ms of the cape's
        start on the 2-core VM)."""
        a = self.arrays
        v = np.where(a.pinned[:, None], 0.0, a.velocities)
        kinetic = 0.5 * float(np.sum(a.masses * np.einsum("ij,ij->i", v, v)))
        spring = 0.0
        if self.n_springs:
            ends, values = self._spring_table()
            rest, ks, _, k_scale = values.T
            stretch = np.linalg.norm(a.positions[ends[:, 1]] - a.positions[ends[:, 0]], axis=1) - rest
            spring = 0.5 * float(np.sum(ks * k_scale * stretch * stretch))
        return {"kinetic": kinetic, "spring": spring}

    @ti.kernel
    def _momentum(self):
        self._sum3[None] = zeros(self.dtype, 3)
        for q in self.v:
            self._sum3[None] += self.mass[q] * self.v[q]

    def momentum(self) -> np.ndarray:
        """Total linear momentum [kg m/s]."""
        self._momentum()
        return self._sum3.to_numpy().astype(np.float64)

    def state_is_finite(self) -> bool:
        """True if every position and velocity is a finite number (a reduction, no copy)."""
        return self.health()[0]

    # -- copies ---------------------------------------------------------------

    @ti.kernel
    def _set_particle(self, p: ti.i32, px: float, py: float, pz: float, vx: float, vy: float, vz: float):
        # scalars, not vector arguments (see sandbox.kernels, rule 1)
        self.x[p] = ti.Vector([px, py, pz])
        self.v[p] = ti.Vector([vx, vy, vz])

    def set_particle(self, p: int, position, velocity) -> None:
        """Put particle ``p`` at ``position`` [m] with ``velocity`` [m/s]."""
        self._set_particle(p, *[float(c) for c in position], *[float(c) for c in velocity])

    @ti.kernel
    def _positions(self, out: ti.types.ndarray(), load: ti.i32):
        # x into ``out`` (n x 3), or ``out`` into x with ``load``: a serial loop on the CPU, where the
        # fields' own to_numpy / from_numpy are parallel loops that wake Taichi's thread pool, which on
        # a busy CPU waits for a core (the cape's 896 positions: 9 us through Launch against 64 for
        # to_numpy, idle; py-spy put 1.7 ms a frame on from_numpy in the export's drawing process)
        ti.loop_config(serialize=self.serial)
        for p in range(self.n):
            for c in ti.static(range(3)):
                if load:
                    self.x[p][c] = out[p, c]
                else:
                    out[p, c] = self.x[p][c]

    def read_positions(self, out: np.ndarray | None = None) -> np.ndarray:
        """The positions [m] as ``n x 3`` numpy floats of this system's precision (into ``out``, C-contiguous,
        if given); one launch (through :class:`~sandbox.kernels.Launch`), no copy of the field's own."""
        if out is None:
            out = np.empty((self.n, 3), self.numpy_dtype)
        self._copy_positions(out, 0)
        return out

    def write_positions(self, values: np.ndarray) -> None:
        """Set every position [m] from an ``n x 3`` array (as :meth:`read_positions` gives), one launch."""
        values = self.to_float(values)
        if values.shape != (self.n, 3):
            raise ValueError(f"positions of {self.n} particles are {self.n} x 3, got {values.shape}")
        self._copy_positions(values, 1)

    @ti.kernel
    def copy_state(self, x_from: ti.template(), v_from: ti.template(), x_to: ti.template(), v_to: ti.template()):
        copy(x_from, x_to, self.serial)
        copy(v_from, v_to, self.serial)
