"""The force side of a particle system: springs with dampers, gravity, drag and force terms.

:class:`SpringForces` is the part of :class:`~sandbox.system.ParticleSystem` that evaluates the
physics at a trial state, for compiled steps (``ti.func`` s: :meth:`SpringForces.accelerations`,
:meth:`SpringForces.force_differential`) and from Python (``eval_acceleration``,
``eval_force_differential``). Two spring paths give the same forces:

- the **grid path** for ``type: cloth``: a cloth's springs are implicit in its grid, so each
  particle's six springs towards +offsets are evaluated once (the stencil of Taichi's
  ``mass_spring_3d_ggui.py``) and each particle gathers its twelve: on the CPU in strips of
  columns that LLVM vectorises (:meth:`SpringForces._grid_strips`), on a GPU and for a cloth that
  can tear particle by particle;
- the **general path** for ``type: particles``: springs are packed records, evaluated once each
  into a per-spring force field (on the CPU in vectorised chunks, :meth:`SpringForces._csr_chunks`)
  and gathered per particle over a signed CSR adjacency.

Neither needs atomics, so results are deterministic. :class:`ForceTerm` is the seam for extra
forces (wind, obstacle repulsion).
"""

import taichi as ti

from .build import BENDING, SHEAR, STRUCTURAL
from .kernels import _in_kernels, dot3, norm_sqr3, zeros

__all__ = ["ForceTerm", "SpringForces", "is_fused_term", "GRID_OFFSETS", "STRIP", "STRIP_COLUMNS", "grid_strips",
           "FORCE", "DIFFERENTIAL", "DEFINITE"]

# the spring passes: accelerations, the force's exact differential, its definite part
FORCE, DIFFERENTIAL, DEFINITE = 0, 1, 2


#: the grid path's stencil: (column offset, row offset, spring family) of a particle's neighbours
GRID_OFFSETS = ((1, 0, STRUCTURAL), (-1, 0, STRUCTURAL), (0, 1, STRUCTURAL), (0, -1, STRUCTURAL),
                (1, 1, SHEAR), (-1, -1, SHEAR), (-1, 1, SHEAR), (1, -1, SHEAR),
                (2, 0, BENDING), (-2, 0, BENDING), (0, 2, BENDING), (0, -2, BENDING))

#: on the CPU, the general path evaluates its springs this many at a time (its local arrays' length)
STRIP = 32
#: on the CPU, the grid path walks a cloth in strips of at most this many columns (:func:`grid_strips`)
STRIP_COLUMNS = 64
# (SpringForces._grid_strips keeps the springs of the last two rows: every +offset reaches at most two
# rows down, and only (0, 2) two)
assert [dj for _, dj, _ in GRID_OFFSETS[::2]] == [0, 1, 1, 1, 0, 2]


#: the lanes of LLVM's vectorised loops in the strips (eight floats to an AVX2 register, two of doubles)
VECTOR = 8
# grid_strips' cost model, ns of a strip's row on the 2-core VM: a spring left to a vectorised loop's
# scalar remainder, and a strip's own overhead (its loops' set-up, the halo's springs). Fitted to
# symplectic Euler on cloths 20-32 columns wide, in one strip and in two (400 steps a call, one process)
REMAINDER_LANE_NS, STRIP_ROW_NS = 6, 60


def grid_strips(nx: int) -> tuple[int, int]:
    """``(strips, columns)`` for a cloth ``nx`` columns wide: strips of ``columns`` (the last may be
    narrower), at most :data:`STRIP_COLUMNS`, laid out to leave the fewest springs to LLVM's scalar
    remainders for what the strips cost.

    A row of a strip runs six loops over springs, one per family. LLVM vectorises each and leaves
    its last ``lanes % VECTOR`` springs to a scalar remainder, several times as dear a spring. A
    cloth in one strip has ``nx - |di|`` springs of offset ``di`` in a row: a 32-column cloth left
    27 of its 187 to the remainders. Two strips of 16 leave none (a strip at the cloth's edge has
    exactly its columns' springs), for one more strip's overhead: 32 x 32 symplectic Euler,
    15.2-16.6 against 20.1-20.2 ns a particle-step; 24 x 32, 17.4 against 21.2. Fewer, wider
    walks down the rows cost less on large cloths (512²: 18.5-20.9 ns in strips of 64 columns,
    24.5-28.6 in strips of 32, 17.3-17.9 in strips of 128; but with 128 a 128² cloth's first compile,
    cold cache, took 5.5-6.8 s against 2.0-3.5). All measured on the 2-core VM, one process, 40 or
    400 steps a call. A cloth in two strips rather than one compiles longer: a warm switch
    (explicit Euler, midpoint, RK4) on a 24- or 32-column scene took 0.1-0.2 s more (README,
    Performance).
    """
    options = [(-(-nx // c), c) for c in range(VECTOR, STRIP_COLUMNS + 1, VECTOR) if c < nx]
    if nx <= STRIP_COLUMNS:
        options.append((1, nx))
    return min(options, key=lambda o: (REMAINDER_LANE_NS * _remainder_lanes(nx, *o) + STRIP_ROW_NS * o[0], o[0]))


def _remainder_lanes(nx: int, strips: int, columns: int) -> int:
    """The springs a row of ``SpringForces._grid_strips`` leaves to scalar remainders."""
    lanes = 0
    for strip in range(strips):
        i0 = strip * columns
        for di, _, _ in GRID_OFFSETS[::2]:
            start, end = family_lanes(di, i0, min(columns, nx - i0), nx)
            lanes += max(end - start, 0) % VECTOR
    return lanes


@_in_kernels
def family_lanes(di: int, i0, m, nx: int):
    """``(start, end)``: the lanes ``k`` of a row of a strip (lane ``k`` is column ``i0 - 2 + k``; the strip
    has ``m`` columns) whose springs towards ``+(di, dj)`` it evaluates: those the strip's particles
    hold, and those its particles are the ``-(di, dj)`` neighbours of, that are on the cloth
    (``nx`` columns). Python numbers, or values in a kernel."""
    lo, hi_extra = 2 - max(di, 0), max(-di, 0)
    return ti.max(lo, 2 - i0, 2 - i0 - di), ti.min(m + 2 + hi_extra, nx + 2 - i0, nx + 2 - i0 - di)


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


def _same(a, b) -> bool:
    """``a is b`` for ``ti.static`` (Taichi scope has no ``is``)."""
    return a is b


@ti.data_oriented
class SpringForces:
    """The force evaluation of :class:`~sandbox.system.ParticleSystem` (a base class: it reads the
    system's fields and layout: ``x``, ``v``, ``mass``, ``inv_mass``, the spring records, ``grids``,
    the CSR adjacency, ``_env`` and ``force_terms``)."""


    @ti.func
    def _spring_force(self, rest, stiffness, kd, xi, xj, vi, vj):
        """Force on ``i`` of a spring (``stiffness``: ks, or ks / l0 for strain) with damper; none for coincident ends."""
        d = xj - xi
        length2 = norm_sqr3(d)
        length = ti.sqrt(ti.max(length2, 1e-24))  # the one square root of the spring
        r = d * (1.0 / length)
        # f_ij = ks (|d| - l0) r + kd ((v_j - v_i) . r) r on i; strain: ks / l0. (|d| - l0 from the
        # square root itself is exactly 0 at rest, so a cloth at its rest lengths feels no force.)
        f = (stiffness * (length - rest) + kd * dot3(vj - vi, r)) * r
        # coincident ends (or a state gone NaN): no defined direction, no force; a select, not a
        # branch, so that loops over springs vectorise
        return ti.select(length2 > 1e-24, f, 0.0)

    @ti.func
    def _spring_differential(self, rest, stiffness, kd, xi, xj, vi, vj, dxi, dxj, dvi, dvj, definite: ti.template()):
        """The change of :meth:`_spring_force` on ``i`` for the changes ``dx``, ``dv`` of both ends [N].

        With ``d = x_j - x_i``, ``L = |d|``, ``r = d / L``, ``u = v_j - v_i`` and ``dd`` the part of
        ``dx_j - dx_i`` across ``r``: ``k ((r.dd_along) r + (1 - l0 / L) dd)`` from the spring,
        ``kd (r.du) r`` from the damper's velocity and ``kd / L ((u.dd) r + (u.r) dd)`` from its turning
        direction. ``definite`` drops the last term and clamps ``1 - l0 / L`` at zero (a compressed
        spring), which makes the position part symmetric negative semi-definite (Choi and Ko 2002), as a
        conjugate-gradient solve needs.
        """
        d = xj - xi
        length2 = norm_sqr3(d)
        df = zeros(self.dtype, 3)
        if length2 > 1e-24:
            inv_length = ti.rsqrt(length2)
            r = d * inv_length
            ddx, ddv = dxj - dxi, dvj - dvi
            along = dot3(r, ddx)
            across = ddx - along * r
            geometric = 1.0 - rest * inv_length
            if ti.static(definite):
                geometric = ti.max(geometric, 0.0)
            df = stiffness * (along * r + geometric * across) + kd * dot3(r, ddv) * r
            if ti.static(not definite):
                u = vj - vi
                df += kd * inv_length * (dot3(u, across) * r + dot3(u, r) * across)
        return df

    @ti.func
    def _pair(self, mode: ti.template(), rest, stiffness, kd, x, v, dx, dv, i, j, xi, vi):
        """What a spring from ``i`` to ``j`` contributes on ``i`` in pass ``mode`` (force or its change)."""
        out = zeros(self.dtype, 3)
        if ti.static(mode == FORCE):
            out = self._spring_force(rest, stiffness, kd, xi, x[j], vi, v[j])
        else:
            out = self._spring_differential(rest, stiffness, kd, xi, x[j], vi, v[j], dx[i], dx[j], dv[i], dv[j],
                                            ti.static(mode == DEFINITE))
        return out

    @ti.func
    def _free_acceleration(self, x, v, p, f, t):
        """Acceleration of particle ``p`` from the spring force ``f`` plus gravity, drag and force terms."""
        acc = zeros(self.dtype, 3)
        w = self.inv_mass[p]
        if w > 0:
            acc = (f - self._env[3] * v[p]) * w + ti.Vector([self._env[0], self._env[1], self._env[2]])
            for term in ti.static(self.fused_terms()):
                acc += term.acceleration(x, v, p, t)
        return acc

    @ti.func
    def _free_differential(self, x, v, dx, dv, p, df, t):
        """The change of particle ``p``'s force [N] from the springs' ``df``, drag and force terms that
        define ``differential``; zero for a pinned particle (its motion is prescribed)."""
        out = zeros(self.dtype, 3)
        if self.inv_mass[p] > 0:
            da = zeros(self.dtype, 3)
            for term in ti.static(self.differential_terms()):
                da += term.differential(x, v, dx, dv, p, t)
            out = df - self._env[3] * dv[p] + self.mass[p] * da
        return out

    @ti.func
    def accelerations(self, x, v, a, t):
        """``a = a(x, v, t)`` for every particle, in a compiled step (a ``ti.func`` with its own loops).

        Sums gravity, springs with dampers, linear drag and every fused force
        term; zero for pinned particles. ``x``, ``v``, ``a`` are fields of the
        shape of :attr:`x` (the integrator's own trial fields).
        """
        # springs break only on the state itself, never at an integrator's trial state
        self._spring_pass(FORCE, x, v, x, v, a, t, ti.static(self.tearing and _same(x, self.x)))

    @ti.func
    def force_differential(self, x, v, dx, dv, df, t, definite: ti.template()):
        """``df = (df/dx) dx + (df/dv) dv`` at the state ``(x, v)``: the force's Jacobian times a vector [N].

        For implicit integrators (a Newton step solved by conjugate gradients needs only these
        products, never the matrix). Covers springs, dampers, drag and the force terms that define
        ``differential``; gravity has none; other terms are left explicit. Zero for pinned particles,
        so a solve on free particles only is the filtered system of Baraff and Witkin (1998).
        ``definite`` (compile time) keeps the position part symmetric negative semi-definite (see
        :meth:`_spring_differential`); without it the product is the exact Jacobian's.
        """
        self._spring_pass(ti.static(DEFINITE if definite else DIFFERENTIAL), x, v, dx, dv, df, t, False)

    @ti.func
    def _spring_pass(self, mode: ti.template(), x, v, dx, dv, out, t, tear: ti.template()):
        # the springs' forces (mode FORCE: out = accelerations) or their change (out = force differential),
        # each spring evaluated once and gathered per particle, without atomics
        if ti.static(self.n_csr_springs > 0 and self.serial_forces and not self.tearing):
            self._csr_chunks(mode, x, v, dx, dv)   # the CPU: vectorised chunks
        elif ti.static(self.n_csr_springs > 0):   # (a GPU's threads; a spring that breaks has one writer)
            ti.loop_config(serialize=self.serial_forces)
            for s in range(self.n_csr_springs):
                spring = self._csr[s]
                f = self._pair(mode, spring.rest_length, spring.ks * spring.k_scale, spring.kd,
                               x, v, dx, dv, spring.i, spring.j, x[spring.i], v[spring.i])
                if ti.static(self.tearing):
                    f *= self._intact(self._csr_id[s], x[spring.i], x[spring.j], tear)
                self.spring_force[s] = f
        for g in ti.static(range(len(self.grids))):
            nx, ny = ti.static(self.grids[g].grid)
            first = ti.static(self.grids[g].first_particle)
            # each spring once: the six springs from a particle towards +offsets ...
            # the cloth's six spring records, read once for the loop (it cannot know that the force
            # stores below leave them alone)
            table = zeros(self.dtype, ti.static(len(GRID_OFFSETS) // 2), 4)
            for h in ti.static(range(len(GRID_OFFSETS) // 2)):
                record = self._grid_spring[g, 2 * h]
                table[h, 0], table[h, 1] = record.rest_length, record.ks
                table[h, 2], table[h, 3] = record.kd, record.k_scale
            if ti.static(self.grid_strips and not self.tearing):   # the CPU: vectorised strips
                self._grid_strips(mode, x, v, dx, dv, out, t, table, nx, ny, first)
            else:   # particle by particle (GPU threads; a spring that breaks has one writer)
                ti.loop_config(serialize=self.serial_forces)
                for k in range(nx * ny):
                    p = first + k
                    i, j = k % nx, k // nx
                    xp, vp = x[p], v[p]
                    for h in ti.static(range(len(GRID_OFFSETS) // 2)):
                        di, dj = ti.static(GRID_OFFSETS[2 * h][0], GRID_OFFSETS[2 * h][1])
                        f = zeros(self.dtype, 3)
                        if 0 <= i + di < nx and 0 <= j + dj < ny:
                            f = self._pair(mode, table[h, 0], table[h, 1] * table[h, 3], table[h, 2],
                                           x, v, dx, dv, p, p + dj * nx + di, xp, vp)
                            if ti.static(self.tearing):
                                f *= self._intact(self._grid_id[p, h], xp, x[p + dj * nx + di], tear)
                        self._grid_force[p, h] = f
                # ... then each particle gathers its twelve: +f from its own, -f from its neighbours'
                ti.loop_config(serialize=self.serial_forces)
                for k in range(nx * ny):
                    p = first + k
                    i, j = k % nx, k // nx
                    f = zeros(self.dtype, 3)
                    for h in ti.static(range(len(GRID_OFFSETS) // 2)):
                        di, dj = ti.static(GRID_OFFSETS[2 * h][0], GRID_OFFSETS[2 * h][1])
                        f += self._grid_force[p, h]
                        if 0 <= i - di < nx and 0 <= j - dj < ny:
                            f -= self._grid_force[p - dj * nx - di, h]
                    self._finish_particle(mode, x, v, dx, dv, out, p, f, t)
        if ti.static(self.n_loose > 0):
            ti.loop_config(serialize=self.serial_forces)
            for k in range(self.n_loose):
                p = k
                if ti.static(not self._all_loose):
                    p = self._loose[k]
                f = zeros(self.dtype, 3)
                for e in range(self.adj_start[p], self.adj_start[p + 1]):
                    s = self.adj[e]
                    if s > 0:
                        f += self.spring_force[s - 1]
                    else:
                        f -= self.spring_force[-s - 1]
                self._finish_particle(mode, x, v, dx, dv, out, p, f, t)

    @ti.func
    def _csr_chunks(self, mode: ti.template(), x, v, dx, dv):
        """The general path's springs on the CPU, :data:`STRIP` at a time: each chunk's forces go into
        local arrays first, in a loop that LLVM vectorises (a loop that stores to a field does not;
        see :meth:`_grid_strips`), then into ``spring_force``. The same values as one serial loop
        over the springs, bit for bit (the 128² cloth as a ``particles`` body, f32 and f64, after 300
        RK4 steps), in less time (2-core VM: a force pass 1,212 -> 756 us).
        """
        W = ti.static(STRIP)
        ti.loop_config(serialize=True)
        for chunk in range((self.n_csr_springs + W - 1) // W):
            s0 = chunk * W
            # (read at run time: with a constant trip count LLVM unrolls the loop instead)
            m = ti.min(self._lanes[0], self.n_csr_springs - s0)
            out = [zeros(self.dtype, W) for _ in ti.static(range(3))]
            for k in range(m):
                spring = self._csr[s0 + k]
                f = self._pair(mode, spring.rest_length, spring.ks * spring.k_scale, spring.kd,
                               x, v, dx, dv, spring.i, spring.j, x[spring.i], v[spring.i])
                for a in ti.static(range(3)):
                    out[a][k] = f[a]
            for k in range(m):
                self.spring_force[s0 + k] = ti.Vector([out[0][k], out[1][k], out[2][k]])

    @ti.func
    def _grid_strips(self, mode: ti.template(), x, v, dx, dv, out, t, table, nx: ti.template(),
                     ny: ti.template(), first: ti.template()):
        """The grid path on the CPU: a cloth in strips of columns (:func:`grid_strips`), walked row by row.

        Every loop over a row of a strip reads fields and writes only local arrays, so LLVM
        vectorises it (a loop that stores to a field does not: to LLVM the store might move the
        field's base pointer); only the last loop, which stores each particle's result, is scalar.
        Each spring is evaluated once, as on the per-particle path: a row keeps its springs
        towards +offsets in local arrays (lane ``k`` is column ``i0 - 2 + k``: the strip's columns
        and two more on either side), and the next two rows take their springs towards -offsets
        from there. The sums run in the per-particle path's order.
        """
        strips, columns = ti.static(grid_strips(nx))
        W, H = ti.static(columns + 4, len(GRID_OFFSETS) // 2)
        ti.loop_config(serialize=self.serial_forces)
        for strip in range(strips):
            i0 = strip * columns
            # (the lanes' limit read at run time: with a constant trip count LLVM unrolls the row loops
            # instead of vectorising them)
            m = ti.min(self._lanes[1], columns, nx - i0)
            # per spring family h and axis: this row's springs, the last row's; and the row before
            # that's for the one family that reaches two rows down, (0, 2)
            here = [[zeros(self.dtype, W) for _ in ti.static(range(3))] for _ in ti.static(range(H))]
            last = [[zeros(self.dtype, W) for _ in ti.static(range(3))] for _ in ti.static(range(H))]
            before = [zeros(self.dtype, W) for _ in ti.static(range(3))]
            total = [zeros(self.dtype, W) for _ in ti.static(range(3))]
            for j in range(ny):
                row = first + j * nx + i0 - 2  # the particle of lane 0
                for h in ti.static(range(H)):
                    di, dj = ti.static(GRID_OFFSETS[2 * h][0], GRID_OFFSETS[2 * h][1])
                    # the lanes read of this family: the strip's columns, and those whose -offset
                    # neighbours they are (di to the left, or one to the right for di = -1)
                    lo, hi_extra = ti.static(2 - max(di, 0), max(-di, 0))
                    for k in range(lo, m + 2 + hi_extra):
                        for a in ti.static(range(3)):
                            here[h][a][k] = 0.0
                    if j + dj < ny:  # the columns whose neighbour (i + di, j + dj) is on the cloth
                        start, end = family_lanes(di, i0, m, nx)
                        for k in range(start, end):
                            p = row + k
                            f = self._pair(mode, table[h, 0], table[h, 1] * table[h, 3], table[h, 2],
                                           x, v, dx, dv, p, p + dj * nx + di, x[p], v[p])
                            for a in ti.static(range(3)):
                                here[h][a][k] = f[a]
                # each particle: +f of its six springs, -f of the six its neighbours hold towards it
                for k in range(2, m + 2):
                    for a in ti.static(range(3)):
                        f = ti.cast(0.0, self.dtype)
                        for h in ti.static(range(H)):
                            di, dj = ti.static(GRID_OFFSETS[2 * h][0], GRID_OFFSETS[2 * h][1])
                            f += here[h][a][k]
                            if ti.static(dj == 0):
                                f -= here[h][a][k - di]
                            elif ti.static(dj == 1):
                                f -= last[h][a][k - di]
                            else:  # (0, 2)
                                f -= before[a][k - di]
                        total[a][k] = f
                for k in range(2, m + 2):
                    self._finish_particle(mode, x, v, dx, dv, out, row + k,
                                          ti.Vector([total[0][k], total[1][k], total[2][k]]), t)
                # the next two rows read this row's springs down
                for k in range(W):
                    for a in ti.static(range(3)):
                        for h in ti.static(range(H)):
                            if ti.static(GRID_OFFSETS[2 * h][1] == 2):
                                before[a][k] = last[h][a][k]
                        for h in ti.static(range(H)):
                            if ti.static(GRID_OFFSETS[2 * h][1] > 0):
                                last[h][a][k] = here[h][a][k]

    @ti.func
    def _intact(self, s, xi, xj, tear: ti.template()):
        """1 for an intact spring ``s`` (global index), 0 for a broken one. With ``tear`` (the force
        pass on the state), a spring stretched past ``(1 + tear_at) l0`` breaks here, for good: its
        force stops on both ends at once, so momentum is kept. Each spring has one writer."""
        alive = self.spring_alive[s]
        if ti.static(tear):
            if alive > 0 and norm_sqr3(xj - xi) > self._break_length2[s]:
                alive = 0.0
                self.spring_alive[s] = 0.0
        return alive

    @ti.func
    def _finish_particle(self, mode: ti.template(), x, v, dx, dv, out, p, f, t):
        if ti.static(mode == FORCE):
            out[p] = self._free_acceleration(x, v, p, f, t)
        else:
            out[p] = self._free_differential(x, v, dx, dv, p, f, t)

    def fused_terms(self) -> list[ForceTerm]:
        """The force terms that compiled steps inline (in order)."""
        return [term for term in self.force_terms if is_fused_term(term)]

    def differential_terms(self) -> list[ForceTerm]:
        """The fused force terms that define ``differential`` (see :meth:`force_differential`)."""
        return [term for term in self.fused_terms() if getattr(type(term), "differential", None) is not None]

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

    def eval_force_differential(self, x, v, dx, dv, df, t: float | None = None, definite: bool = False):
        """Write ``(df/dx) dx + (df/dv) dv`` at state ``(x, v)`` into ``df`` [N] (see :meth:`force_differential`)."""
        t = self.time if t is None else t
        key = (tuple(id(term) for term in self.fused_terms()), bool(definite))
        if getattr(self, "_differential", None) is None or self._differential.key != key:
            self._differential = _Differential(self, key)
        self._differential.run(x, v, dx, dv, df, t)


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


@ti.data_oriented
class _Differential:
    """One kernel around :meth:`ParticleSystem.force_differential` for a given set of fused terms."""

    def __init__(self, system, key):
        self.system, self.key, self.definite = system, key, key[1]

    @ti.kernel
    def _run(self, x: ti.template(), v: ti.template(), dx: ti.template(), dv: ti.template(), df: ti.template(),
             t: float):
        self.system.force_differential(x, v, dx, dv, df, t, ti.static(self.definite))

    def run(self, x, v, dx, dv, df, t: float) -> None:
        self._run(x, v, dx, dv, df, t)
