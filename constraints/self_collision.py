"""Self-collision: particles keep a thickness from every particle they share no spring with.

Each particle keeps a list of its contact candidates: the particles within ``thickness +
margin`` of it that share no spring with it, found through a hashed grid of cells of that size
(a counting sort). The lists are rebuilt, at the start of a step, whenever some particle has
moved more than a quarter of the margin since the last build (a Verlet list: a pair that can
touch within the step is still listed), so a cloth at rest costs little. The relaxation passes
push apart each listed pair ``p, q`` closer than the thickness ``h`` (``d = x_q - x_p``,
``n = d / |d|``),

    x_p -= w_p / (w_p + w_q) (h - |d|) n,

gathered per particle and averaged over its contacts (Jacobi, Macklin et al. 2014, sec. 4.2:
race-free, the same bit for bit, run to run, serial or parallel). Friction, once after the
passes, removes the fraction ``friction`` of each contact's relative sliding over the step
(PBD's position-level friction, without the Coulomb cone). A particle that moves more than
about ``margin / 4`` in one step can miss a contact; a list holds at most ``NEIGHBOURS``
candidates (``overflow`` counts the rest).

Particle-particle contact only: a particle can slip through the middle of a triangle whose
corners are more than ``2 h`` apart, so ``thickness`` should be close to the cloth's particle
spacing.
"""

from typing import Annotated

import numpy as np
import taichi as ti
from pydantic import BaseModel, ConfigDict, Field, Strict

from sandbox import Constraint, register_constraint, runtime

__all__ = ["SelfCollision", "SelfCollisionParams"]

_HASH = (73856093, 19349663, 83492791)
#: at most this many contact candidates a particle a step (a cloth layer packs about 8 at margin = thickness / 4)
NEIGHBOURS = 32


class SelfCollisionParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    thickness: Annotated[float, Strict(), Field(gt=0)] = Field(
        description="the least distance between two particles that share no spring [m]")
    friction: Annotated[float, Strict(), Field(ge=0, le=1)] = Field(
        0.3, description="fraction of a contact's relative sliding removed each step")
    margin: Annotated[float, Strict(), Field(gt=0)] | None = Field(
        None, description="added to the thickness for the contact lists [m]: they are rebuilt when a particle "
                          "has moved a quarter of it; default: a quarter of the thickness")


@register_constraint("self_collision")
@ti.data_oriented
class SelfCollision(Constraint):
    """Self-collision: particles sharing no spring stay a thickness apart, with friction (a hashed grid)."""

    params_model = SelfCollisionParams
    methods = ("jacobi",)
    fused = True

    def __init__(self, thickness: float, friction: float = 0.3, margin: float | None = None):
        params = SelfCollisionParams(thickness=thickness, friction=friction, margin=margin)
        self.thickness, self.friction = params.thickness, params.friction
        self.margin = 0.25 * params.thickness if params.margin is None else params.margin

    def bind(self, system, method: str = "jacobi", omega: float = 1.0) -> None:
        super().bind(system, method, omega)
        n = system.n
        self.cell = self.thickness + self.margin
        self.buckets = 1 << max(int(np.ceil(np.log2(2 * n))), 4)   # a power of two >= 2 n
        self.cell_of = ti.Vector.field(3, ti.i32, n)    # each particle's cell at the start of the step
        self.bucket_count = ti.field(ti.i32, self.buckets)
        self.bucket_start = ti.field(ti.i32, self.buckets + 1)
        self.sorted = ti.field(ti.i32, n)                # particles by bucket
        self.dx = ti.Vector.field(3, system.dtype, n)
        self.neighbours = ti.field(ti.i32, (n, NEIGHBOURS))
        self.neighbour_count = ti.field(ti.i32, n)
        #: candidates that did not fit in a particle's list, summed over the run
        self.overflow = ti.field(ti.i32, ())
        #: the positions at the last build of the lists, the largest move since [m^2], and the builds so far
        self.x_built = ti.Vector.field(3, system.dtype, n)
        self._moved = ti.field(system.dtype, ())
        self.builds = ti.field(ti.i32, ())
        runtime.write(lambda: self.x_built.fill(1e30))   # the first step builds
        # the particles each one shares a spring with (CSR): those pairs are never in contact
        ends = system.arrays.springs
        owner = np.concatenate([ends[:, 0], ends[:, 1]]) if len(ends) else np.zeros(0, np.int64)
        other = np.concatenate([ends[:, 1], ends[:, 0]]) if len(ends) else np.zeros(0, np.int64)
        order = np.lexsort((other, owner))
        starts = np.zeros(n + 1, np.int64)
        np.add.at(starts, owner + 1, 1)
        self.joined_start = ti.field(ti.i32, n + 1)
        self.joined = ti.field(ti.i32, max(len(other), 1))
        starts, joined = np.cumsum(starts).astype(np.int32), other[order].astype(np.int32)
        runtime.write(lambda: self._load(starts, joined if len(joined) else np.zeros(1, np.int32)))

    @ti.kernel
    def _load(self, starts: ti.types.ndarray(), joined: ti.types.ndarray()):
        for p in range(self.system.n + 1):
            self.joined_start[p] = starts[p]
        for e in range(joined.shape[0]):
            self.joined[e] = joined[e]

    # -- the grid -----------------------------------------------------------------------

    @ti.func
    def _bucket(self, c):
        h = (c[0] * _HASH[0]) ^ (c[1] * _HASH[1]) ^ (c[2] * _HASH[2])
        return h & (self.buckets - 1)

    @ti.func
    def _joined(self, p, q):
        found = False
        for e in range(self.joined_start[p], self.joined_start[p + 1]):
            if self.joined[e] == q:
                found = True
        return found

    @ti.func
    def start(self, dt):
        # the lists are rebuilt only when some particle has moved a quarter of the margin since the
        # last build (a Verlet list: every pair that can touch within the step is still listed)
        s = self.system
        self._moved[None] = 0.0
        ti.loop_config(serialize=s.serial)
        for p in range(s.n):
            ti.atomic_max(self._moved[None], (s.x[p] - self.x_built[p]).norm_sqr())
        rebuild = ti.static((0.25 * self.margin) ** 2)
        # (the condition sits inside each loop: a loop under an `if` would not run in parallel)
        ti.loop_config(serialize=s.serial)
        for b in range(self.buckets):
            if self._moved[None] > rebuild:
                self.bucket_count[b] = 0
        ti.loop_config(serialize=s.serial)
        for p in range(s.n):
            if self._moved[None] > rebuild:
                c = ti.floor(s.x[p] / self.cell, ti.i32)
                self.cell_of[p] = c
                self.x_built[p] = s.x[p]
                ti.atomic_add(self.bucket_count[self._bucket(c)], 1)
        # counting sort of the particles into the buckets of their cells (serial fill: a fixed order)
        ti.loop_config(serialize=True)
        for _ in range(1):
            if self._moved[None] > rebuild:
                total = 0
                for b in range(self.buckets):
                    self.bucket_start[b] = total
                    total += self.bucket_count[b]
                    self.bucket_count[b] = 0
                self.bucket_start[self.buckets] = total
                for p in range(s.n):
                    b = self._bucket(self.cell_of[p])
                    self.sorted[self.bucket_start[b] + self.bucket_count[b]] = p
                    self.bucket_count[b] += 1
                self.builds[None] += 1
        self._gather(rebuild)

    @ti.func
    def _gather(self, rebuild: ti.template()):
        # each particle's candidates for the step: within thickness + margin at its start, joined by
        # no spring (a particle's list is capped at NEIGHBOURS; `overflow` counts what did not fit)
        s = self.system
        x = ti.static(s.x)
        reach2 = ti.static((self.thickness + self.margin) ** 2)
        ti.loop_config(serialize=s.serial)
        for p in range(s.n):
            if self._moved[None] > rebuild:
                xp, home = x[p], self.cell_of[p]
                count = 0
                for o in ti.static(range(27)):
                    c = home + ti.Vector([o // 9 - 1, o // 3 % 3 - 1, o % 3 - 1])
                    b = self._bucket(c)
                    for k in range(self.bucket_start[b], self.bucket_start[b + 1]):
                        q = self.sorted[k]
                        # (a bucket holds every cell hashed to it: only the particles of cell c count)
                        if q != p and (self.cell_of[q] == c).all():
                            if (x[q] - xp).norm_sqr() < reach2 and not self._joined(p, q):
                                if count < NEIGHBOURS:
                                    self.neighbours[p, count] = q
                                    count += 1
                                else:
                                    ti.atomic_add(self.overflow[None], 1)
                self.neighbour_count[p] = count

    @ti.func
    def _contacts(self, p, mode: ti.template(), x_start):
        """Over the contacts of ``p``: the averaged push (mode 0), friction (mode 1), or the deepest
        penetration (mode 2, in the first component)."""
        s = self.system
        x, w = ti.static(s.x, s.inv_mass)
        xp = x[p]
        total = ti.Vector.zero(s.dtype, 3)
        active = 0
        # (friction also acts on contacts just resolved, a little beyond the thickness)
        reach2 = ti.static(self.thickness ** 2 * (1.04 if mode == 1 else 1.0))
        for k in range(self.neighbour_count[p]):
            q = self.neighbours[p, k]
            d = x[q] - xp
            dist2 = d.norm_sqr()
            if 0 < dist2 < reach2:
                dist = ti.sqrt(dist2)
                normal = d / dist
                share = w[p] / (w[p] + w[q]) if w[p] + w[q] > 0 else 0.0
                if ti.static(mode == 0):
                    total -= share * (self.thickness - dist) * normal
                elif ti.static(mode == 1):
                    u = (xp - x_start[p]) - (x[q] - x_start[q])   # relative sliding this step
                    total -= share * self.friction * (u - u.dot(normal) * normal)
                else:
                    total[0] = ti.max(total[0], self.thickness - dist)
                active += 1
        if ti.static(mode != 2):
            if active > 0:
                total /= active
        return total

    # -- the contract -------------------------------------------------------------------

    @ti.func
    def relax(self, dt):
        s = self.system
        ti.loop_config(serialize=s.serial)
        for p in range(s.n):
            self.dx[p] = self.omega * self._contacts(p, 0, s.x)
        ti.loop_config(serialize=s.serial)
        for p in range(s.n):
            s.x[p] += self.dx[p]

    @ti.func
    def finish(self, dt, x_start: ti.template()):
        s = self.system
        if ti.static(self.friction > 0):
            ti.loop_config(serialize=s.serial)
            for p in range(s.n):
                self.dx[p] = self._contacts(p, 1, x_start)
            ti.loop_config(serialize=s.serial)
            for p in range(s.n):
                s.x[p] += self.dx[p]

    @ti.func
    def worst(self):
        """The deepest remaining penetration of the thickness [m]."""
        worst = 0.0
        for p in range(self.system.n):
            ti.atomic_max(worst, self._contacts(p, 2, self.system.x)[0])
        return worst
