"""Sweeps and batch runs: serial, worker processes and Ray give the same bytes; failures are contained."""

from pathlib import Path

import pytest

from sandbox.cli import main
from sandbox.lectures.sweep import _split_values, parse_sweep
from sandbox.scene import SceneError

SCENES = Path(__file__).resolve().parent.parent / "scenes"
SPRING = SCENES / "linear_oscillator.yaml"
SWEEP = ["--sweep", "dt=1e-3,2e-3", "--sweep", "bodies.0.springs.0.ks=50,80"]


def energy_sweep(folder: Path, *extra) -> dict[str, bytes]:
    folder.mkdir()
    code = main(["energy", str(SPRING), "--integrators", "symplectic_euler", "--duration", "0.3",
                 "--samples", "15", "--csv", str(folder / "e.csv"), *SWEEP, *extra])
    assert code == 0
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    return energy_sweep(tmp_path_factory.mktemp("sweep") / "serial", "--jobs", "1")


def test_one_csv_per_variant(serial):
    assert sorted(serial) == ["e_dt=1e-3_ks=50.csv", "e_dt=1e-3_ks=80.csv", "e_dt=2e-3_ks=50.csv",
                              "e_dt=2e-3_ks=80.csv"]
    # the sweep took effect: dt shows in the rows, and the stiffer spring stores other energies
    assert b"symplectic_euler,0.002," in serial["e_dt=2e-3_ks=80.csv"]
    assert serial["e_dt=1e-3_ks=50.csv"] != serial["e_dt=1e-3_ks=80.csv"]


def test_worker_processes_are_bit_identical(serial, tmp_path):
    assert energy_sweep(tmp_path / "jobs", "--jobs", "2") == serial


def test_ray_is_bit_identical(serial, tmp_path):
    ray = pytest.importorskip("ray", reason="Ray (the 'ray' extra) is not installed")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        assert energy_sweep(tmp_path / "ray", "--ray", "auto") == serial
    finally:
        ray.shutdown()


def test_a_failing_run_does_not_stop_the_others(tmp_path, capsys):
    out = tmp_path / "v.mp4"
    # explicit Euler at dt = 1/300 s: ks = 1e6 N/m (w dt = 3.3) multiplies the energy by 12 a step and
    # explodes; ks = 100 N/m (w dt = 0.033) grows it by 1.001 a step, 1.1 over the 0.3 s
    code = main(["render", str(SPRING), "-o", str(out), "--duration", "0.3", "--size", "64x48", "--quiet",
                 "--jobs", "1", "--integrator", "explicit_euler", "--dt", str(1 / 300),
                 "--sweep", "bodies.0.springs.0.ks=1e6,100"])
    captured = capsys.readouterr()
    assert code == 3  # the first failure's exit code: diverged
    assert "2 runs: 1 succeeded, 1 failed" in captured.out
    assert "failed (exit 3)" in captured.out and "ks=1e6" in captured.out
    assert "diverged" in captured.err
    assert [p.name for p in tmp_path.iterdir()] == ["v_ks=100.mp4"]


def test_sweep_values_split_outside_brackets():
    assert _split_values("1, [0, -9.81, 0] ,{a: 1, b: 2},'x,y'") == ["1", "[0, -9.81, 0]", "{a: 1, b: 2}", "'x,y'"]
    assert parse_sweep("gravity=[0,-9.81,0],[0,0,0]") == ("gravity", ["[0,-9.81,0]", "[0,0,0]"])


@pytest.mark.parametrize("text, expected", [
    ("dt", "expected key.path=v1,v2"),
    ("dt=1e-3,,2e-3", "a value is empty"),
    ("dt=[1,", "cannot read the value"),
])
def test_bad_sweep_names_key_and_expectation(text, expected):
    with pytest.raises(SceneError, match=expected):
        parse_sweep(text)


def test_bad_sweep_key_or_value_in_the_command(capsys):
    assert main(["stability", str(SPRING), "--sweep", "bodies.0.springs.0.kss=1,2"]) == 2
    err = capsys.readouterr().err
    assert "kss" in err and "did you mean 'ks'" in err and "--sweep bodies.0.springs.0.kss=1" in err
    assert main(["stability", str(SPRING), "--sweep", "bodies.0.springs.0.ks=50,stiff"]) == 2
    err = capsys.readouterr().err
    assert "bodies[0].springs[0].ks: expected a number, found 'stiff'" in err and "ks=stiff" in err


def test_ray_without_a_cluster_says_so(capsys, monkeypatch):
    pytest.importorskip("ray", reason="Ray (the 'ray' extra) is not installed")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    assert main(["stability", str(SPRING), "--integrators", "rk4", "--sweep", "dt=1e-3,2e-3", "--ray", "auto"]) == 4
    assert "--ray auto: cannot reach a Ray cluster" in capsys.readouterr().err
