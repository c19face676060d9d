"""The stability finder against linear stability theory on the one-spring oscillator (PHYSICS.md)."""

import csv
import math

import pytest

import sandbox
from sandbox.cli import main
from sandbox.lectures.stability import find_stable_dt
from sandbox.testing import oscillator_scene

KS, MASS = 100.0, 1.0
W = math.sqrt(KS / MASS)
# a run of 400 s is 2000 steps at 2 / w: a step 0.1 % above a limit blows up well within it
DURATION = 400.0
#: the largest stable w dt of each method on the undamped oscillator (None: unstable at every dt)
THEORY = {"symplectic_euler": 2.0, "verlet": 2.0, "velocity_verlet": 2.0, "rk4": 2.0 * math.sqrt(2.0),
          "explicit_euler": None, "midpoint": None, "rk2": None}
#: |R(i w dt)|^2, the energy factor per step of the unstable ones
GROWTH = {"explicit_euler": lambda y: 1 + y ** 2, "midpoint": lambda y: 1 + y ** 4 / 4,
          "rk2": lambda y: 1 + y ** 4 / 4}


@pytest.fixture(scope="module")
def undamped():
    scene = oscillator_scene(ks=KS, mass=MASS, amplitude=0.1, dt=0.01)
    return {name: find_stable_dt(sandbox.Simulation(scene, precision="f64", integrator=name), DURATION)
            for name in THEORY}


@pytest.mark.parametrize("name", sorted(THEORY))
def test_undamped_limits_match_theory(undamped, name):
    result, limit = undamped[name], THEORY[name]
    if limit is None:
        assert result.dt is None, f"{name} should be unstable at every dt, found {result.dt}"
        # shown instead of a limit: the energy factor per step at the scene's dt
        y = W * result.scene_dt
        assert result.growth - 1 == pytest.approx(GROWTH[name](y) - 1, rel=1e-6)
    else:
        assert result.dt == pytest.approx(limit / W, rel=5e-3)
        assert result.bounded


def test_damping_gives_explicit_euler_a_limit():
    # m x'' = -ks x - kd x': explicit Euler is stable while |1 + lambda dt| < 1, i.e. dt < kd / ks
    kd = 16.0  # zeta = 0.8: just above the limit the energy grows by 1 + (2 zeta)^2 eps per step
    scene = oscillator_scene(ks=KS, mass=MASS, amplitude=0.1, dt=0.01, kd=kd)
    result = find_stable_dt(sandbox.Simulation(scene, precision="f64", integrator="explicit_euler"), DURATION)
    assert result.dt == pytest.approx(kd / KS, rel=5e-3)


def test_command_prints_the_table_and_writes_csv(tmp_path, capsys):
    import yaml

    path = tmp_path / "osc.yaml"
    path.write_text(yaml.safe_dump(dict(oscillator_scene(ks=KS, mass=MASS, amplitude=0.1, dt=0.01), name="osc")))
    out = tmp_path / "stability.csv"
    code = main(["stability", str(path), "--integrators", "explicit_euler,symplectic_euler",
                 "--duration", str(DURATION), "--csv", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "unstable at every dt" in printed and "1 + 0.01" in printed
    rows = {row["integrator"]: row for row in csv.DictReader(out.open())}
    assert rows["explicit_euler"]["unstable_at_every_dt"] == "1"
    assert float(rows["symplectic_euler"]["largest_stable_dt_s"]) == pytest.approx(2 / W, rel=5e-3)


def test_command_names_a_bad_integrator(capsys):
    assert main(["stability", "--integrators", "explicit_euler,rk5"]) == 2
    assert "rk5" in capsys.readouterr().err
