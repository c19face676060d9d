"""The residual study against the projection's algebra on one distance constraint."""

import csv
from pathlib import Path

import pytest
import yaml

import sandbox
from sandbox.cli import main
from sandbox.lectures.residual import study

DT, SPEED = 0.01, 0.5
# two equal free particles 1 m apart flying apart at 0.5 m/s each, one distance constraint:
# an unconstrained step leaves them 2 v dt = 1 cm too far apart
PAIR = {
    "name": "pair", "dt": DT, "gravity": [0.0, 0.0, 0.0], "integrator": "symplectic_euler",
    "bodies": [{"type": "particles",
                "particles": [{"position": [0.0, 1.0, 0.0], "velocity": [-SPEED, 0.0, 0.0]},
                              {"position": [1.0, 1.0, 0.0], "velocity": [SPEED, 0.0, 0.0]}]}],
    "constraints": [{"type": "distance", "pairs": [[0, 1]]}],  # rest length: the initial 1 m
}


def pair_study(method):
    scene = dict(PAIR, relaxation={"method": method, "iterations": 1})
    sim = sandbox.Simulation(scene, precision="f64")
    return study(sim, at=0.0, max_iterations=4, duration=0.1, samples=10)


def test_gauss_seidel_projects_one_constraint_in_one_pass():
    s = pair_study("gauss_seidel")
    assert s.by_iterations[0] == pytest.approx(2 * SPEED * DT, rel=1e-9)
    assert max(s.by_iterations[1:]) < 1e-12  # both move by half the violation: done


def test_jacobi_overrelaxed_leaves_one_minus_omega_per_pass():
    # one constraint per particle: the averaged correction times omega = 1.5 overshoots by half
    s = pair_study("jacobi")
    r = s.by_iterations
    assert r[0] == pytest.approx(2 * SPEED * DT, rel=1e-9)
    for k in range(4):
        assert r[k + 1] / r[k] == pytest.approx(0.5, rel=1e-6)
    assert len(s.over_time) == 10 and max(s.over_time) > 0  # one pass a step is not enough


def test_command_writes_plot_and_csv(tmp_path):
    import imageio.v3 as iio

    path = tmp_path / "pair.yaml"
    path.write_text(yaml.safe_dump(PAIR))
    png, table = tmp_path / "r.png", tmp_path / "r.csv"
    assert main(["residual", str(path), "-o", str(png), "--csv", str(table), "--at", "0.05",
                 "--max-iterations", "6", "--duration", "0.2", "--precision", "f64"]) == 0
    assert iio.imread(png)[..., :3].std() > 10
    rows = list(csv.DictReader(table.open()))
    assert {r["method"] for r in rows} == {"gauss_seidel", "jacobi"}
    assert sum(r["kind"] == "iterations" for r in rows) == 2 * 7
    assert sum(r["kind"] == "time" for r in rows) == 2 * 20


def test_scene_without_constraints_is_refused(tmp_path, capsys):
    spring = Path(__file__).resolve().parent.parent / "scenes" / "linear_oscillator.yaml"
    assert main(["residual", str(spring), "-o", str(tmp_path / "r.png")]) == 2
    assert "no position constraints" in capsys.readouterr().err
    assert not (tmp_path / "r.png").exists()
