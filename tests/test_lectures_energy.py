"""The energy budget: total + dissipated (dampers and drag) is constant to the integrator's accuracy."""

import csv
from pathlib import Path

import numpy as np
import pytest

import sandbox
from sandbox.cli import main
from sandbox.lectures.energy import record_energy
from sandbox.testing import oscillator_scene

DURATION = 2.0  # about three periods and three decay times of the damped oscillator below


def damped(dt):
    scene = oscillator_scene(ks=100.0, amplitude=0.1, dt=dt, kd=2.0)
    return dict(scene, drag=0.5)  # both sinks: the damper and the air


@pytest.fixture(scope="module")
def sims():
    cache = {}

    def get(name, dt):
        if name not in cache:
            cache[name] = sandbox.Simulation(damped(dt), precision="f64", integrator=name)
        sim = cache[name]
        sim.dt = dt
        return sim
    return get


def drift(sims, name, dt):
    series = record_energy(sims(name, dt), DURATION, samples=100)
    assert series.diverged is None
    e0 = series.column("total")[0]
    # the sinks took most of the energy: a budget that ignored them would be off by that much
    assert series.column("dissipated")[-1] > 0.9 * e0
    return series.budget_drift() / e0


def test_budget_closes_for_rk4(sims):
    # what is left is the trapezoidal rule's O(dt^2) on the dissipated power
    assert drift(sims, "rk4", 1e-3) < 1e-5


@pytest.mark.parametrize("name, order", [("symplectic_euler", 1), ("midpoint", 2)])
def test_budget_error_falls_with_the_integrators_order(sims, name, order):
    coarse, fine = drift(sims, name, 2e-3), drift(sims, name, 1e-3)
    assert coarse < 0.05
    assert np.log2(coarse / fine) == pytest.approx(order, abs=0.3)


def test_command_writes_plot_and_csv(tmp_path):
    import imageio.v3 as iio
    import yaml

    path = tmp_path / "damped.yaml"
    path.write_text(yaml.safe_dump(dict(damped(2e-3), name="damped")))
    png, table = tmp_path / "energy.png", tmp_path / "energy.csv"
    code = main(["energy", str(path), "--integrators", "explicit_euler,rk4", "--duration", "1",
                 "--samples", "20", "-o", str(png), "--csv", str(table)])
    assert code == 0
    image = iio.imread(png)
    assert image.shape[1] > 600 and image[..., :3].std() > 10  # a drawn figure, not a blank one
    rows = list(csv.DictReader(table.open()))
    assert {r["integrator"] for r in rows} == {"explicit_euler", "rk4"}
    assert len(rows) == 2 * 21  # the start and 20 samples each
    for r in rows:
        assert float(r["budget_J"]) == pytest.approx(float(r["total_J"]) + float(r["dissipated_J"]), rel=1e-12)
        assert float(r["total_J"]) == pytest.approx(
            float(r["kinetic_J"]) + float(r["gravity_J"]) + float(r["spring_J"]), rel=1e-12)


def test_missing_matplotlib_names_the_extra(tmp_path, monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib now raises ImportError
    scene = str(Path(__file__).resolve().parent.parent / "scenes" / "linear_oscillator.yaml")
    code = main(["energy", scene, "--duration", "0.1", "-o", str(tmp_path / "e.png")])
    assert code == 4
    assert "cloth-sandbox[plots]" in capsys.readouterr().err
