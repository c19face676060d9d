"""Reusable physics checks for integrator authors (and the built-in test suite).

Every function builds a small scene with a known analytic solution, runs a
registered integrator on it and returns the measured number, so a plugin's
own tests read like ``assert measure_order("ralston") == pytest.approx(2, abs=0.2)``.
All checks run in f64 unless told otherwise.
"""

from __future__ import annotations

import contextlib
import math
import sys

import numpy as np

from .simulation import Simulation

__all__ = ["isolated_plugins", "oscillator_scene", "oscillator_error", "measure_order", "energy_extremes",
           "free_fall_error", "oscillator_exact", "OSCILLATOR_REST_LENGTH"]

@contextlib.contextmanager
def isolated_plugins():
    """Plugins registered (and plugin files loaded) inside the block are forgotten after it.

    For tests that register plugins: two tests may then use the same name without a clash.
    """
    from .plugins import FILE_MODULE_PREFIX
    from .registry import CONSTRAINTS, INTEGRATORS

    states = [(registry, registry.snapshot()) for registry in (INTEGRATORS, CONSTRAINTS)]
    modules = set(sys.modules)
    try:
        yield
    finally:
        for registry, state in states:
            registry.restore(state)
        for name in set(sys.modules) - modules:
            if name.startswith(FILE_MODULE_PREFIX):
                del sys.modules[name]


#: a long rest length keeps the one-spring oscillator linear (see PHYSICS.md)
OSCILLATOR_REST_LENGTH = 100.0


def oscillator_scene(ks: float = 4.0, mass: float = 1.0, amplitude: float = 1.0, dt: float = 1e-3,
                     velocity: float = 0.0, kd: float = 0.0) -> dict:
    """One free particle on a spring (with damper ``kd``) to a pinned anchor, no gravity.

    The particle moves on the x axis, so without damping ``x(t) - l0 = A cos(w t) + v0/w
    sin(w t)`` with ``w = sqrt(ks / m)`` exactly (see :func:`oscillator_exact`).
    """
    l0 = OSCILLATOR_REST_LENGTH
    return {
        "dt": dt, "gravity": [0.0, 0.0, 0.0],
        "bodies": [{"type": "particles",
                    "particles": [{"position": [0.0, 0.0, 0.0], "pinned": True},
                                  {"position": [l0 + amplitude, 0.0, 0.0], "velocity": [velocity, 0.0, 0.0],
                                   "mass": mass}],
                    "springs": [{"i": 0, "j": 1, "ks": ks, "kd": kd, "rest_length": l0}]}],
    }


def oscillator_exact(t: float, ks: float = 4.0, mass: float = 1.0, kd: float = 0.0, amplitude: float = 1.0) -> float:
    """``x(t) - l0`` of the (underdamped) oscillator released at rest from ``amplitude``.

    ``x = A e^(-g t) (cos(w_d t) + g / w_d sin(w_d t))`` with ``g = kd / (2 m)`` and
    ``w_d = sqrt(ks / m - g^2)``.
    """
    g = kd / (2.0 * mass)
    wd = math.sqrt(ks / mass - g * g)
    return amplitude * math.exp(-g * t) * (math.cos(wd * t) + g / wd * math.sin(wd * t))


def oscillator_error(integrator, dt: float, t_end: float = 1.0, ks: float = 4.0, mass: float = 1.0,
                     kd: float = 0.0, arch: str = "cpu", precision: str = "f64") -> float:
    """Absolute position error of the oscillator at ``t_end`` [m]."""
    steps = round(t_end / dt)
    sim = Simulation(oscillator_scene(ks, mass, dt=dt, kd=kd), arch=arch, precision=precision,
                     integrator=integrator)
    sim.step(steps)
    exact = oscillator_exact(steps * dt, ks, mass, kd)
    return abs(sim.positions()[1, 0] - OSCILLATOR_REST_LENGTH - exact)


def measure_order(integrator, dt: float = 0.02, t_end: float = 1.0, halvings: int = 2, kd: float = 0.0) -> float:
    """Observed order of convergence: log2 of the error ratio under step halving (median).

    With ``kd > 0`` the force depends on velocity, which some schemes (velocity Verlet with
    a half-step velocity, say) lose an order on.
    """
    errors = [oscillator_error(integrator, dt / 2 ** k, t_end, kd=kd) for k in range(halvings + 1)]
    ratios = [math.log2(errors[k] / errors[k + 1]) for k in range(halvings)]
    return float(np.median(ratios))


def energy_extremes(integrator, w_dt: float, steps: int, ks: float = 4.0,
                    precision: str = "f64", chunk: int = 100) -> tuple[float, float]:
    """Min and max of ``E(t) / E(0)`` on the oscillator at ``w dt`` over ``steps`` steps."""
    w = math.sqrt(ks)
    sim = Simulation(oscillator_scene(ks, dt=w_dt / w), precision=precision, integrator=integrator)
    sim.check_interval = 10 ** 9  # the point is to watch energy, not to stop on growth
    e0 = sim.energy()["total"]
    lo = hi = 1.0
    for _ in range(steps // chunk):
        sim.step(chunk)
        e = sim.energy()["total"] / e0
        if not math.isfinite(e):
            return lo, math.inf
        lo, hi = min(lo, e), max(hi, e)
    return lo, hi


def free_fall_error(integrator, dt: float = 0.01, steps: int = 100, precision: str = "f64") -> float:
    """Largest position error against ``x0 + v0 t + g t^2 / 2`` for a thrown particle [m]."""
    g = np.array([0.0, -9.81, 0.0])
    x0, v0 = np.array([0.5, 2.0, -1.0]), np.array([1.0, 3.0, 0.5])
    scene = {"dt": dt, "gravity": g.tolist(),
             "bodies": [{"type": "particles", "particles": [{"position": x0.tolist(), "velocity": v0.tolist()}]}]}
    sim = Simulation(scene, precision=precision, integrator=integrator)
    worst = 0.0
    for k in range(1, steps + 1):
        sim.step()
        t = k * dt
        worst = max(worst, float(np.abs(sim.positions()[0] - (x0 + v0 * t + 0.5 * g * t * t)).max()))
    return worst
