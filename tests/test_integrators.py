"""Every registered integrator against the analytic facts of PHYSICS.md."""

import math

import numpy as np
import pytest
import taichi as ti

import sandbox

# every physics test runs on the compiled step and on the Python-level slow path
pytestmark = pytest.mark.usefixtures("step_path")
from sandbox.testing import (
    OSCILLATOR_REST_LENGTH,
    energy_extremes,
    free_fall_error,
    measure_order,
    oscillator_scene,
)

EXPECTED_ORDER = {"explicit_euler": 1, "symplectic_euler": 1, "midpoint": 2, "rk2": 2,
                  "verlet": 2, "velocity_verlet": 2, "rk4": 4, "backward_euler": 1,
                  "bdf2": 2}


def test_builtins_are_registered_with_their_textbook_order():
    assert set(EXPECTED_ORDER) <= set(sandbox.integrators())
    assert {name: sandbox.integrator_class(name).order for name in EXPECTED_ORDER} == EXPECTED_ORDER


def test_convergence_order_by_step_halving(integrator):
    order = sandbox.integrator_class(integrator).order
    measured = measure_order(integrator, dt=0.02 if order < 4 else 0.04)
    # error ratio ~2 (first order), ~4 (second), ~16 (fourth) per halving
    assert measured == pytest.approx(order, abs=0.25)


def test_convergence_order_with_a_damper(integrator):
    # a velocity-dependent force: the order must not drop (kd = 1.2 N s/m, underdamped)
    order = sandbox.integrator_class(integrator).order
    # (at t = 2 s: at t = 1 s the leading RK4 error term of this damped case nearly vanishes)
    measured = measure_order(integrator, dt=0.02 if order < 4 else 0.04, t_end=2.0, kd=1.2)
    assert measured == pytest.approx(order, abs=0.25)


def test_oscillator_period(integrator):
    ks, m = 4.0, 1.0
    period = 2 * math.pi * math.sqrt(m / ks)
    dt = 1e-3
    sim = sandbox.Simulation(oscillator_scene(ks, m, dt=dt), precision="f64", integrator=integrator)
    crossings, prev, t_prev = [], OSCILLATOR_REST_LENGTH + 1.0, 0.0
    while sim.time < 3.2 * period:
        sim.step()
        x = sim.positions()[1, 0] - OSCILLATOR_REST_LENGTH
        if prev < 0 <= x:  # upward zero crossing, interpolated
            crossings.append(t_prev + dt * (-prev) / (x - prev))
        prev, t_prev = x, sim.time
    measured = np.diff(crossings).mean()
    assert measured == pytest.approx(period, rel=2e-3)


@pytest.mark.parametrize("w_dt", [0.05, 0.2])
def test_explicit_euler_energy_factor(w_dt):
    ks = 4.0
    sim = sandbox.Simulation(oscillator_scene(ks, dt=w_dt / 2.0), precision="f64", integrator="explicit_euler")
    sim.check_interval = 10 ** 9
    e = [sim.energy()["total"]]
    for _ in range(20):
        sim.step()
        e.append(sim.energy()["total"])
    factors = np.array(e[1:]) / np.array(e[:-1])
    np.testing.assert_allclose(factors, 1 + w_dt ** 2, rtol=1e-10)


@pytest.mark.parametrize("name", ["symplectic_euler", "verlet", "velocity_verlet"])
def test_symplectic_energy_bounded_over_1e5_steps(name):
    # the modified energy oscillates by O(w dt); no drift over 1e5 steps: the band of the
    # last 1e4 steps is the band of the first 1e4
    first = energy_extremes(name, w_dt=0.1, steps=10_000)
    whole = energy_extremes(name, w_dt=0.1, steps=100_000)
    assert 0.9 < whole[0] <= 1.0 <= whole[1] < 1.1
    assert whole[1] - first[1] < 1e-3 and first[0] - whole[0] < 1e-3   # (sampled every 100 steps)


@pytest.mark.parametrize("name", ["backward_euler", "bdf2"])
def test_implicit_energy_decays_never_grows_at_any_step(name):
    # the mirror image of explicit Euler: backward Euler multiplies the energy of the undamped
    # oscillator by 1 / (1 + (w dt)^2) each step, however large the step; BDF2 (A-stable)
    # damps it less at small w dt, and never lets it grow either
    ks = 4.0
    sim = sandbox.Simulation(oscillator_scene(ks), precision="f64", integrator=name)
    sim.check_interval = 10 ** 9
    for w_dt in (0.05, 0.5, 2.0, 10.0, 100.0):
        sim.reset()
        sim.dt = w_dt / ks ** 0.5
        e = [sim.energy()["total"]]
        for _ in range(30):
            sim.step()
            e.append(sim.energy()["total"])
        if name == "backward_euler":
            factors = np.array(e[1:4]) / np.array(e[:3])
            np.testing.assert_allclose(factors, 1 / (1 + w_dt ** 2), rtol=1e-9)
            assert np.all(np.diff(e) <= 1e-12 * e[0])   # never grows (down to round-off in x - l0)
        else:
            assert max(e) <= e[0] * (1 + 1e-12) and e[-1] < e[0] * (1 - 1e-5)


def test_explicit_euler_energy_is_not_bounded():
    # 500 steps keep the amplitude (x 12) well inside the linear range of the oscillator
    _, hi = energy_extremes("explicit_euler", w_dt=0.1, steps=500)
    assert hi == pytest.approx((1 + 0.01) ** 500, rel=1e-9)


@pytest.mark.parametrize("name", ["symplectic_euler", "verlet", "velocity_verlet"])
@pytest.mark.parametrize("w_dt,stable", [(1.9, True), (2.1, False)])
def test_symplectic_stability_limit(name, w_dt, stable):
    _, hi = energy_extremes(name, w_dt=w_dt, steps=2000, chunk=10)
    if stable:
        assert hi < 50
    else:
        assert hi > 1e6


@pytest.mark.parametrize("w_dt,stable", [(2.7, True), (2.9, False)])
def test_rk4_stability_limit(w_dt, stable):
    lo, hi = energy_extremes("rk4", w_dt=w_dt, steps=1000, chunk=10)
    if stable:
        assert hi <= 1.0 + 1e-12 and lo < 1.0  # slowly damped inside |w dt| < 2.83
    else:
        assert hi > 1e3


def two_body_scene(dt=1e-3, kd=0.3):
    return {"dt": dt, "gravity": [0, 0, 0], "bodies": [{"type": "particles", "particles": [
        {"position": [0, 0, 0], "velocity": [0.3, -0.2, 0.1], "mass": 1.0},
        {"position": [1.2, 0.3, -0.1], "velocity": [-0.5, 0.4, 0.2], "mass": 3.0}],
        "springs": [{"i": 0, "j": 1, "ks": 50.0, "kd": kd, "rest_length": 1.0}]}]}


def test_momentum_conserved_to_round_off(integrator):
    sim = sandbox.Simulation(two_body_scene(), precision="f64", integrator=integrator)
    p0 = sim.momentum()
    np.testing.assert_allclose(p0, [0.3 - 1.5, -0.2 + 1.2, 0.1 + 0.6], atol=1e-14)
    sim.step(2000)
    assert sim.velocities().std() > 0.05  # the spring did exchange momentum
    np.testing.assert_allclose(sim.momentum(), p0, atol=1e-12)


def test_free_fall_is_exact_for_second_order_schemes(integrator):
    if sandbox.integrator_class(integrator).order < 2:
        # first order: error O(dt) — check it is there and of the right size
        err = free_fall_error(integrator)
        assert 0.5 * 9.81 * 0.01 * 1.0 * 0.5 < err < 2 * 9.81 * 0.01 * 1.0
    else:
        assert free_fall_error(integrator) < 1e-12


def test_linear_drag_decay(integrator):
    c, m, v0 = 0.5, 2.0, 3.0
    scene = {"dt": 1e-3, "gravity": [0, 0, 0], "drag": c,
             "bodies": [{"type": "particles", "particles": [{"position": [0, 0, 0], "velocity": [v0, 0, 0], "mass": m}]}]}
    sim = sandbox.Simulation(scene, precision="f64", integrator=integrator)
    sim.step(1000)
    tol = 1e-3 if sandbox.integrator_class(integrator).order == 1 else 1e-6
    assert sim.velocities()[0, 0] == pytest.approx(v0 * math.exp(-c / m * 1.0), rel=tol)
    assert sim.positions()[0, 0] == pytest.approx(v0 * m / c * (1 - math.exp(-c / m)), rel=tol)


def test_set_integrator_mid_run_keeps_state_and_stays_accurate():
    sim = sandbox.Simulation(oscillator_scene(dt=1e-3), precision="f64", integrator="rk4")
    sim.step(500)
    x, v, t = sim.positions(), sim.velocities(), sim.time
    sim.set_integrator("verlet")
    assert sim.integrator_name == "verlet"
    np.testing.assert_array_equal(sim.positions(), x)
    np.testing.assert_array_equal(sim.velocities(), v)
    assert sim.time == t
    sim.step(500)
    sim.set_integrator("midpoint")
    sim.step(1000)
    assert sim.time == pytest.approx(2.0)
    assert sim.positions()[1, 0] - OSCILLATOR_REST_LENGTH == pytest.approx(math.cos(4.0), abs=1e-5)


def test_reset_restores_initial_state():
    sim = sandbox.Simulation(two_body_scene(), precision="f64", integrator="verlet")
    x0 = sim.positions()
    sim.step(100)
    assert not np.array_equal(sim.positions(), x0)
    sim.reset()
    assert sim.time == 0.0
    np.testing.assert_array_equal(sim.positions(), x0)
    sim.step(100)
    after_reset = sim.positions()
    fresh = sandbox.Simulation(two_body_scene(), precision="f64", integrator="verlet")
    fresh.step(100)
    np.testing.assert_array_equal(after_reset, fresh.positions())


@ti.data_oriented
class Pulse(sandbox.ForceTerm):
    """A time-dependent push, a = A sin(w t) along x, to check the stage times of every scheme."""

    def __init__(self, amplitude: float, omega: float):
        self.amplitude, self.omega = amplitude, omega

    @ti.kernel
    def _add(self, a: ti.template(), inv_mass: ti.template(), amplitude: float, omega: float, t: float):
        for p in range(a.shape[0]):
            if inv_mass[p] > 0:
                a[p][0] += amplitude * ti.sin(omega * t)

    def add_acceleration(self, system, x, v, a, t: float) -> None:
        self._add(a, system.inv_mass, self.amplitude, self.omega, t)


def pulse_error(integrator, dt, amplitude=2.0, omega=3.0, t_end=1.0):
    scene = {"dt": dt, "gravity": [0, 0, 0],
             "bodies": [{"type": "particles", "particles": [{"position": [0, 0, 0]}]}]}
    sim = sandbox.Simulation(scene, precision="f64", integrator=integrator)
    sim.system.force_terms.append(Pulse(amplitude, omega))
    steps = round(t_end / dt)
    sim.step(steps)
    t = steps * dt
    exact = amplitude / omega * (t - math.sin(omega * t) / omega)   # x(0) = v(0) = 0
    return abs(sim.positions()[0, 0] - exact)


def test_time_dependent_force_converges_at_the_declared_order(integrator):
    # a scheme that evaluated every stage at t_n (ignoring c_i) would drop to first order;
    # symplectic Euler happens to be second order in x on a force of time alone, hence ">="
    order = sandbox.integrator_class(integrator).order
    dt = 0.05 if order < 4 else 0.1
    errors = [pulse_error(integrator, dt / 2 ** k) for k in range(3)]
    measured = float(np.median([math.log2(errors[k] / errors[k + 1]) for k in range(2)]))
    assert measured > order - 0.3
