"""Backward Euler and BDF2 beyond what every integrator is tested for (tests/test_integrators.py).

The stiff cloth at 50x the step where symplectic Euler diverges, the solver's statistics and
limits, and the step-mode path (the CG loop driven from Python, parallel loops) against the
frame-mode one (the loop inside the compiled frame).
"""

import numpy as np
import pytest

import sandbox
from sandbox.testing import oscillator_scene

from test_compiled import small_cloth

SCENE = "scenes/stiff_cloth.yaml"
#: symplectic Euler's limit on stiff_cloth (f32): stable for 1 s at 4.0e-4 s, diverged within 0.03 s at 4.1e-4 s
SYMPLECTIC_LIMIT = 4.1e-4


def test_symplectic_euler_limit_on_the_stiff_cloth():
    sim = sandbox.Simulation(SCENE)
    sim.dt = 4.0e-4
    sim.step(2500)
    sim.check_divergence()
    sim = sandbox.Simulation(SCENE)
    sim.dt = SYMPLECTIC_LIMIT
    with pytest.raises(sandbox.Diverged):
        sim.step(250)


@pytest.fixture(scope="module", params=["backward_euler", "bdf2"])
def stiff_at_50x(request):
    """The stiff cloth run for 3 s at 50x symplectic Euler's limit (f64: the check of the
    forces' balance reads below f32's round-off in ks = 4000 N/m springs)."""
    sim = sandbox.Simulation(SCENE, precision="f64", integrator=request.param)
    sim.dt = 50 * SYMPLECTIC_LIMIT
    sim.step(round(3.0 / sim.dt))
    return sim


def test_implicit_methods_are_stable_on_the_stiff_cloth_at_50x_the_symplectic_limit(stiff_at_50x):
    sim = stiff_at_50x
    sim.check_divergence()
    # it came to rest where the forces balance (the fixed point of either method is f(x) = 0)
    assert np.abs(sim.velocities()).max() < 1e-4
    a = sim.system.a
    sim.system.eval_acceleration(sim.system.x, sim.system.v, a)
    assert np.abs(a.to_numpy()).max() < 1e-3   # against gravity's 9.81 m/s^2 on every particle
    # hanging from the top edge at y = 1.5 m, stretched a little
    y = sim.positions()[:, 1]
    assert y.max() == pytest.approx(1.5, abs=1e-6) and 0.49 < y.min() < 0.5


def test_solver_statistics_and_limits(stiff_at_50x):
    stats = stiff_at_50x.integrator.stats()
    assert 10 < stats["cg_iterations"] < stiff_at_50x.integrator.max_iterations
    assert 0 < stats["cg_residual"] <= stiff_at_50x.integrator.tolerance
    sim = sandbox.Simulation(SCENE, precision="f64")   # (f32 would reset Taichi under the fixture)
    sim.set_integrator(stiff_at_50x.integrator_name, max_iterations=3)
    sim.dt = 50 * SYMPLECTIC_LIMIT
    sim.step()
    stats = sim.integrator.stats()
    # stopped early, and says so (CG shrinks the error's A-norm, not the residual, at every iteration)
    assert stats["cg_iterations"] == 3 and stats["cg_residual"] > 1e-3


def test_the_panel_shows_the_last_solve(stiff_at_50x):
    from sandbox.viewer.window import integrator_fact

    stats = stiff_at_50x.integrator.stats()
    row = integrator_fact(stiff_at_50x.integrator, stiff_at_50x.integrator_name)
    assert row == (f"integrator: {stiff_at_50x.integrator_name}  CG {stats['cg_iterations']} it, "
                   f"r {stats['cg_residual']:.1e}")
    assert integrator_fact(sandbox.integrator_class("rk4")(), "rk4") == "integrator: rk4"


@pytest.mark.parametrize("params,message", [({"tolerance": 1.5}, "tolerance"), ({"max_iterations": 0}, "max_iterations"),
                                            ({"max_iterations": 2.5}, "max_iterations")])
def test_bad_solver_parameters_are_refused(params, message):
    with pytest.raises(ValueError, match=message):
        sandbox.integrator_class("backward_euler")(**params)


@pytest.mark.parametrize("name", ["backward_euler", "bdf2"])
def test_step_mode_drives_the_solver_from_python_with_the_same_result(name):
    results = []
    for mode in ("frame", "step"):
        sim = sandbox.Simulation(small_cloth(), precision="f64")
        if mode == "step":   # what a GPU or a large system on many CPU threads gets: parallel loops
            sim.system.serial_forces = sim.system.serial = False
        sim.set_integrator(name, tolerance=1e-10)
        assert sim.runs_fused == (mode == "frame")
        sim.dt = 0.02
        sim.step(20)
        results.append((sim.positions(), sim.velocities(), sim.integrator.stats()))
    (x0, v0, s0), (x1, v1, s1) = results
    assert np.ptp(x0[:, 1]) > 0.2    # it swung down from its corner
    np.testing.assert_allclose(x1, x0, atol=1e-10)
    np.testing.assert_allclose(v1, v0, atol=1e-9)
    assert abs(s1["cg_iterations"] - s0["cg_iterations"]) <= 1 and s1["cg_residual"] <= 1e-10


def test_bad_solver_parameters_in_a_scene_file_name_line_and_key(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("dt: 0.001\nintegrator: {name: bdf2, tolerance: 2.0}\n"
                    "bodies:\n  - {type: particles, particles: [{position: [0, 0, 0]}]}\n")
    with pytest.raises(sandbox.SceneError, match=r"bad.yaml:2:\d+: integrator.tolerance: expected a number < 1"):
        sandbox.load_scene(path)


def test_tolerance_from_the_scene_file():
    scene = oscillator_scene()
    scene["integrator"] = {"name": "backward_euler", "tolerance": 1e-3, "max_iterations": 7}
    sim = sandbox.Simulation(scene)
    assert (sim.integrator.tolerance, sim.integrator.max_iterations) == (1e-3, 7)
