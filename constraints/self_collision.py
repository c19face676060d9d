"""Self-collision: particles keep a thickness from the cloth's triangles and from one another.

Two kinds of contact, both between things that share no spring:

- **particle-triangle** (vertex-face), ``p`` closer than ``h`` to the point ``y = sum b_k x_k`` of
  a cloth triangle ``(a, b, c)`` nearest to it (barycentric ``b_k``, Ericson's *Real-Time
  Collision Detection*, sec. 5.1.5; ``n = (x_p - y) / |x_p - y|``, ``C = h - |x_p - y|``,
  ``s = C / (w_p + sum b_k^2 w_k)``)::

      x_p += w_p s n,    x_k -= b_k w_k s n

  (the PBD projection of ``|x_p - y| >= h``: it keeps the momentum, as the gradients sum to zero).
  A triangle is skipped for ``p`` when ``p`` is on its cloth within two grid steps of a corner
  (where the cloth's springs reach).
- **particle-particle**, ``p, q`` closer than the thickness ``h`` (``d = x_q - x_p``, ``n = d / |d|``)::

      x_p -= w_p / (w_p + w_q) (h - |d|) n

  for the pairs the triangles do not cover: two particles of one cloth within two grid steps
  that no spring joins (a fixed list), and pairs with a particle on no cloth (a ``particles``
  body). Any other particle near a cloth particle ``q`` is near a triangle of ``q`` it does not
  skip, which keeps it ``h`` from ``q``.

Each particle keeps lists of its candidates within ``thickness + margin``: its fixed partners
that near, the triangles found through a hashed grid of triangle boxes (a counting sort; a
triangle sits in every cell its box overlaps, and is reported once, from the lowest cell where
box and query overlap: Teschner et al. 2003), the particles on no cloth through a hashed grid
of particles (cells twice the reach, or for triangles the largest triangle box if larger: a
query overlaps 2 x 2 x 2 cells), and, as the corner of triangles, the contacts it takes part in
(in a fixed order). The lists are built in ``prepare``, at the positions the step's passes
start from, and rebuilt whenever the particles have moved ``7/16`` of the margin since the last
build, measured about the middle of the span of their moves (a Verlet list: a common
translation changes no distance, and with the passes' own corrections of at most
``margin / 16`` a step, a pair not listed is still more than ``thickness`` apart), so a cloth at
rest, or one carried along as a whole, costs little.

A relaxation pass moves each particle by the average of the corrections of the contacts it
takes part in (Jacobi, Macklin et al. 2014, sec. 4.2). In parallel, each contact is computed
once into a record and each particle gathers its own (race-free, through its lists as point
and as corner); serially (the CPU's frame kernel), each contact adds its corrections straight
onto its point and corners, with no records. Either way a run is the same bit for bit, run to
run; serial and parallel runs agree to round-off (the sums run in other orders, and fast math
may contract products differently). The passes visit only the particles with candidates and,
of the triangles, only the contacts marked within ``margin / 4`` of touching (marked again when
the particles have moved ``margin / 16`` since); each such contact pushes along the line to the
point of the triangle nearest when the step's passes began (its barycentric weights found once
a step, not once a pass: PBD's contact fixed for the step). Friction, once
after the passes, is Coulomb's: each contact's relative sliding over the step is removed
(sticking), shared as the normal push is, but a particle's friction correction is at most
``friction`` times the normal correction the passes gave it in the step (sliding; so friction
decelerates a particle sliding on a layer at ``friction * g``).

Not covered: edge-edge contact (two edges of coarse triangles can cross), and a contact can be
missed when the passes of one step move a particle more than about ``margin / 16`` (the
step's own integration is counted in). A list holds at most
``NEIGHBOURS`` particles, ``TRIANGLES`` triangles and ``CORNERS`` corner contacts, and a
triangle stretched over more than 4 cells along an axis is cut there (``overflow`` counts what
did not fit).
"""

from typing import Annotated

import numpy as np
import taichi as ti
from pydantic import BaseModel, ConfigDict, Field, Strict

from sandbox import Constraint, register_constraint, runtime
from sandbox.kernels import zeros

__all__ = ["SelfCollision", "SelfCollisionParams"]

_HASH = (73856093, 19349663, 83492791)
_KEY_MASK = (1 << 27) - 1   # the bits of a cell's key (see `_key`)
#: at most this many contact candidates of each kind a particle (a cloth layer near it brings a
#: few triangles at margin = thickness / 4; the heap's particles have 10 at most)
NEIGHBOURS = 32
TRIANGLES = 32
#: at most this many contacts a particle takes part in as a triangle's corner
CORNERS = 64
#: as fractions of the margin (see `_decide`): the passes' own corrections in a step are taken
#: to be at most SLACK; the lists are rebuilt when the particles have moved REBUILD since the
#: build; the passes look only at the contacts within NEAR of touching, marked again when the
#: particles have moved REMARK since the marking
SLACK = 1 / 16
REBUILD = 1 / 2 - SLACK
NEAR = 1 / 4
REMARK = NEAR / 2 - SLACK


class SelfCollisionParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    thickness: Annotated[float, Strict(), Field(gt=0)] = Field(
        description="the least distance between two particles that share no spring, and between a "
                    "particle and a cloth triangle it shares no spring with [m]")
    friction: Annotated[float, Strict(), Field(ge=0)] = Field(
        0.3, description="Coulomb friction coefficient of the contacts: the sliding removed in a step is at "
                         "most this times the normal push")
    margin: Annotated[float, Strict(), Field(gt=0)] | None = Field(
        None, description="added to the thickness for the contact lists [m]: they are rebuilt when the "
                          "particles have moved 7/16 of it relative to each other; default: half the thickness")


@ti.func
def closest_on_triangle(p, a, b, c, dtype: ti.template()):
    """Barycentric weights of the point of triangle ``(a, b, c)`` nearest to ``p`` (Ericson 5.1.5:
    the Voronoi regions of the corners, then of the edges, then the face)."""
    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c
    d1, d2 = ab.dot(ap), ac.dot(ap)
    d3, d4 = ab.dot(bp), ac.dot(bp)
    d5, d6 = ab.dot(cp), ac.dot(cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    weights = ti.Vector([1.0, 0.0, 0.0], dtype)
    if d1 <= 0 and d2 <= 0:
        pass                                            # corner a
    elif d3 >= 0 and d4 <= d3:
        weights = ti.Vector([0.0, 1.0, 0.0], dtype)   # corner b
    elif d6 >= 0 and d5 <= d6:
        weights = ti.Vector([0.0, 0.0, 1.0], dtype)   # corner c
    elif vc <= 0 and d1 >= 0 and d3 <= 0:
        v = d1 / (d1 - d3)                              # edge ab
        weights = ti.Vector([1.0 - v, v, 0.0], dtype)
    elif vb <= 0 and d2 >= 0 and d6 <= 0:
        w = d2 / (d2 - d6)                              # edge ac
        weights = ti.Vector([1.0 - w, 0.0, w], dtype)
    elif va <= 0 and d4 - d3 >= 0 and d5 - d6 >= 0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))         # edge bc
        weights = ti.Vector([0.0, 1.0 - w, w], dtype)
    elif va + vb + vc > 0:
        v, w = vb / (va + vb + vc), vc / (va + vb + vc)  # the face
        weights = ti.Vector([1.0 - v - w, v, w], dtype)
    return weights


@register_constraint("self_collision")
@ti.data_oriented
class SelfCollision(Constraint):
    """Self-collision: particles keep a thickness from each other and from cloth triangles, with Coulomb friction."""

    params_model = SelfCollisionParams
    methods = ("jacobi",)
    fused = True

    def __init__(self, thickness: float, friction: float = 0.3, margin: float | None = None):
        params = SelfCollisionParams(thickness=thickness, friction=friction, margin=margin)
        self.thickness, self.friction = params.thickness, params.friction
        self.margin = 0.5 * params.thickness if params.margin is None else params.margin

    def bind(self, system, method: str = "jacobi", omega: float = 1.0) -> None:
        # contacts are not over-relaxed: an overshoot would throw the particle off the layer,
        # and a particle off its layer a step has no friction and creeps down a slope
        super().bind(system, method, min(omega, 1.0))
        n, dtype = system.n, system.dtype
        # cells twice the reach: the reach around a particle overlaps 2 x 2 x 2 of them (fewer
        # cells to look in than 3 x 3 x 3 of the reach, which costs more while the cloth is sparse)
        self.cell = 2 * (self.thickness + self.margin)
        self.buckets = 1 << max(int(np.ceil(np.log2(2 * n))), 4)   # a power of two >= 2 n
        self.cell_of = ti.Vector.field(3, ti.i32, n)    # each particle's cell at the last build
        self.bucket_count = ti.field(ti.i32, self.buckets)
        self.bucket_start = ti.field(ti.i32, self.buckets + 1)
        self.sorted = ti.field(ti.i32, n)                # particles by bucket
        self.sorted_key = ti.field(ti.i32, n)            # and the key of each one's cell (`_key`)
        #: a pass's summed corrections of each particle, and how many contacts they came from
        self.dx = ti.Vector.field(3, dtype, n)
        self.hits = ti.field(ti.i32, n)
        #: each particle's normal push in the step so far [m] (friction's bound)
        self.pushed = ti.field(dtype, n)
        self.neighbours = ti.field(ti.i32, (n, NEIGHBOURS))
        self.neighbour_count = ti.field(ti.i32, n)
        #: the particles with a candidate contact (index order), and how many there are
        self.active = ti.field(ti.i32, n)
        self.active_count = ti.field(ti.i32, ())
        #: candidates that did not fit in a particle's lists, summed over the run
        self.overflow = ti.field(ti.i32, ())
        #: the positions at the last build of the lists and at the last marking of the near
        #: contacts, the builds and markings so far
        self.x_built = ti.Vector.field(3, dtype, n)
        self.x_marked = ti.Vector.field(3, dtype, n)
        self._bases = (self.x_built, self.x_marked)
        self.builds = ti.field(ti.i32, ())
        self.marks = ti.field(ti.i32, ())
        #: (in parallel) the span of the moves since the build ([0:3] least, [3:6] largest) and
        #: since the marking ([6:12]); the largest moves about the span's middle [m^2]; and this
        #: step's decisions (rebuild the lists, mark the near contacts again)
        self._span = ti.field(dtype, 12)
        self._moved = ti.field(dtype, 2)
        self._rebuild = ti.field(ti.i32, ())
        self._remark = ti.field(ti.i32, ())
        self._stale = ti.field(ti.i32, ())   # 1: build at the next step whatever the moves
        runtime.write(lambda: self._stale.fill(1))
        self._bind_joined(system)
        self._bind_triangles(system)
        self._bind_near(system)

    def reset(self) -> None:
        """The next step builds the lists afresh."""
        self._stale.fill(1)

    def _bind_joined(self, system) -> None:
        # the particles each one shares a spring with (CSR): those pairs are never in contact
        ends = system.arrays.springs.astype(np.int64).reshape(-1, 2)
        self.joined_start, self.joined = self._csr(system.n, np.concatenate([ends[:, 0], ends[:, 1]]),
                                                   np.concatenate([ends[:, 1], ends[:, 0]]))

    def _csr(self, n: int, owner: np.ndarray, other: np.ndarray):
        """Fields ``(start, values)``: the ``other`` of each owner, ascending, from ``start[p]``."""
        order = np.lexsort((other, owner))
        starts = np.zeros(n + 1, np.int64)
        np.add.at(starts, owner + 1, 1)
        start, values = ti.field(ti.i32, n + 1), ti.field(ti.i32, max(len(other), 1))
        starts, entries = np.cumsum(starts).astype(np.int32), other[order].astype(np.int32)
        runtime.write(lambda: self._load_csr(start, values, starts, entries if len(entries) else np.zeros(1, np.int32)))
        return start, values

    def _bind_near(self, system) -> None:
        # each cloth particle's partners within two grid steps that no spring joins (CSR): the
        # particle-particle contacts that the triangle contacts do not cover (see `_skips`)
        n, place, ends = system.n, self._place, system.arrays.springs.astype(np.int64)
        owner, other = [], []
        for b in system.arrays.bodies:
            if b.grid is None:
                continue
            nx, ny = b.grid
            rows, cols = np.divmod(np.arange(b.n), nx)
            for dr, dc in ((dr, dc) for dr in range(-2, 3) for dc in range(-2, 3) if dr or dc):
                ok = (rows + dr >= 0) & (rows + dr < ny) & (cols + dc >= 0) & (cols + dc < nx)
                owner.append(b.first_particle + np.flatnonzero(ok))
                other.append(b.first_particle + (rows + dr)[ok] * nx + (cols + dc)[ok])
        owner = np.concatenate(owner) if owner else np.zeros(0, np.int64)
        other = np.concatenate(other) if other else np.zeros(0, np.int64)
        springs = ends.min(axis=1) * n + ends.max(axis=1) if len(ends) else np.zeros(0, np.int64)
        keep = ~np.isin(np.minimum(owner, other) * n + np.maximum(owner, other), springs)
        self.near_start, self.near = self._csr(n, owner[keep], other[keep])
        #: whether some particle is on no cloth (a particles body): only pairs with one go through the grid
        self.loose = ti.field(ti.i32, n)
        self.has_loose = bool((place[:, 1] < 0).any())
        loose = (place[:, 1] < 0).astype(np.int32)
        runtime.upload(self.loose, loose)

    @ti.kernel
    def _load_csr(self, start: ti.template(), values: ti.template(), starts: ti.types.ndarray(),
                  entries: ti.types.ndarray()):
        for p in range(starts.shape[0]):
            start[p] = starts[p]
        for e in range(entries.shape[0]):
            values[e] = entries[e]

    def _bind_triangles(self, system) -> None:
        # the cloth's triangles, their hashed grid (a triangle in each cell its box overlaps; room
        # for twice as many cells as at the start, the rest count as overflow), each
        # particle's candidate triangles and its contacts as a corner
        n = system.n
        parts = [b.triangles for b in system.arrays.bodies if b.triangles is not None]
        corners = np.concatenate(parts).astype(np.int32) if parts else np.zeros((0, 3), np.int32)
        self.n_triangles = len(corners)
        t = max(self.n_triangles, 1)
        self.corners = ti.Vector.field(3, ti.i32, t)
        # where each particle and triangle sits: (body, row, column) on its cloth grid (a
        # triangle's lowest row and column), for the skip rule (see `_skips`)
        place = np.full((n, 3), -1, np.int32)   # (body, -1, -1) on a particles body
        for b in system.arrays.bodies:
            local = np.arange(b.n)
            nx = b.grid[0] if b.grid else b.n
            place[b.particles] = np.stack([np.full(b.n, b.index), local // nx, local % nx], axis=1)
            if b.grid is None:
                place[b.particles, 1:] = -1
        self._place = place
        tri_place = np.stack([place[corners[:, 0], 0], place[corners, 1].min(axis=1), place[corners, 2].min(axis=1)],
                             axis=1) if len(corners) else np.zeros((0, 3), np.int32)
        self.place = ti.Vector.field(3, ti.i32, n)
        self.tri_place = ti.Vector.field(3, ti.i32, t)
        # each triangle's edge springs (global indices, -1: none): a torn triangle is no contact
        ends = system.arrays.springs.astype(np.int64).reshape(-1, 2)
        order = np.argsort(ends.min(axis=1) * n + ends.max(axis=1), kind="stable")
        keys = (ends.min(axis=1) * n + ends.max(axis=1))[order]
        edges = corners[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2).astype(np.int64)
        wanted = edges.min(axis=1) * n + edges.max(axis=1)
        at = np.minimum(np.searchsorted(keys, wanted), max(len(keys) - 1, 0))
        found = (at < len(keys)) & (keys[at] == wanted) if len(keys) else np.zeros(len(wanted), bool)
        tri_edges = np.where(found, order[at] if len(keys) else -1, -1).reshape(-1, 3).astype(np.int32)
        self.tri_edges = ti.Vector.field(3, ti.i32, t)
        self.box_low = ti.Vector.field(3, ti.i32, t)
        self.box_high = ti.Vector.field(3, ti.i32, t)
        self.box_min = ti.Vector.field(3, system.dtype, t)   # the bounding boxes themselves [m]
        self.box_max = ti.Vector.field(3, system.dtype, t)
        # room for twice the cells the boxes overlap at the start, and at least 8 a triangle
        x0 = system.arrays.positions[corners] if len(corners) else np.zeros((1, 3, 3))
        # cells for triangles: twice the reach, or the largest box of a triangle at the start if
        # larger (a thin thickness on a coarse cloth), so a box overlaps at most 2 x 2 x 2 of them
        extent = float((x0.max(axis=1) - x0.min(axis=1)).max()) if len(corners) else 0.0
        self.tri_cell = max(self.cell, extent)
        cells = np.floor(x0.max(axis=1) / self.tri_cell) - np.floor(x0.min(axis=1) / self.tri_cell) + 1
        self.entry_capacity = int(max(2 * cells.prod(axis=1).sum(), 8 * t))
        self.entry_buckets = 1 << max(int(np.ceil(np.log2(self.entry_capacity / 2))), 4)   # a bucket an entry
        self.entry_count = ti.field(ti.i32, self.entry_buckets)
        self.entry_start = ti.field(ti.i32, self.entry_buckets + 1)
        #: an entry: its triangle, and in one word the key of its cell (`_key`) times 8 plus bit a
        #: set where the cell is the lowest of the box along axis a (what reports a triangle once,
        #: see `_gather`: one load and one comparison an entry walked)
        self.entry_word = ti.field(ti.i32, self.entry_capacity)
        self.entry_triangle = ti.field(ti.i32, self.entry_capacity)
        self.triangles = ti.field(ti.i32, (n, TRIANGLES if self.n_triangles else 1))
        self.triangle_count = ti.field(ti.i32, n)
        #: p's contacts as a corner: (point * TRIANGLES + slot in its list) * 4 + corner
        self.as_corner = ti.field(ti.i32, (n, CORNERS if self.n_triangles else 1))
        self.corner_count = ti.field(ti.i32, n)
        #: each particle-triangle contact's push or friction, and its barycentric weights (zero: not touching)
        self.face_value = ti.Vector.field(3, system.dtype, self.triangles.shape)
        self.face_weights = ti.Vector.field(3, system.dtype, self.triangles.shape)
        #: within `margin / 4` of touching at the last marking, and (serially) those contacts in a
        #: list of codes `point * TRIANGLES + slot`, in index order
        self.face_near = ti.field(ti.i32, self.triangles.shape)
        #: the barycentric weights of each near contact's nearest point when the step's passes began
        self.bary = ti.Vector.field(3, system.dtype, self.triangles.shape)
        self.close = ti.field(ti.i32, n * self.triangles.shape[1])
        self.close_count = ti.field(ti.i32, ())
        if self.n_triangles:
            runtime.write(lambda: self._load_triangles(corners, place, tri_place.astype(np.int32), tri_edges))

    @ti.kernel
    def _load_triangles(self, corners: ti.types.ndarray(), place: ti.types.ndarray(), tri_place: ti.types.ndarray(),
                        tri_edges: ti.types.ndarray()):
        for t in range(corners.shape[0]):
            self.corners[t] = ti.Vector([corners[t, 0], corners[t, 1], corners[t, 2]])
            self.tri_place[t] = ti.Vector([tri_place[t, 0], tri_place[t, 1], tri_place[t, 2]])
            self.tri_edges[t] = ti.Vector([tri_edges[t, 0], tri_edges[t, 1], tri_edges[t, 2]])
        for p in range(place.shape[0]):
            self.place[p] = ti.Vector([place[p, 0], place[p, 1], place[p, 2]])

    # -- the grids ----------------------------------------------------------------------

    @ti.func
    def _bucket(self, c):
        return self._hash(c) & (self.buckets - 1)

    @ti.func
    def _entry_bucket(self, c):
        return self._hash(c) & (self.entry_buckets - 1)

    @ti.func
    def _key(self, c):
        # a cell's three coordinates in one integer of 27 bits, 9 each (an entry's word adds 3):
        # cells 512 apart share a key, but two cells of one box never do (a box spans at most 4),
        # and a far cell's triangle or particle only fails the exact distance test (no 64-bit
        # integers: on Vulkan, lavapipe, a 64-bit field's writes corrupted the fields beside it)
        k = c & 511
        return (k[0] << 18) | (k[1] << 9) | k[2]

    @ti.func
    def _hash(self, c):
        return (c[0] * _HASH[0]) ^ (c[1] * _HASH[1]) ^ (c[2] * _HASH[2])

    @ti.func
    def _joined(self, p, q):
        """True when a spring joins ``p`` and ``q``."""
        # (a sum rather than `found = True` in the loop: taichi-dev/taichi#8432 reports loop-carried
        # assignments going wrong on Vulkan where `+=` does not; counts here go up by `+=` alike)
        hits = 0
        for e in range(self.joined_start[p], self.joined_start[p + 1]):
            hits += ti.cast(self.joined[e] == q, ti.i32)
        return hits > 0

    @ti.func
    def _skips(self, at, t):
        """True when triangle ``t`` is not a contact of the particle at ``at`` (its ``place``): the
        particle is on its cloth within two grid steps of a corner (as far as a cloth's springs
        reach: a corner, and every particle joined to one, is among them; a cloth folded tighter
        than that is held by its bending springs), or the triangle has torn."""
        of = self.tri_place[t]
        near = ti.abs(2 * (at[1:] - of[1:]) - 1) <= 5   # (rows and columns from 2 below to 3 above)
        return (at[0] == of[0] and near.all()) or self._torn(t)

    @ti.func
    def _torn(self, t):
        """True when an edge spring of triangle ``t`` has broken (the drawn mesh drops it too)."""
        torn = False
        if ti.static(self.system.tearing):
            edges = self.tri_edges[t]
            broken = 0
            for e in ti.static(range(3)):
                broken += ti.cast(edges[e] >= 0 and self.system.spring_alive[ti.max(edges[e], 0)] == 0, ti.i32)
            torn = broken > 0
        return torn

    @ti.func
    def start(self, dt):
        s = self.system
        ti.loop_config(serialize=s.serial)
        for p in range(s.n):
            self.pushed[p] = 0.0

    @ti.func
    def _decide(self):
        # how far the particles have moved since the build and since the marking, about the
        # middle of the span of those moves (a common translation changes no distance), at the
        # positions the passes start from (this step's integration counted in). A point and a
        # triangle moved D each have come 2 D nearer, and the passes may bring them 2 SLACK
        # nearer still: the lists (within the margin) hold while 2 (REBUILD + SLACK) <= 1, the
        # near contacts (within NEAR) while 2 (REMARK + SLACK) <= NEAR.
        s = self.system
        if ti.static(s.serial):
            ti.loop_config(serialize=True)
            for _ in range(1):
                low = ti.Vector([1e30] * 6, s.dtype)   # both spans in one vector: since the build, the marking
                high = -low
                for p in range(s.n):
                    d = self._moves(p)
                    low, high = ti.min(low, d), ti.max(high, d)
                middle, moved = 0.5 * (low + high), zeros(s.dtype, 2)
                for p in range(s.n):
                    d = self._moves(p) - middle
                    moved = ti.max(moved, ti.Vector([d[0] ** 2 + d[1] ** 2 + d[2] ** 2, d[3] ** 2 + d[4] ** 2 + d[5] ** 2]))
                self._moved[0], self._moved[1] = moved[0], moved[1]
        else:
            ti.loop_config(serialize=True)
            for _ in range(1):
                for since, a in ti.static(ti.ndrange(2, 3)):
                    self._span[6 * since + a], self._span[6 * since + 3 + a] = 1e30, -1e30
                self._moved[0], self._moved[1] = 0.0, 0.0
            for p in range(s.n):
                for since in ti.static(range(2)):
                    d = s.x[p] - self._bases[since][p]
                    for a in ti.static(range(3)):
                        ti.atomic_min(self._span[6 * since + a], d[a])
                        ti.atomic_max(self._span[6 * since + 3 + a], d[a])
            for p in range(s.n):
                for since in ti.static(range(2)):
                    d = s.x[p] - self._bases[since][p]
                    middle = ti.Vector([self._span[6 * since + a] + self._span[6 * since + 3 + a]
                                        for a in ti.static(range(3))]) * 0.5
                    ti.atomic_max(self._moved[since], (d - middle).norm_sqr())
        ti.loop_config(serialize=True)
        for _ in range(1):
            rebuild = self._stale[None] > 0 or self._moved[0] > ti.static((REBUILD * self.margin) ** 2)
            self._rebuild[None] = ti.cast(rebuild, ti.i32)
            self._remark[None] = ti.cast(rebuild or self._moved[1] > ti.static((REMARK * self.margin) ** 2), ti.i32)
            self._stale[None] = 0

    @ti.func
    def _moves(self, p):
        # p's move since the build and since the marking, in one vector
        d, e = self.system.x[p] - self.x_built[p], self.system.x[p] - self.x_marked[p]
        return ti.Vector([d[0], d[1], d[2], e[0], e[1], e[2]])

    @ti.func
    def prepare(self, dt):
        """Rebuilds the lists when the particles have moved too far for them, and marks the
        contacts near touching, at the positions the passes start from (see `_decide`)."""
        s = self.system
        self._decide()
        # (each loop's range is zero when there is nothing to build: a loop under an `if` would
        # not run in parallel)
        if ti.static(self.has_loose):
            ti.loop_config(serialize=s.serial)
            for b in range(self.buckets * self._rebuild[None]):
                self.bucket_count[b] = 0
        if ti.static(self.n_triangles > 0):
            ti.loop_config(serialize=s.serial)
            for b in range(self.entry_buckets * self._rebuild[None]):
                self.entry_count[b] = 0
        ti.loop_config(serialize=s.serial)
        for p in range(s.n * self._rebuild[None]):
            self.x_built[p] = s.x[p]
            if ti.static(self.has_loose):
                self.cell_of[p] = ti.floor(s.x[p] / self.cell, ti.i32)
        if ti.static(self.n_triangles > 0):
            ti.loop_config(serialize=s.serial)
            for t in range(self.n_triangles * self._rebuild[None]):
                k = self.corners[t]
                a, b, c = s.x[k[0]], s.x[k[1]], s.x[k[2]]
                self.box_min[t], self.box_max[t] = ti.min(a, b, c), ti.max(a, b, c)
                # (a box over more than 4 cells along an axis, a triangle stretched to three
                # times the largest at the start, torn loose, is cut there: `overflow` counts it)
                low = ti.floor(self.box_min[t] / self.tri_cell, ti.i32)
                high = ti.floor(self.box_max[t] / self.tri_cell, ti.i32)
                if (high - low > 3).any():
                    ti.atomic_add(self.overflow[None], 1)
                    high = ti.min(high, low + 3)
                self.box_low[t], self.box_high[t] = low, high
        # counting sorts of the particles and the triangles into their buckets (serial fill: a fixed order)
        ti.loop_config(serialize=True)
        for _ in range(self._rebuild[None]):
            if ti.static(self.has_loose):
                for p in range(s.n):
                    self.bucket_count[self._bucket(self.cell_of[p])] += 1
                self._prefix(self.bucket_count, self.bucket_start, self.buckets)
                for p in range(s.n):
                    b = self._bucket(self.cell_of[p])
                    self.sorted[self.bucket_start[b] + self.bucket_count[b]] = p
                    self.sorted_key[self.bucket_start[b] + self.bucket_count[b]] = self._key(self.cell_of[p])
                    self.bucket_count[b] += 1
            if ti.static(self.n_triangles > 0):
                # (counted here, not with atomics in a parallel loop: on Vulkan those lost counts)
                for t in range(self.n_triangles):
                    low, high = self.box_low[t], self.box_high[t]
                    for i in range(low[0], high[0] + 1):   # (the box's cells: no divisions)
                        for j in range(low[1], high[1] + 1):
                            for k in range(low[2], high[2] + 1):
                                self.entry_count[self._entry_bucket(ti.Vector([i, j, k]))] += 1
                self._prefix(self.entry_count, self.entry_start, self.entry_buckets)
                for t in range(self.n_triangles):
                    low, high = self.box_low[t], self.box_high[t]
                    for i in range(low[0], high[0] + 1):
                        for j in range(low[1], high[1] + 1):
                            for k in range(low[2], high[2] + 1):
                                c = ti.Vector([i, j, k])
                                b = self._entry_bucket(c)
                                e = self.entry_start[b] + self.entry_count[b]
                                self.entry_count[b] += 1
                                if e < self.entry_capacity:
                                    lowest = ti.cast(c == low, ti.i32)
                                    self.entry_word[e] = ((self._key(c) << 3) | lowest[0] | (lowest[1] << 1)
                                                          | (lowest[2] << 2))
                                    self.entry_triangle[e] = t
            self.builds[None] += 1
        self._gather()
        if ti.static(self.n_triangles > 0):
            self._gather_corners()
        # the particles with a candidate contact, in index order: the passes look at these alone
        ti.loop_config(serialize=True)
        for _ in range(self._rebuild[None]):
            count = 0
            for p in range(s.n):
                if self.neighbour_count[p] + self.triangle_count[p] + self.corner_count[p] > 0:
                    self.active[count] = p
                    count += 1
            self.active_count[None] = count
        self._mark()

    @ti.func
    def _mark(self):
        # the contacts near touching, for the passes: marked again after a build, or when the
        # particles have moved REMARK times the margin since the last marking
        s = self.system
        ti.loop_config(serialize=s.serial)
        for p in range(s.n * self._remark[None]):
            self.x_marked[p] = s.x[p]
        if ti.static(self.n_triangles > 0):
            ti.loop_config(serialize=s.serial)
            for i in range(self.active_count[None] * self._remark[None]):
                p = self.active[i]
                for slot in range(self.triangle_count[p]):
                    depth = self._face_of(p, self.triangles[p, slot], s.x)[3]
                    self.face_near[p, slot] = ti.cast(depth > -NEAR * self.margin, ti.i32)
                    self.face_weights[p, slot] = zeros(s.dtype, 3)
        ti.loop_config(serialize=True)
        for _ in range(self._remark[None]):
            if ti.static(s.serial and self.n_triangles > 0):   # the serial passes' list of them
                count = 0
                for i in range(self.active_count[None]):
                    p = self.active[i]
                    for slot in range(self.triangle_count[p]):
                        if self.face_near[p, slot]:
                            self.close[count] = p * TRIANGLES + slot
                            count += 1
                self.close_count[None] = count
            self.marks[None] += 1
        if ti.static(self.n_triangles > 0):
            self._fix_weights()

    @ti.func
    def _fix_weights(self):
        # each near contact's nearest point on its triangle as the passes begin: the passes and
        # friction of the step push along the line to it (PBD's contact fixed for the step, so
        # the closest-point search runs once a step, not once a pass)
        s = self.system
        if ti.static(s.serial):
            ti.loop_config(serialize=True)
            for i in range(self.close_count[None]):
                p, slot = self.close[i] // TRIANGLES, self.close[i] % TRIANGLES
                self._fix_weight(p, slot)
        else:
            for i in range(self.active_count[None]):
                p = self.active[i]
                for slot in range(self.triangle_count[p]):
                    if self.face_near[p, slot]:
                        self._fix_weight(p, slot)

    @ti.func
    def _fix_weight(self, p, slot):
        self.bary[p, slot] = self._nearest(p, self.triangles[p, slot], self.system.x)

    @ti.func
    def _prefix(self, count: ti.template(), start: ti.template(), buckets: ti.template()):
        total = 0
        for b in range(buckets):
            start[b] = total
            total += count[b]
            count[b] = 0
        start[buckets] = total

    @ti.func
    def _gather(self):
        # each particle's candidates for the step, joined by no spring: the particles within
        # thickness + margin at the build, and the triangles as near (a list is capped; `overflow`
        # counts what did not fit)
        s = self.system
        x = ti.static(s.x)
        reach = ti.static(self.thickness + self.margin)
        ti.loop_config(serialize=s.serial)
        for p in range(s.n * self._rebuild[None]):
            xp = x[p]
            query_low = ti.floor((xp - reach) / self.cell, ti.i32)
            tri_low = ti.floor((xp - reach) / self.tri_cell, ti.i32)
            count, found, at = 0, 0, self.place[p]
            for i in range(self.near_start[p], self.near_start[p + 1]):   # partners on p's cloth
                q = self.near[i]
                if (x[q] - xp).norm_sqr() < reach * reach:
                    self._list_neighbour(p, q, count)
                    count += 1
            for o in ti.static(range(8)):
                if ti.static(self.has_loose):   # pairs with a particle on no cloth
                    c = query_low + ti.Vector([o // 4, o // 2 % 2, o % 2])
                    key = self._key(c)
                    b = self._bucket(c)
                    for k in range(self.bucket_start[b], self.bucket_start[b + 1]):
                        q = self.sorted[k]
                        # (a bucket holds every cell hashed to it: only the particles of cell c count)
                        if q != p and self.sorted_key[k] == key and self.loose[p] + self.loose[q] > 0:
                            if (x[q] - xp).norm_sqr() < reach * reach:
                                if not self._joined(p, q):
                                    self._list_neighbour(p, q, count)
                                    count += 1
                if ti.static(self.n_triangles > 0):
                    c = tri_low + ti.Vector([o // 4, o // 2 % 2, o % 2])
                    key = self._key(c)
                    b = self._entry_bucket(c)
                    # once per triangle: from the lowest cell shared by its box and the query
                    # (c = max(box low, query low): along an axis where c is above the query's
                    # lowest cell, c must be the box's lowest)
                    upper = ti.static((o // 4) + 2 * (o // 2 % 2) + 4 * (o % 2))
                    word, mask = (key << 3) | upper, ti.static((_KEY_MASK << 3) | upper)
                    for e in range(self.entry_start[b], ti.min(self.entry_start[b + 1], self.entry_capacity)):
                        if self.entry_word[e] & mask == word:   # (its cell, and lowest where c is above)
                            t = self.entry_triangle[e]
                            # (nested ifs: `and` does not short-circuit in a kernel)
                            if not self._skips(at, t):
                                # only a box within reach can hold a point within reach
                                outside = ti.max(self.box_min[t] - xp, xp - self.box_max[t], 0.0)
                                if outside.norm_sqr() < reach * reach:
                                    # (a point within the reach: depth above -margin)
                                    if self._face_of(p, t, x)[3] > -self.margin:
                                        if found < TRIANGLES:
                                            self.triangles[p, found] = t
                                        found += 1
            self.neighbour_count[p] = ti.min(count, NEIGHBOURS)
            self.triangle_count[p] = ti.min(found, TRIANGLES)
            if count > NEIGHBOURS or found > TRIANGLES:   # (one atomic a particle, after its loops)
                ti.atomic_add(self.overflow[None], ti.max(count - NEIGHBOURS, 0) + ti.max(found - TRIANGLES, 0))
        if ti.static(self.n_triangles > 0):
            ti.loop_config(serialize=True)
            for _ in range(self._rebuild[None]):   # entries beyond the capacity (a triangle larger than a cell)
                spill = self.entry_start[self.entry_buckets] - self.entry_capacity
                if spill > 0:
                    self.overflow[None] += spill

    @ti.func
    def _list_neighbour(self, p, q, count):
        # q in slot `count` of p's list, if there is room (`_gather` counts what did not fit)
        if count < NEIGHBOURS:
            self.neighbours[p, count] = q

    @ti.func
    def _gather_corners(self):
        # each corner's contacts: a serial pass over the lists, so each corner's are in the order
        # of their codes (and no atomics: on Vulkan appending with them lost entries)
        s = self.system
        ti.loop_config(serialize=True)
        for _ in range(self._rebuild[None]):
            for p in range(s.n):
                self.corner_count[p] = 0
            for p in range(s.n):
                for slot in range(self.triangle_count[p]):
                    k = self.corners[self.triangles[p, slot]]
                    for corner in ti.static(range(3)):
                        at = self.corner_count[k[corner]]
                        if at < CORNERS:
                            self.as_corner[k[corner], at] = (p * TRIANGLES + slot) * 4 + corner
                            self.corner_count[k[corner]] += 1
                        else:
                            self.overflow[None] += 1

    # -- the contacts -------------------------------------------------------------------

    @ti.func
    def _face(self, point, slot, x: ti.template()):
        """The contact of ``point`` with its candidate triangle ``slot`` in this step's passes:
        at the barycentric weights of its nearest point when the passes began (``bary``, see
        `_fix_weights`), as the passes and friction see it (see `_contact`)."""
        return self._contact(point, self.corners[self.triangles[point, slot]], self.bary[point, slot], x)

    @ti.func
    def _face_of(self, point, t, x: ti.template()):
        """The contact of ``point`` with triangle ``t`` at its nearest point now (see `_contact`)."""
        return self._contact(point, self.corners[t], self._nearest(point, t, x), x)

    @ti.func
    def _nearest(self, point, t, x: ti.template()):
        """The barycentric weights of the point of triangle ``t`` nearest to ``point``."""
        k = self.corners[t]
        return closest_on_triangle(x[point], x[k[0]], x[k[1]], x[k[2]], self.system.dtype)

    @ti.func
    def _contact(self, point, k, b, x: ti.template()):
        """The contact of ``point`` with the point ``sum b_k x_k`` of the triangle of corners ``k``:
        the corners, the weights ``b``, the normal, the depth ``h - |x_p - y|`` and
        ``1 / (w_p + sum b^2 w)``."""
        w = ti.static(self.system.inv_mass)
        xp = x[point]
        d = xp - (b[0] * x[k[0]] + b[1] * x[k[1]] + b[2] * x[k[2]])
        dist = d.norm()
        normal = d / dist if dist > 0 else zeros(self.system.dtype, 3)
        weight = w[point] + b[0] ** 2 * w[k[0]] + b[1] ** 2 * w[k[1]] + b[2] ** 2 * w[k[2]]
        inverse = 1.0 / weight if weight > 0 and dist > 0 else 0.0
        return k, b, normal, self.thickness - dist, inverse

    @ti.func
    def _faces(self, mode: ti.template(), x_start: ti.template()):
        """Parallel passes: each particle-triangle contact near touching (see `_mark`) once, into
        ``face_value`` (see `_face_value`) and ``face_weights`` (the barycentric ``b``; zero for
        a contact not touching), for `_contacts` to gather."""
        s = self.system
        ti.loop_config(serialize=s.serial)
        for i in range(self.active_count[None]):
            p = self.active[i]
            for slot in range(self.triangle_count[p]):
                if self.face_near[p, slot]:
                    k, b, normal, depth, inverse = self._face(p, slot, s.x)
                    value = zeros(s.dtype, 3)
                    if self._touching(mode, depth, inverse):
                        value = self._face_value(mode, p, k, b, normal, depth, inverse, x_start)
                    else:
                        b = zeros(s.dtype, 3)
                    self.face_value[p, slot], self.face_weights[p, slot] = value, b

    @ti.func
    def _touching(self, mode: ti.template(), depth, inverse):
        # (friction also acts on contacts just resolved, a little beyond the thickness)
        slack = ti.static(self.thickness * (0.02 if mode == 1 else 0.0))
        return depth + slack > 0 and inverse > 0

    @ti.func
    def _face_value(self, mode: ti.template(), p, k, b, normal, depth, inverse, x_start: ti.template()):
        """``s n`` for the push (mode 0); ``(u - (u.n) n) / (w_p + sum b^2 w)`` for friction (mode
        1), with ``u`` the point's sliding over the step relative to the triangle's."""
        x = ti.static(self.system.x)
        value = inverse * depth * normal
        if ti.static(mode == 1):
            u = (x[p] - x_start[p]) - (b[0] * (x[k[0]] - x_start[k[0]]) + b[1] * (x[k[1]] - x_start[k[1]])
                                       + b[2] * (x[k[2]] - x_start[k[2]]))
            value = inverse * (u - u.dot(normal) * normal)
        return value

    @ti.func
    def _pairs(self, p, mode: ti.template(), x_start):
        """Over the particle-particle contacts of ``p``: the summed push (mode 0) or friction
        (mode 1) and, in the fourth component, how many; or the deepest penetration (mode 2, first
        component)."""
        s = self.system
        x, w = ti.static(s.x, s.inv_mass)
        xp = x[p]
        total = zeros(s.dtype, 4)
        reach2 = ti.static(self.thickness ** 2 * (1.04 if mode == 1 else 1.0))
        for i in range(self.neighbour_count[p]):
            q = self.neighbours[p, i]
            d = x[q] - xp
            dist2 = d.norm_sqr()
            if 0 < dist2 < reach2:
                dist = ti.sqrt(dist2)
                normal = d / dist
                share = w[p] / (w[p] + w[q]) if w[p] + w[q] > 0 else 0.0
                push = zeros(s.dtype, 3)
                if ti.static(mode == 0):
                    push = -share * (self.thickness - dist) * normal
                elif ti.static(mode == 1):
                    u = (xp - x_start[p]) - (x[q] - x_start[q])   # relative sliding this step
                    push = -share * (u - u.dot(normal) * normal)
                else:
                    total[0] += ti.max(self.thickness - dist - total[0], 0.0)   # the max, by += (`_joined`)
                total += ti.Vector([push[0], push[1], push[2], 1.0])
        return total

    @ti.func
    def _contacts(self, p, mode: ti.template(), x_start):
        """Parallel passes: over the contacts of ``p``, the summed push (mode 0) or friction (mode
        1) and, in the fourth component, how many (the triangle contacts read from `_faces`); or
        the deepest penetration (mode 2, first component)."""
        s = self.system
        w = ti.static(s.inv_mass)
        total = self._pairs(p, mode, x_start)
        if ti.static(self.n_triangles > 0):
            sign = ti.static(1.0 if mode == 0 else -1.0)   # the push moves the point out; friction against its sliding
            for slot in range(self.triangle_count[p]):     # p against a triangle
                if ti.static(mode == 2):
                    total[0] += ti.max(self._face_of(p, self.triangles[p, slot], s.x)[3] - total[0], 0.0)
                elif self.face_weights[p, slot].sum() > 0:
                    value = sign * w[p] * self.face_value[p, slot]
                    total += ti.Vector([value[0], value[1], value[2], 1.0])
            if ti.static(mode != 2):
                for i in range(self.corner_count[p]):     # p as the corner of a triangle, against a point
                    code = self.as_corner[p, i]
                    point, slot, corner = code // (4 * TRIANGLES), code // 4 % TRIANGLES, code % 4
                    share = self.face_weights[point, slot][corner] * w[p]
                    if share > 0:
                        value = -sign * share * self.face_value[point, slot]
                        total += ti.Vector([value[0], value[1], value[2], 1.0])
        return total

    @ti.func
    def _scatter(self, mode: ti.template(), x_start: ti.template()):
        """Serial passes (one thread): each contact once, its corrections added straight onto
        the point and the triangle's corners, into ``dx`` (sums) and ``hits`` (counts); the same
        sums as `_faces` and `_contacts` gather, with no per-contact records or corner lists."""
        s = self.system
        x, w = ti.static(s.x, s.inv_mass)
        sign = ti.static(1.0 if mode == 0 else -1.0)
        ti.loop_config(serialize=True)
        for i in range(self.active_count[None]):
            p = self.active[i]
            self.dx[p], self.hits[p] = zeros(s.dtype, 3), 0
            if self.neighbour_count[p] > 0:
                pairs = self._pairs(p, mode, x_start)
                self.dx[p] += ti.Vector([pairs[0], pairs[1], pairs[2]])
                self.hits[p] += ti.cast(pairs[3], ti.i32)
        if ti.static(self.n_triangles > 0):
            ti.loop_config(serialize=True)
            for i in range(self.close_count[None]):   # the contacts near touching, in index order
                p, slot = self.close[i] // TRIANGLES, self.close[i] % TRIANGLES
                k, b, normal, depth, inverse = self._face(p, slot, x)
                if self._touching(mode, depth, inverse):
                    value = sign * self._face_value(mode, p, k, b, normal, depth, inverse, x_start)
                    self.dx[p] += w[p] * value
                    self.hits[p] += 1
                    for c in ti.static(range(3)):
                        share = b[c] * w[k[c]]
                        if share > 0:
                            self.dx[k[c]] -= share * value
                            self.hits[k[c]] += 1

    # -- the contract -------------------------------------------------------------------

    @ti.func
    def relax(self, dt):
        s = self.system
        if ti.static(s.serial):
            self._scatter(0, s.x)
            ti.loop_config(serialize=True)
            for i in range(self.active_count[None]):
                p = self.active[i]
                if self.hits[p] > 0:   # omega times the average
                    push = self.omega / self.hits[p] * self.dx[p]
                    s.x[p] += push
                    self.pushed[p] += push.norm()
        else:
            if ti.static(self.n_triangles > 0):
                self._faces(0, s.x)
            ti.loop_config(serialize=s.serial)
            for i in range(self.active_count[None]):
                p = self.active[i]
                total = self._contacts(p, 0, s.x)
                self.dx[p] = self.omega / ti.max(total[3], 1.0) * ti.Vector([total[0], total[1], total[2]])
            ti.loop_config(serialize=s.serial)
            for i in range(self.active_count[None]):
                p = self.active[i]
                s.x[p] += self.dx[p]
                self.pushed[p] += self.dx[p].norm()

    @ti.func
    def finish(self, dt, x_start: ti.template()):
        # Coulomb: the sliding removed is at most `friction` times the normal push of the step
        s = self.system
        if ti.static(self.friction > 0):
            if ti.static(s.serial):
                self._scatter(1, x_start)
                ti.loop_config(serialize=True)
                for i in range(self.active_count[None]):
                    p = self.active[i]
                    if self.hits[p] > 0:
                        self.dx[p] = self._coulomb(p, self.dx[p] / self.hits[p])
                        s.x[p] += self.dx[p]
            else:
                if ti.static(self.n_triangles > 0):
                    self._faces(1, x_start)
                ti.loop_config(serialize=s.serial)
                for i in range(self.active_count[None]):
                    p = self.active[i]
                    total = self._contacts(p, 1, x_start)
                    self.dx[p] = self._coulomb(p, ti.Vector([total[0], total[1], total[2]]) / ti.max(total[3], 1.0))
                ti.loop_config(serialize=s.serial)
                for i in range(self.active_count[None]):
                    p = self.active[i]
                    s.x[p] += self.dx[p]

    @ti.func
    def _coulomb(self, p, stick):
        """The friction correction of ``p``: ``stick`` (all its sliding removed), shortened to at
        most ``friction`` times the normal push of the step."""
        bound, size = self.friction * self.pushed[p], stick.norm()
        return stick * (bound / size if size > bound else 1.0)

    @ti.func
    def worst(self):
        """The deepest remaining penetration of the thickness [m]."""
        worst = 0.0
        for p in range(self.system.n):
            ti.atomic_max(worst, self._contacts(p, 2, self.system.x)[0])   # (mode 2 needs no `_faces`)
        return worst
