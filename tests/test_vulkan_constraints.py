"""Constraints on the Vulkan backend (lavapipe works without a GPU): a smoke subset of test_constraints.

Kept in its own module because switching arch resets Taichi.
"""

import numpy as np
import pytest
from test_constraints import chain_scene, drop_scene, link_strain, sphere_cloth_scene

import sandbox


@pytest.fixture(scope="module", autouse=True)
def vulkan():
    try:
        sandbox.init("vulkan")
    except sandbox.BackendError as exc:
        pytest.skip(str(exc))


@pytest.mark.parametrize("method", ["gauss_seidel", "jacobi"])
def test_chain_on_vulkan(method):
    residual = {}
    for iterations in (5, 40):
        sim = sandbox.Simulation(chain_scene(iterations=iterations, method=method), arch="vulkan")
        sim.step(300)
        residual[iterations] = sim.constraint_residual
    assert residual[5] > 2 * residual[40]
    assert link_strain(sim.positions()).max() < (2e-3 if method == "gauss_seidel" else 4e-3)


def test_drop_on_sphere_on_vulkan():
    sphere = {"type": "sphere", "center": [0.0, 0.0, 0.0], "radius": 0.3}
    sim = sandbox.Simulation(drop_scene(sphere, 0.8, "rk4"), arch="vulkan")
    sim.step(1000)
    assert sim.obstacles[0].signed_distance(sim.positions())[0] == pytest.approx(0.005, abs=1e-5)


def test_cloth_on_sphere_on_vulkan_is_repeatable_and_outside():
    runs = []
    for _ in range(2):
        sim = sandbox.Simulation(sphere_cloth_scene(24), arch="vulkan")
        sim.step(300)
        runs.append(sim.positions())
    assert np.array_equal(runs[0], runs[1])  # coloured Gauss-Seidel: no races
    assert np.isfinite(runs[0]).all()
    assert sim.obstacles[0].signed_distance(runs[0]).min() > -0.03 * 0.3
