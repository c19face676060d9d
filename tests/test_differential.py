"""The force's Jacobian-vector products (the room the compiled step leaves for implicit integrators).

Checked against central finite differences of the accelerations, on the grid path and the general
path, with dampers, drag, strain and hooke springs, gusty wind and pinned particles; the definite
variant against its defining properties; and a plan that uses it (a second-order Taylor method)
on both the compiled and the Python-level path.
"""

import math

import numpy as np
import pytest
import taichi as ti

import sandbox
from sandbox.build import build_arrays
from sandbox.integrator import Differential, Evaluate, Integrator, Update
from sandbox.system import ParticleSystem
from sandbox.testing import oscillator_error
from sandbox.wind import Wind

from test_compiled import small_cloth


def loose_body(seed=1):
    """Five particles joined by hooke and strain springs, some compressed, one pinned."""
    rng = np.random.default_rng(seed)
    x = rng.normal(scale=0.4, size=(5, 3))
    ends = [(0, 1), (1, 2), (2, 3), (3, 4), (0, 2), (1, 3), (2, 4)]
    springs = [{"i": i, "j": j, "ks": 30.0 + 5 * k, "kd": 0.2 + 0.05 * k, "model": ("hooke", "strain")[k % 2],
                "rest_length": float(np.linalg.norm(x[i] - x[j])) * (0.8 if k % 3 else 1.3)}
               for k, (i, j) in enumerate(ends)]
    particles = [{"position": p.tolist(), "mass": 0.1 + 0.05 * k, "pinned": k == 4} for k, p in enumerate(x)]
    return {"dt": 1e-3, "drag": 0.07, "bodies": [{"type": "particles", "particles": particles, "springs": springs}]}


@pytest.fixture(scope="module")
def systems():
    sandbox.init("cpu", "f64")
    out = {}
    for name, scene in (("grid", small_cloth()), ("general", small_cloth()), ("particles", loose_body())):
        scene = sandbox.load_scene(scene)
        system = ParticleSystem(build_arrays(scene), scene.gravity, scene.drag, grid=name == "grid")
        if name != "particles":
            system.drag = 0.05
            wind = Wind(sandbox.scene.WindSpec(direction=[1.0, 0.2, -0.5], speed=3.0, coupling=1.5, gust=0.6,
                                               gust_frequency=0.7))
            system.force_terms.append(wind)
        rng = np.random.default_rng(7)
        x = system.arrays.positions + rng.normal(scale=0.02, size=(system.n, 3))
        v = rng.normal(scale=0.5, size=(system.n, 3))
        fields = {k: ti.Vector.field(3, ti.f64, system.n) for k in ("x", "v", "dx", "dv", "a", "df")}
        out[name] = system, x, v, fields
    return out


def differential(system, fields, x, v, dx, dv, definite=False, t=0.3):
    for key, value in (("x", x), ("v", v), ("dx", dx), ("dv", dv)):
        fields[key].from_numpy(value)
    system.eval_force_differential(fields["x"], fields["v"], fields["dx"], fields["dv"], fields["df"], t, definite)
    return fields["df"].to_numpy()


def force(system, fields, x, v, t=0.3):
    fields["x"].from_numpy(x)
    fields["v"].from_numpy(v)
    system.eval_acceleration(fields["x"], fields["v"], fields["a"], t)
    return fields["a"].to_numpy() * system.arrays.masses[:, None]  # pinned: zero either way


@pytest.mark.parametrize("path", ["grid", "general", "particles"])
def test_the_differential_is_the_jacobian_of_the_force(systems, path):
    system, x, v, fields = systems[path]
    rng = np.random.default_rng(11)
    dx, dv = rng.normal(size=x.shape), rng.normal(size=v.shape)
    df = differential(system, fields, x, v, dx, dv)
    eps = 1e-6
    fd = (force(system, fields, x + eps * dx, v + eps * dv)
          - force(system, fields, x - eps * dx, v - eps * dv)) / (2 * eps)
    scale = np.abs(fd).max()
    assert scale > 1.0   # the springs, dampers and wind respond
    np.testing.assert_allclose(df, fd, rtol=0, atol=1e-7 * scale)
    assert np.all(df[system.arrays.pinned] == 0.0)
    # linear in (dx, dv)
    np.testing.assert_allclose(differential(system, fields, x, v, 2 * dx, -3 * dv),
                               2 * differential(system, fields, x, v, dx, 0 * dv)
                               - 3 * differential(system, fields, x, v, 0 * dx, dv), atol=1e-9 * scale)


@pytest.mark.parametrize("path", ["grid", "particles"])
def test_the_definite_differential_is_symmetric_negative_semidefinite_and_exact_when_stretched(systems, path):
    system, x, v, fields = systems[path]
    free = ~system.arrays.pinned
    rng = np.random.default_rng(5)
    zero = np.zeros_like(x)
    if path == "grid":
        system.force_terms[0].enabled = False   # the gust's position term is not symmetric
    try:
        products = []
        for _ in range(3):
            a, b = rng.normal(size=x.shape) * free[:, None], rng.normal(size=x.shape) * free[:, None]
            ka = differential(system, fields, x, v, a, zero, definite=True)
            kb = differential(system, fields, x, v, b, zero, definite=True)
            assert np.sum(b * ka) == pytest.approx(np.sum(a * kb), rel=1e-10)
            products.append(np.sum(a * ka))
        assert max(products) < 0.0
        # stretched everywhere and at rest, the definite product is the exact one
        stretched = system.arrays.positions * 1.5   # every spring longer than its rest length
        still = np.zeros_like(x)
        d = rng.normal(size=x.shape)
        np.testing.assert_allclose(differential(system, fields, stretched, still, d, d, definite=True),
                                   differential(system, fields, stretched, still, d, d), rtol=1e-12, atol=1e-12)
    finally:
        if path == "grid":
            system.force_terms[0].enabled = True


@ti.data_oriented
class Taylor2(Integrator):
    """Second-order Taylor method: the acceleration's rate from the force's Jacobian (a test plan)."""

    order, evaluations = 2, 1

    def bind(self, system):
        n, fp = system.n, system.dtype
        self.a, self.df = ti.Vector.field(3, fp, n), ti.Vector.field(3, fp, n)
        super().bind(system)

    def plan(self):
        s = self.system
        # da/dt = (df/dx v + df/dv a) / m for forces that do not depend on t
        return [Evaluate(s.x, s.v, self.a), Differential(s.x, s.v, s.v, self.a, self.df, definite=False),
                Update(self._advance)]

    @ti.func
    def _advance(self, p, dt):
        s = self.system
        s.x[p] += dt * s.v[p] + 0.5 * dt * dt * self.a[p]
        s.v[p] += dt * self.a[p] + 0.5 * dt * dt * s.inv_mass[p] * self.df[p]


@pytest.mark.parametrize("fused", [True, False])
def test_a_plan_with_a_differential_stage_runs_on_both_paths(fused, monkeypatch):
    monkeypatch.setattr(sandbox.Simulation, "default_fused", fused)
    errors = [oscillator_error(Taylor2, dt, kd=0.3) for dt in (0.02, 0.01)]
    assert math.log2(errors[0] / errors[1]) == pytest.approx(2.0, abs=0.1)
