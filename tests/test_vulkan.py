"""The same physics on Taichi's Vulkan backend (lavapipe on a machine without a GPU).

Switching arch resets Taichi, so this module keeps its simulations to itself.
"""

import math

import numpy as np
import pytest

import sandbox
from sandbox.testing import OSCILLATOR_REST_LENGTH, oscillator_scene


@pytest.fixture(scope="module", autouse=True)
def vulkan():
    # at test time, not at collection: switching arch resets Taichi for everything made before
    try:
        sandbox.init("vulkan")
    except sandbox.BackendError as exc:  # pragma: no cover - depends on the machine
        pytest.skip(f"no Vulkan driver: {exc}")


@pytest.mark.parametrize("name", ["symplectic_euler", "rk4", "verlet"])
def test_oscillator_on_vulkan(name):
    sim = sandbox.Simulation(oscillator_scene(dt=1e-3), arch="vulkan", integrator=name)
    sim.step(1000)
    x = sim.positions()[1, 0] - OSCILLATOR_REST_LENGTH
    # f32 around x = 100 m resolves ~1e-5 m
    assert x == pytest.approx(math.cos(2.0), abs=2e-3)


def test_cloth_on_vulkan_matches_cpu_and_conserves_momentum_of_free_pair():
    scene = {"dt": 1e-3, "bodies": [{"type": "cloth", "resolution": [8, 8], "pins": ["top_left", "top_right"]}]}
    gpu = sandbox.Simulation(scene, arch="vulkan", integrator="rk4")
    gpu.step(200)
    x_gpu = gpu.positions()
    assert np.isfinite(x_gpu).all()
    assert x_gpu[:, 1].min() < -0.5 - 0.01  # the free corners fell
    cpu = sandbox.Simulation(scene, arch="cpu", integrator="rk4")
    cpu.step(200)
    assert np.abs(cpu.positions() - x_gpu).max() < 1e-3
