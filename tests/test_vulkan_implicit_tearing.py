"""Backward Euler, BDF2, tearing (springs and distance constraints) and self-collision (a heap, a
particle sliding on a face) on Taichi's Vulkan backend (lavapipe without a GPU).

There the step's loops run in parallel, so the implicit methods drive their CG loop from Python
and the tearing and contact passes run as parallel loops. Switching arch resets Taichi, so this
module keeps its simulations to itself.
"""

import numpy as np
import pytest
from test_vulkan import vulkan  # noqa: F401  (the module's autouse fixture: Vulkan, or skip)

import sandbox


@pytest.mark.parametrize("name", ["backward_euler", "bdf2"])
def test_implicit_methods_on_the_stiff_cloth_at_50x_on_vulkan(name):
    sim = sandbox.Simulation("scenes/stiff_cloth.yaml", arch="vulkan", integrator=name)
    sim.dt = 50 * 4.1e-4
    assert not sim.runs_fused   # parallel loops: the solver loop from Python
    sim.step(20)
    sim.check_divergence()
    stats = sim.integrator.stats()
    assert 10 < stats["cg_iterations"] < 200 and stats["cg_residual"] <= 1e-5


def test_the_tear_scene_tears_across_the_pull_on_vulkan():
    sim = sandbox.Simulation("scenes/tear.yaml", arch="vulkan")
    sim.step(2200)
    springs = sim.system.arrays.springs
    across = np.flatnonzero(((springs % 20).min(axis=1) <= 9) & ((springs % 20).max(axis=1) >= 10))
    np.testing.assert_array_equal(sim.system.broken_springs(), across)


def test_the_heap_keeps_its_thickness_on_vulkan():
    sim = sandbox.Simulation("scenes/cloth_heap.yaml", arch="vulkan")
    arrays = sim.system.arrays
    joined = np.eye(sim.system.n, dtype=bool)
    joined[arrays.springs[:, 0], arrays.springs[:, 1]] = True
    joined |= joined.T
    closest = np.inf
    for _ in range(10):
        sim.step(120)
        x = sim.positions()
        closest = min(closest, float(np.linalg.norm(x[:, None] - x[None], axis=-1)[~joined].min()))
    assert x[:, 1].max() < 0.3   # coming down, folding
    assert 0.04 - 2e-4 < closest <= 0.0404


@pytest.mark.parametrize("method", ["gauss_seidel", "jacobi"])
def test_a_distance_constraint_tears_at_its_strain_on_vulkan(method):
    from test_tearing import BREAKS, DT, pulled_chain, run_to_break

    sim = sandbox.Simulation(pulled_chain(method, "springs"), arch="vulkan")
    assert not sim.system.serial   # the tearing loop and the passes run as parallel loops
    pairs, expected, _ = BREAKS[method]
    start, before, after = run_to_break(sim, expected)
    assert sim.solver.constraints[0].broken_pairs().tolist() == pairs
    assert sim.system.broken_springs().tolist() == [0, 1][:len(pairs)]
    assert expected < start <= expected + DT + 1e-9
    assert after == pytest.approx(before, abs=1e-4)   # f32: a velocity to about 4 eps |x| / dt


def test_a_particle_slides_on_a_face_to_the_coulomb_stop_on_vulkan():
    # the particle grid (a particle on no cloth) and the triangle contacts on parallel loops
    from test_self_collision import H, coarse

    g, mu = 9.81, 0.3
    sim = sandbox.Simulation(coarse({"position": [-0.6, H, 0.3], "mass": 0.01, "velocity": [1.0, 0, 0]},
                                    (0, -g, 0), mu), arch="vulkan")
    sim.step(500)
    x = sim.positions()[4]
    assert abs((x[0] + 0.6) - 1.0 / (2 * mu * g)) < 0.01 / (2 * mu * g) and abs(x[1] - H) < 1e-4
