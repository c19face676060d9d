"""XPBD: compliant distance constraints whose stiffness depends on neither iterations nor dt.

Extended position-based dynamics (Macklin, Müller, Chentanez, "XPBD:
position-based simulation of compliant constrained dynamics", MIG 2016). A
pair ``(i, j)`` with rest length ``l0`` and compliance ``alpha`` [m/N] (the
inverse of a spring stiffness; 0 is rigid) keeps a Lagrange multiplier
``lambda`` [N s^2], reset to 0 at the start of every step. With
``d = x_j - x_i``, ``r = d / |d|``, ``C = |d| - l0`` and
``alpha~ = alpha / dt^2``, one iteration over the pair is

    dlambda = -(C + alpha~ lambda) / (w_i + w_j + alpha~),   lambda += dlambda
    x_i -= w_i dlambda r,    x_j += w_j dlambda r

(eq. 18 of the paper with the pair's gradient ``dC/dx_j = r = -dC/dx_i``). At
convergence ``C = -alpha~ lambda``: the pair carries the force
``f = -lambda / dt^2`` and stretches by ``alpha f``, what a spring of
stiffness ``1 / alpha`` would, whatever dt and the iteration count are (once
they converge). With ``alpha = 0`` a pass is the plain projection of
:mod:`constraints.distance`.

Gauss–Seidel over the same greedy colouring as the distance projection
(pairs of one colour share no particle, so each colour is one race-free
parallel loop). There is no Jacobi form: the multiplier's update assumes its
correction is applied in full, which averaging per particle breaks.

The springs' own forces still act on constrained springs (stiffness
``ks + 1 / alpha`` in all, dampers as before): give a family a small ``ks``
to let the compliance alone set its stiffness.

``tear_at`` breaks a pair as in :mod:`constraints.distance` (measured in
``start``, on the state; on springs the spring breaks too). A compliant pair
stretches by ``alpha f``, so it tears under a force ``f = tear_at l0 / alpha``,
what a spring of stiffness ``1 / alpha`` with the same ``tear_at`` would.
"""

import math
from typing import Annotated, Literal, Union

import numpy as np
import taichi as ti
from pydantic import Field, Strict, field_validator, model_validator

from sandbox import register_constraint, runtime
from sandbox.build import FAMILY_NAMES
from sandbox.kernels import norm3

from .distance import TEAR_AT_DOC, Distance, PairSelection

__all__ = ["XPBD", "XPBDParams"]

Compliance = Annotated[float, Strict(), Field(ge=0)]


class XPBDParams(PairSelection):
    """Scene keys of ``{type: xpbd}``.

    A pair of compliance ``alpha`` settles where a spring of stiffness ``1 / alpha`` would,
    at any dt, once the iterations converge: quickly where ``alpha / dt^2`` is large against
    the particles' inverse masses (soft), slowly near the rigid end, which behaves as the
    ``distance`` projection (more iterations or substeps make it stiffer). The springs' own
    forces still act (``ks`` adds to ``1 / alpha``; give the family a small ``ks``), and so do
    their dampers. See ``scenes/xpbd_cloth.yaml`` and ``benchmarks/small_steps.py``.
    """

    compliance: Union[Compliance, dict[Literal["structural", "shear", "bending", "explicit"], Compliance]] = Field(
        description="compliance [m/N], the inverse stiffness (0: rigid): one number for every constrained "
                    "pair, or a mapping from spring family (structural, shear, bending, explicit) to its "
                    "compliance, which constrains those families only")
    tear_at: Annotated[float, Strict(), Field(gt=0)] | None = Field(None, description=TEAR_AT_DOC)

    @field_validator("compliance", mode="before")
    @classmethod
    def _number_or_families(cls, value):
        # one message for either form (a plain union would report what each member expected)
        def fits(number):
            return isinstance(number, (int, float)) and not isinstance(number, bool) and 0 <= number < math.inf

        if isinstance(value, dict):
            for family, number in value.items():
                if family not in FAMILY_NAMES:
                    raise ValueError(f"unknown spring family '{family}' in the compliance mapping; "
                                     f"expected {', '.join(FAMILY_NAMES)}")
                if not fits(number):
                    raise ValueError(f"the compliance of '{family}' must be a finite number >= 0 [m/N], "
                                     f"found {number!r}")
        elif not fits(value):
            raise ValueError("expected a compliance, a finite number >= 0 [m/N], or a mapping from spring "
                             "family to compliance")
        return value

    @model_validator(mode="after")
    def _families_once(self):
        if isinstance(self.compliance, dict):
            if not self.compliance:
                raise ValueError("a compliance mapping needs at least one spring family")
            if "springs" in self.model_fields_set or self.pairs is not None:
                raise ValueError("with a compliance per family the families are the mapping's keys: "
                                 "leave out 'springs' and 'pairs' (or give one compliance number)")
        return self


@register_constraint("xpbd")
@ti.data_oriented
class XPBD(Distance):
    """XPBD compliant distance constraints: stretch = compliance x force, independent of iterations and dt."""

    params_model = XPBDParams
    uses_x_start = False
    methods = ("gauss_seidel",)

    def __init__(self, compliance, springs=None, body=None, pairs=None, tear_at=None):
        params = XPBDParams(compliance=compliance, body=body, pairs=pairs, tear_at=tear_at,
                            **({} if springs is None else {"springs": springs}))
        if isinstance(params.compliance, dict):
            self.families, self.per_family = list(params.compliance), dict(params.compliance)
        else:
            self.families = [params.springs] if isinstance(params.springs, str) else list(params.springs)
            self.per_family = None
        self.alpha = params.compliance
        self.body, self.pairs, self.max_stretch = params.body, params.pairs, None
        self.tear_at = params.tear_at

    def bind(self, system, method: str = "gauss_seidel", omega: float = 1.0) -> None:
        super().bind(system, method, omega)  # selection, colouring, ends and rest lengths
        m = max(self.count, 1)
        self.compliance = ti.field(system.dtype, m)
        self.lam = ti.field(system.dtype, m)  # the Lagrange multipliers of the current step [N s^2]
        self.inv_dt2 = ti.field(system.dtype, ())  # 1 / dt^2 of the current step, for worst()
        if self.count:
            if self.per_family is None:
                alpha = np.full(self.count, self.alpha)
            else:
                by_index = np.array([self.per_family.get(name, 0.0) for name in FAMILY_NAMES])
                alpha = by_index[self.pair_family]
            values = system.to_float(alpha)
            runtime.write(lambda: self._load_compliance(values))

    def compliance_energy(self) -> float:
        """The energy the compliant pairs store now, sum of C^2 / (2 alpha) over alpha > 0 [J] (read back)."""
        if not self.count:
            return 0.0
        x, ends = self.system.x.to_numpy().astype(np.float64), self.ends.to_numpy()[:self.count]
        c = np.linalg.norm(x[ends[:, 1]] - x[ends[:, 0]], axis=1) - self.rest_length.to_numpy()[:self.count]
        alpha = self.compliance.to_numpy()[:self.count].astype(np.float64)
        soft = alpha > 0
        return float(np.sum(c[soft] ** 2 / (2 * alpha[soft])))

    @ti.kernel
    def _load_compliance(self, values: ti.types.ndarray()):
        for k in range(values.shape[0]):
            self.compliance[k] = values[k]

    # -- kernels ----------------------------------------------------------------

    @ti.func
    def _solve_pair(self, x, k, inv_dt2):
        # dlambda = -(C + a~ lambda) / (w_i + w_j + a~);  x_i -= w_i dlambda r,  x_j += w_j dlambda r
        w = ti.static(self.system.inv_mass)
        i, j = self.ends[k][0], self.ends[k][1]
        w_sum = w[i] + w[j]
        d = x[j] - x[i]
        length2 = d.norm_sqr()
        if w_sum > 0 and length2 > 1e-24 and self._intact(k):
            inv_length = ti.rsqrt(length2)
            alpha = self.compliance[k] * inv_dt2
            dlambda = -(length2 * inv_length - self.rest_length[k] + alpha * self.lam[k]) / (w_sum + alpha)
            self.lam[k] += dlambda
            step = dlambda * inv_length * d
            if w[i] > 0:
                x[i] -= w[i] * step
            if w[j] > 0:
                x[j] += w[j] * step

    # -- the contract (fused) -------------------------------------------------------

    @ti.func
    def start(self, dt):
        """Pairs past ``tear_at`` break (as in ``distance``); the multipliers start every step at 0."""
        self._tear()
        if ti.static(self.count > 0):
            self.inv_dt2[None] = 1.0 / (dt * dt)
            ti.loop_config(serialize=self.system.serial)
            for k in range(self.count):
                self.lam[k] = 0.0

    @ti.func
    def relax(self, dt):
        """One Gauss–Seidel pass in colour order (``dt``: the integrator's position step)."""
        if ti.static(self.count > 0):
            inv_dt2 = 1.0 / (dt * dt)
            self.inv_dt2[None] = inv_dt2
            for colour in ti.static(range(len(self.bounds) - 1)):
                ti.loop_config(serialize=self.system.serial)
                for k in range(ti.static(self.bounds[colour]), ti.static(self.bounds[colour + 1])):
                    self._solve_pair(self.system.x, k, inv_dt2)

    @ti.func
    def worst(self):
        """The largest residual |C + alpha~ lambda| of the compliant equations [m] (|C| where alpha = 0)."""
        worst = 0.0
        if ti.static(self.count > 0):
            x = ti.static(self.system.x)
            for k in range(self.count):
                i, j = self.ends[k][0], self.ends[k][1]
                c = norm3(x[j] - x[i]) - self.rest_length[k]
                if self._intact(k):
                    ti.atomic_max(worst, ti.abs(c + self.compliance[k] * self.inv_dt2[None] * self.lam[k]))
        return worst
