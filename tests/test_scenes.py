"""Every scene in scenes/ loads and runs headless; the lecture scenes show what they claim."""

import math
from pathlib import Path

import numpy as np
import pytest

import sandbox

SCENES = Path(__file__).resolve().parent.parent / "scenes"
MEANT_TO_DIVERGE = {"euler_explodes.yaml"}
ALL = sorted(p.name for p in SCENES.glob("*.yaml"))


def test_the_library_is_complete():
    expected = {"cape.yaml", "hanging_cloth.yaml", "cloth_on_sphere.yaml", "flag_in_wind.yaml", "curtain.yaml",
                "rope.yaml", "single_spring.yaml", "euler_explodes.yaml", "euler_spiral.yaml", "stiff_cloth.yaml"}
    assert expected <= set(ALL)
    cape = sandbox.load_scene(SCENES / "cape.yaml")   # the default: a moving, turning anchor, with wind
    assert cape.wind is not None and cape.wind.speed > 0
    assert any(getattr(pin, "motion", None) is not None and pin.motion.type == "orbit" and pin.motion.turn
               for pin in cape.bodies[0].pins)


@pytest.mark.parametrize("name", ALL)
def test_scene_has_a_comment_header(name):
    lines = (SCENES / name).read_text().splitlines()
    header = [line for line in lines[:30] if line.startswith("#")]
    assert lines[0].startswith("# ") and len(header) >= 4
    assert any("Try" in line for line in header), "say what to try"


@pytest.mark.parametrize("name", ALL)
def test_scene_runs_a_few_frames_headless(name):
    sim = sandbox.Simulation(SCENES / name)
    substeps = max(1, round(1 / (60 * sim.dt)))
    if name in MEANT_TO_DIVERGE:
        with pytest.raises(sandbox.Diverged) as info:
            sim.step(max(substeps * 60, 200))
        assert info.value.time < 2.0
        return
    x0 = sim.positions()
    sim.step(substeps * 5)       # five frames at 60 Hz
    sim.check_divergence()
    x = sim.positions()
    assert np.isfinite(x).all() and np.isfinite(sim.velocities()).all()
    assert np.abs(x - x0).max() > 1e-4, "something should move"


def test_euler_explodes_but_symplectic_euler_does_not():
    stable = sandbox.Simulation(SCENES / "euler_explodes.yaml", integrator="symplectic_euler")
    e0 = stable.energy()["total"]
    stable.step(500)   # 10 s
    assert stable.energy()["total"] == pytest.approx(e0, rel=0.25)   # bounded, w dt = 0.63


def test_euler_spiral_follows_explicit_euler_and_spirals_out():
    sim = sandbox.Simulation(SCENES / "euler_spiral.yaml", precision="f64")
    sim.step(200)
    # the same ODE stepped by explicit Euler in numpy: x += dt v, v += dt f(x) / m
    x, v = np.array([0.0, 1.0, 0.0]), np.array([-math.sqrt(20.0 * 0.5 * 1.0), 0.0, 0.0])   # above the anchor
    for _ in range(200):
        r = np.linalg.norm(x)
        x, v = x + 0.01 * v, v - 0.01 * 20.0 * (r - 0.5) * x / r
    np.testing.assert_allclose(sim.positions()[1], x, rtol=1e-10, atol=1e-12)
    assert np.linalg.norm(x) > 1.02          # spirals out: ~ +3 % in 2 s at dt = 0.01
    exact = sandbox.Simulation(SCENES / "euler_spiral.yaml", precision="f64", integrator="rk4")
    exact.step(200)
    assert np.linalg.norm(exact.positions()[1]) == pytest.approx(1.0, abs=1e-5)  # the circle


def test_single_spring_settles_where_spring_balances_gravity():
    sim = sandbox.Simulation(SCENES / "single_spring.yaml", precision="f64")
    sim.step(30_000)   # 30 s, kd = 0.5 damps it out
    sag = 2.0 - sim.positions()[1, 1]
    assert sag == pytest.approx(1.0 + 9.81 / 50.0, abs=1e-4)


def test_stiff_cloth_step_size_limit():
    ok = sandbox.Simulation(SCENES / "stiff_cloth.yaml")
    ok.step(1000)
    ok.check_divergence()
    too_big = sandbox.Simulation(SCENES / "stiff_cloth.yaml")
    too_big.dt = 6e-4
    with pytest.raises(sandbox.Diverged):
        too_big.step(1000)
