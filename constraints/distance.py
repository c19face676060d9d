"""Distance constraints: the lecture's Verlet projection on springs or particle pairs.

For a pair ``(i, j)`` with rest length ``l0``, ``d = x_j - x_i``,
``r = d / |d|`` and violation ``C = |d| - l0`` (or ``max(|d| - (1 + s) l0, 0)``
for the max-stretch inequality), one projection moves

    x_i += w_i / (w_i + w_j) * C * r,    x_j -= w_j / (w_i + w_j) * C * r

with inverse masses ``w``: half the violation each for equal masses, none for
a pinned end, and the centre of mass stays where it is.

Gauss–Seidel applies each correction at once. The pairs are coloured on the
host (greedily, so that no two pairs of a colour share a particle); each
colour is one parallel loop, the colours run in order. That is Gauss–Seidel
in colour order, race-free on every backend and the same bit for bit, run to
run. Jacobi computes every pair's correction from the same positions, then
each particle moves by ``omega`` times the average of its active corrections
(Macklin et al., "Unified particle physics for real-time applications",
SIGGRAPH 2014, sec. 4.2), gathered over a CSR adjacency (no atomics).

Tearing: with ``tear_at: e`` a pair stretched past ``(1 + e) l0`` breaks for
good, measured in ``start``, on the state the step begins from (what the last
step's passes left, what the viewer shows): never on an integrator's trial
state nor between two passes, so the break is the same whatever the
iterations and the path. A rigid pair stretches only where the pairs cannot
all hold (a chain pulled between two pins), where the passes have not
converged, or within its ``max_stretch`` slack. A broken pair is no longer
projected and ``worst()`` skips it; no impulse goes with the break (nothing
moves), so momentum is kept. On springs the pair's flag is the system's
``spring_alive`` of its spring: a tearing pair breaks its spring too (its force
stops, the drawn mesh splits along it), and a spring that tears by its own
``tear_at`` is no longer held by the constraint.
"""

import typing
from typing import Annotated, Literal, Union

import numpy as np
import taichi as ti
from pydantic import BaseModel, ConfigDict, Field, Strict, field_validator, model_validator

from sandbox import Constraint, register_constraint, runtime
from sandbox.build import FAMILY_NAMES
from sandbox.kernels import norm3, norm_sqr3, zeros

__all__ = ["Distance", "DistanceParams", "PairSelection", "colour_pairs", "TEAR_AT_DOC"]

Family = Literal["all", "structural", "shear", "bending", "explicit"]

#: what the ``tear_at`` key of distance-like constraints (``distance``, ``xpbd``) means
TEAR_AT_DOC = ("a pair stretched past (1 + tear_at) l0 at the start of a step breaks for good (no longer "
               "projected); on springs its spring breaks too, and a spring that tears on its own is no "
               "longer held")


class PairSelection(BaseModel):
    """Which pairs a distance-like constraint acts on: springs by family and body, or listed pairs."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    springs: Union[Family, list[Family]] = Field(
        "all", description="which springs are constrained: all, or cloth families structural, shear, "
                           "bending, or explicit (the springs of particle bodies); one or a list")
    body: Union[str, Annotated[int, Strict(), Field(ge=0)], None] = Field(
        None, description="only the springs of this body (name or index); default: every body")
    pairs: list[tuple[Annotated[int, Strict(), Field(ge=0)], Annotated[int, Strict(), Field(ge=0)]]] | None = Field(
        None, description="explicit particle pairs (global indices) instead of springs; "
                          "rest length: their initial distance")

    @field_validator("springs", mode="before")
    @classmethod
    def _family_or_families(cls, value):
        # one message for either form (a plain union would report what each member expected)
        names = typing.get_args(Family)
        if not isinstance(value, list) and value not in names:
            raise ValueError(f"expected a spring family ({', '.join(names)}) or a list of them")
        for name in value if isinstance(value, list) else []:
            if name not in names:
                raise ValueError(f"expected spring families ({', '.join(names)}); {name!r} is not one")
        return value


class DistanceParams(PairSelection):
    """Scene keys of ``{type: distance}``."""

    max_stretch: Annotated[float, Strict(), Field(ge=0)] | None = Field(
        None, description="inequality |xi - xj| <= (1 + max_stretch) l0 instead of |xi - xj| = l0")
    tear_at: Annotated[float, Strict(), Field(gt=0)] | None = Field(None, description=TEAR_AT_DOC)

    @model_validator(mode="after")
    def _tears_past_the_slack(self):
        if self.tear_at is not None and self.max_stretch is not None and self.tear_at <= self.max_stretch:
            raise ValueError(f"tear_at ({self.tear_at:g}) must exceed max_stretch ({self.max_stretch:g}): "
                             "a pair would break inside its slack, before the constraint ever held it")
        return self


def _pair_problems(pairs, n: int) -> list[tuple[tuple, str]]:
    """``(key path, message)`` for listed pairs out of range of ``n`` particles or with equal ends."""
    issues = []
    for k, pair in enumerate(pairs):
        for end, index in enumerate(pair):
            if index >= n:
                issues.append((("pairs", k, end), f"particle index {index} out of range (the scene has {n})"))
        if pair[0] == pair[1]:
            issues.append((("pairs", k), "a distance pair needs two distinct particles"))
    return issues


def colour_pairs(pairs: np.ndarray, n: int) -> np.ndarray:
    """Greedy colouring: pairs of one colour share no particle. Returns a colour per pair."""
    used = [0] * n  # bit c set: particle already touched by colour c
    colours = np.empty(len(pairs), dtype=np.int64)
    for k, (i, j) in enumerate(pairs.tolist()):
        taken = used[i] | used[j]
        c = (~taken & (taken + 1)).bit_length() - 1  # lowest free colour
        colours[k] = c
        used[i] |= 1 << c
        used[j] |= 1 << c
    return colours


@register_constraint("distance")
@ti.data_oriented
class Distance(Constraint):
    """Distance projection on springs or pairs: |xi - xj| = l0, or <= (1 + max_stretch) l0."""

    params_model = DistanceParams
    uses_x_start = False
    methods = ("gauss_seidel", "jacobi")

    def __init__(self, springs="all", body=None, pairs=None, max_stretch=None, tear_at=None):
        params = DistanceParams(springs=springs, body=body, pairs=pairs, max_stretch=max_stretch,
                                tear_at=tear_at)
        self.families = [params.springs] if isinstance(params.springs, str) else list(params.springs)
        self.body, self.pairs, self.max_stretch = params.body, params.pairs, params.max_stretch
        self.tear_at = params.tear_at

    @classmethod
    def check_scene(cls, params: DistanceParams, bodies: list) -> list[tuple[tuple, str]]:
        counts = [b.count if hasattr(b, "count") else len(b.particles) for b in bodies]
        issues = _pair_problems(params.pairs or [], sum(counts))
        body = params.body
        names = [b.name for b in bodies if b.name]
        if isinstance(body, int) and body >= len(bodies):
            issues.append((("body",), f"body index {body} out of range (the scene has {len(bodies)})"))
        elif isinstance(body, str) and body not in names:
            issues.append((("body",), f"no body named '{body}' (named bodies: {', '.join(names) or 'none'})"))
        return issues

    # -- set-up ---------------------------------------------------------------

    def _select(self, arrays) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The constrained pairs (global indices), their rest lengths, spring families and global spring
        indices (both -1 for a listed pair)."""
        n = len(arrays.positions)
        if self.pairs is not None:
            problems = _pair_problems(self.pairs, n)   # (a scene's were reported on load, with their lines)
            if problems:
                raise ValueError("; ".join(f"pairs[{where[1]}]: {message}" for where, message in problems))
            pairs = np.array(self.pairs, dtype=np.int64).reshape(-1, 2)
            rest = np.linalg.norm(arrays.positions[pairs[:, 1]] - arrays.positions[pairs[:, 0]], axis=1)
            return pairs, rest, np.full(len(pairs), -1), np.full(len(pairs), -1)
        keep = np.ones(len(arrays.springs), dtype=bool)
        if "all" not in self.families:
            keep &= np.isin(arrays.family, [FAMILY_NAMES.index(f) for f in self.families])
        if self.body is not None:
            layouts = [b for b in arrays.bodies if self.body in (b.index, b.name)]
            if not layouts:
                names = ", ".join(b.name for b in arrays.bodies)
                raise ValueError(f"no body '{self.body}' (bodies: {names})")
            in_body = np.zeros_like(keep)
            in_body[layouts[0].first_spring:layouts[0].first_spring + layouts[0].n_springs] = True
            keep &= in_body
        return (arrays.springs[keep].astype(np.int64), arrays.rest_lengths[keep], arrays.family[keep],
                np.flatnonzero(keep))

    def bind(self, system, method: str = "gauss_seidel", omega: float = 1.0) -> None:
        super().bind(system, method, omega)
        pairs, rest, family, spring = self._select(system.arrays)
        colours = colour_pairs(pairs, system.n)
        order = np.argsort(colours, kind="stable")
        pairs, rest = pairs[order], rest[order]
        self.pair_family = family[order]  # per constrained pair, in colour order (for subclasses)
        self.pair_spring = spring[order]  # its global spring index, -1 for a listed pair (host copy)
        self.count = len(pairs)
        self.bounds = np.searchsorted(colours[order], np.arange(colours.max() + 2 if self.count else 1)).tolist()
        m = max(self.count, 1)
        self.ends = ti.Vector.field(2, ti.i32, m)
        self.rest_length = ti.field(system.dtype, m)
        self.spring = ti.field(ti.i32, m)
        # listed pairs that tear keep their own flags (1: intact); springs use the system's spring_alive
        self.pair_alive = ti.field(ti.i32, m if self.tears and self.pairs is not None else 1)
        if self.tears and self.pairs is None and self.count:
            system.enable_tearing()   # a spring it breaks leaves the force path and the drawn mesh
        if self.count:
            runtime.upload(self.ends, pairs)
            runtime.upload(self.rest_length, rest)
            runtime.upload(self.spring, self.pair_spring)
        runtime.write(self.reset)
        if self.method == "jacobi":
            self._bind_jacobi(system, pairs)

    @property
    def tears(self) -> bool:
        """True if this constraint breaks pairs past ``tear_at``."""
        return self.tear_at is not None

    @property
    def follows_springs(self) -> bool:
        """True if the pairs are springs that can break (read when the step compiles, after every ``bind``:
        another constraint may have turned the system's tearing on)."""
        return self.pairs is None and self.count > 0 and self.system.tearing

    @property
    def breaks(self) -> bool:
        """True if some pair can be broken (the passes then check each pair's flag)."""
        return self.follows_springs or (self.tears and self.count > 0)

    def reset(self) -> None:
        """Mends the listed pairs that tore (torn springs are mended by the system's reset)."""
        if self.tears and self.pairs is not None:
            self.pair_alive.fill(1)

    def broken_pairs(self) -> np.ndarray:
        """The constrained pairs that broke, as ``(K, 2)`` particle indices in ascending order (read back)."""
        if not self.breaks:
            return np.zeros((0, 2), dtype=np.int64)
        if self.follows_springs:
            alive = self.system.spring_alive.to_numpy()[self.pair_spring] > 0
        else:
            alive = self.pair_alive.to_numpy()[:self.count] > 0
        pairs = self.ends.to_numpy()[:self.count][~alive].astype(np.int64)
        return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]

    def _bind_jacobi(self, system, pairs):
        m = max(self.count, 1)
        self.delta = ti.Vector.field(3, system.dtype, m)
        self.active = ti.field(ti.i32, m)
        owner = np.concatenate([pairs[:, 0], pairs[:, 1]])
        which = np.concatenate([np.arange(self.count)] * 2)
        sign = np.concatenate([np.ones(self.count), -np.ones(self.count)])
        order = np.lexsort((which, owner))
        start = np.zeros(system.n + 1, dtype=np.int64)
        np.add.at(start, owner + 1, 1)
        self.adj_start = ti.field(ti.i32, system.n + 1)
        self.adj_pair = ti.field(ti.i32, max(2 * self.count, 1))
        self.adj_sign = ti.field(system.dtype, max(2 * self.count, 1))

        starts = np.cumsum(start).astype(np.int32)
        entries = np.stack([which[order], sign[order]], axis=1).astype(np.int32).reshape(-1, 2)
        runtime.write(lambda: self._load_jacobi(starts, entries))

    @ti.kernel
    def _load_jacobi(self, starts: ti.types.ndarray(), entries: ti.types.ndarray()):
        for p in range(starts.shape[0]):
            self.adj_start[p] = starts[p]
        for e in range(entries.shape[0]):
            self.adj_pair[e] = entries[e, 0]
            self.adj_sign[e] = entries[e, 1]

    # -- kernels ----------------------------------------------------------------

    @ti.func
    def _intact(self, k):
        """True while pair ``k`` holds, False once it (or its spring) broke."""
        intact = True
        if ti.static(self.follows_springs):
            intact = self.system.spring_alive[self.spring[k]] > 0
        elif ti.static(self.breaks):
            intact = self.pair_alive[k] > 0
        return intact

    @ti.func
    def _tear(self):
        """Pairs stretched past (1 + tear_at) l0 break for good; a pair (and its spring) has one writer."""
        if ti.static(self.tears):
            x = ti.static(self.system.x)
            reach = ti.static(1.0 + self.tear_at)  # (a constructor parameter: fixed when the step compiles)
            ti.loop_config(serialize=self.system.serial)
            for k in range(self.count):
                i, j = self.ends[k][0], self.ends[k][1]
                limit = reach * self.rest_length[k]
                if self._intact(k) and norm_sqr3(x[j] - x[i]) > limit * limit:
                    if ti.static(self.follows_springs):
                        self.system.spring_alive[self.spring[k]] = 0.0   # the spring breaks with it
                    else:
                        self.pair_alive[k] = 0

    @ti.func
    def _violation(self, k, length, limit, inequality):
        """C = |d| - l0, or max(|d| - limit l0, 0) for the inequality."""
        c = length - self.rest_length[k]
        if inequality:
            c = ti.max(length - limit * self.rest_length[k], 0.0)
        return c

    @ti.func
    def _project_pair(self, x, k, limit: ti.template(), inequality: ti.template()):
        # x_i += w_i / (w_i + w_j) C r ;  x_j -= w_j / (w_i + w_j) C r
        # (the geometry first: a slack pair of the inequality, most of a cloth's in a pass, reads no
        # masses nor flags; `and` does not short-circuit in a kernel, so the tests are nested)
        i, j = self.ends[k][0], self.ends[k][1]
        d = x[j] - x[i]
        length2 = norm_sqr3(d)
        far = length2 > 1e-24
        if ti.static(inequality):  # a slack pair costs no square root and moves nothing
            reach = limit * self.rest_length[k]
            far = far and length2 > reach * reach
        if far:
            w = ti.static(self.system.inv_mass)
            w_sum = w[i] + w[j]
            active = w_sum > 0
            if ti.static(self.breaks):
                active = active and self._intact(k)
            if active:
                inv_length = ti.rsqrt(length2)
                step = self._violation(k, length2 * inv_length, limit, inequality) * inv_length / w_sum * d
                if w[i] > 0:
                    x[i] += w[i] * step
                if w[j] > 0:
                    x[j] -= w[j] * step

    @ti.func
    def _gauss_seidel(self, x, limit: ti.template(), inequality: ti.template()):
        for colour in ti.static(range(len(self.bounds) - 1)):
            ti.loop_config(serialize=self.system.serial)
            for k in range(ti.static(self.bounds[colour]), ti.static(self.bounds[colour + 1])):
                self._project_pair(x, k, limit, inequality)

    @ti.func
    def _jacobi(self, x, limit, inequality):
        w = ti.static(self.system.inv_mass)
        ti.loop_config(serialize=self.system.serial)
        for k in range(self.count):
            i, j = self.ends[k][0], self.ends[k][1]
            w_sum = w[i] + w[j]
            d = x[j] - x[i]
            length = norm3(d)
            self.delta[k] = zeros(self.system.dtype, 3)
            self.active[k] = 0
            if w_sum > 0 and length > 1e-12 and self._intact(k):
                c = self._violation(k, length, limit, inequality)
                if c != 0:
                    self.delta[k] = c / (w_sum * length) * d
                    self.active[k] = 1
        ti.loop_config(serialize=self.system.serial)
        for p in range(self.system.n):
            if w[p] > 0:
                total = zeros(self.system.dtype, 3)
                active = 0
                for e in range(self.adj_start[p], self.adj_start[p + 1]):
                    k = self.adj_pair[e]
                    if self.active[k]:
                        total += self.adj_sign[e] * self.delta[k]
                        active += 1
                if active > 0:  # omega times the average of the corrections on p
                    x[p] += self.omega * w[p] / active * total

    # -- the contract (fused) -------------------------------------------------------

    fused = True

    @ti.func
    def start(self, dt):
        """Pairs past ``tear_at`` break, on the state the step starts from."""
        self._tear()

    @ti.func
    def relax(self, dt):
        if ti.static(self.count > 0):
            limit, inequality = ti.static(self._limit())
            if ti.static(self.method == "jacobi"):
                self._jacobi(self.system.x, limit, inequality)
            else:
                self._gauss_seidel(self.system.x, limit, inequality)

    @ti.func
    def worst(self):
        """The largest violation |d| - l0 (or excess over the stretch limit) [m]."""
        worst = 0.0
        if ti.static(self.count > 0):
            x = ti.static(self.system.x)
            limit, inequality = ti.static(self._limit())
            for k in range(self.count):
                i, j = self.ends[k][0], self.ends[k][1]
                if self._intact(k):   # a broken pair violates nothing
                    ti.atomic_max(worst, ti.abs(self._violation(k, norm3(x[j] - x[i]), limit, inequality)))
        return worst

    def _limit(self) -> tuple[float, int]:
        return (1.0 + self.max_stretch, 1) if self.max_stretch is not None else (1.0, 0)
