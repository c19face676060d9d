"""XPBD (issue 15): a hanging chain stretches as springs of stiffness 1/compliance would, at any
iteration count that converges and any dt; plain projection's stretch falls with every iteration."""

from pathlib import Path

import numpy as np
import pytest

import sandbox
from sandbox.scene import SceneError, load_scene

SCENES = Path(__file__).resolve().parent.parent / "scenes"
N, L0, M, G = 8, 0.1, 0.1, 9.81   # beads below the pin, link length [m], bead mass [kg], gravity [m/s^2]
ALPHA, DT = 1e-5, 1e-3            # compliance [m/N] (1e5 N/m), step [s]: alpha m / dt^2 = 1, not trivially converged
#: segment k from the pin carries the N - k beads below it: stretch (N - k) m g alpha
TARGET = (N - np.arange(N)) * M * G * ALPHA


def chain_scene(kind, integrator="symplectic_euler"):
    """The pin and N beads hanging straight down at rest length; drag damps the settling."""
    particles = [{"position": [0.0, 1.0 - k * L0, 0.0], "mass": M, "pinned": k == 0} for k in range(N + 1)]
    constraint = {"type": kind, "pairs": [[k, k + 1] for k in range(N)]}
    if kind == "xpbd":
        constraint["compliance"] = ALPHA
    return {"dt": DT, "integrator": integrator, "drag": 0.5,
            "bodies": [{"type": "particles", "particles": particles}], "constraints": [constraint]}


def stretch(sim):
    return np.linalg.norm(np.diff(sim.positions(), axis=0), axis=1) - L0


def settle(sim, iterations, dt=DT, duration=2.0):
    """The segments' stretch [m] after ``duration`` from rest length (the chain is at rest by then)."""
    sim.reset()
    sim.dt, sim.solver.iterations = dt, iterations
    sim.step(int(round(duration / dt)))
    assert np.abs(sim.velocities()).max() < 1e-6  # settled
    return stretch(sim)


@pytest.fixture(scope="module")
def chains():
    return {kind: sandbox.Simulation(chain_scene(kind), precision="f64", fused=True) for kind in ("xpbd", "distance")}


@pytest.mark.parametrize("iterations", [20, 50])
@pytest.mark.parametrize("dt", [DT, DT / 2, 2 * DT])
def test_chain_stretches_by_compliance_times_the_weight_below(chains, iterations, dt):
    s = settle(chains["xpbd"], iterations, dt)
    np.testing.assert_allclose(s, TARGET, rtol=0.03)


def test_compliance_energy_is_the_springs_energy(chains):
    settle(chains["xpbd"], 20)
    tension = (N - np.arange(N)) * M * G
    assert chains["xpbd"].solver.constraints[0].compliance_energy() == pytest.approx(
        0.5 * ALPHA * np.sum(tension ** 2), rel=1e-3)   # sum (alpha T)^2 / (2 alpha)


def test_fewer_iterations_beside_plain_projection(chains, capsys):
    xpbd = {it: settle(chains["xpbd"], it) for it in (5, 10, 20)}
    plain = {it: settle(chains["distance"], it) for it in (5, 10, 20)}
    with capsys.disabled():
        print(f"\ntop segment's stretch [m], target {TARGET[0]:.4g}")
        for it in (5, 10, 20):
            print(f"  {it:>2} iterations: xpbd {xpbd[it][0]:.4g}, distance {plain[it][0]:.4g}")
    # xpbd tends to its target from above; 10 iterations already meet it on this chain
    assert xpbd[5][0] > xpbd[10][0] > TARGET[0]
    np.testing.assert_allclose(xpbd[10], TARGET, rtol=0.01)
    # plain projection has no target: its stretch is far below any spring's and falls with every iteration
    assert TARGET[0] / 3 > plain[5][0] > 2 * plain[10][0] > 4 * plain[20][0] > 0


@pytest.fixture(scope="module")
def chain_for_integrators():
    return sandbox.Simulation(chain_scene("xpbd"), precision="f64")


@pytest.mark.parametrize("path", ["fused", "python"])
def test_every_integrator_keeps_the_xpbd_equilibrium(chain_for_integrators, integrator, path):
    sim = chain_for_integrators
    sim.fused = path == "fused"
    sim.set_integrator(integrator)
    sim.reset()
    sim.solver.iterations = 20
    x = sim.positions()
    below = np.concatenate([[0.0], np.cumsum(L0 + TARGET)])   # hung at the target stretch, at rest
    for p in range(1, N + 1):
        sim.system.set_particle(p, x[0] - [0.0, below[p], 0.0], (0.0, 0.0, 0.0))
    sim.step(500)   # 0.5 s: about 15 periods of the chain's slowest longitudinal mode
    assert sim.runs_fused == (path == "fused")
    np.testing.assert_allclose(stretch(sim), TARGET, rtol=0.03)


def test_compliance_per_family_and_body():
    cloth = {"type": "cloth", "size": [0.3, 0.3], "resolution": [4, 4], "mass": 0.1,
             "springs": {"structural": {"ks": 1.0}, "shear": {"ks": 1.0}, "bending": {"ks": 0.1}}}
    scene = {"dt": 1e-3, "bodies": [{**cloth, "name": "a"}, {**cloth, "name": "b", "position": [1.0, 0.0, 0.0]}],
             "constraints": [{"type": "xpbd", "body": "a", "compliance": {"structural": 1e-4, "bending": 0.5}},
                             {"type": "xpbd", "body": "b", "springs": "shear", "compliance": 2e-3}]}
    sim = sandbox.Simulation(scene, precision="f64")
    a, b = sim.solver.constraints
    assert a.count == 24 + 16 and b.count == 18   # a: structural 2*4*3, bending 2*4*2; b: shear 2*3*3
    values, counts = np.unique(a.compliance.to_numpy()[:a.count], return_counts=True)
    np.testing.assert_allclose(values, [1e-4, 0.5], rtol=1e-6)
    assert counts.tolist() == [24, 16]
    np.testing.assert_allclose(b.compliance.to_numpy()[:b.count], 2e-3, rtol=1e-6)


@pytest.mark.parametrize("entry, key, message", [
    ({"compliance": {"structural": 1e-4}, "springs": "shear"}, "constraints[0]", "mapping's keys"),
    ({"compliance": {"stretch": 1e-4}}, "constraints[0].compliance", "unknown spring family 'stretch'"),
    ({"compliance": {"shear": "soft"}}, "constraints[0].compliance", "of 'shear' must be a finite number >= 0"),
    ({"compliance": -1.0}, "constraints[0].compliance", ">= 0 [m/N], or a mapping from spring family"),
    ({}, "constraints[0].compliance", "required"),
    ({"compliance": 1e-4, "springs": "stretch"}, "constraints[0].springs", "expected a spring family (all, "),
    ({"compliance": 1e-4, "springs": ["shear", 3]}, "constraints[0].springs", "3 is not one"),
])
def test_bad_xpbd_entries_name_their_key(entry, key, message):
    scene = chain_scene("xpbd")
    scene["constraints"] = [{"type": "xpbd", **entry}]
    with pytest.raises(SceneError) as info:
        load_scene(scene)
    assert len(info.value.issues) == 1, str(info.value)   # one message, not one per form of the key
    issue = info.value.issues[0]
    assert issue.path == key and message in issue.message, str(issue)


def test_scene_soft_cloth_keeps_its_stretch_the_stiff_one_is_at_the_rigid_end():
    sim = sandbox.Simulation(SCENES / "xpbd_cloth.yaml", precision="f64")
    arrays = sim.system.arrays
    structural = arrays.family == 0
    soft = structural & (np.arange(len(structural)) < len(structural) // 2)   # body 0's springs come first
    stiff = structural & ~soft

    def strain(iterations, dt=0.002):
        sim.reset()
        sim.dt, sim.solver.iterations = dt, iterations
        sim.step(int(round(0.5 / dt)))   # 0.5 s: falling, the held corners stretched
        x = sim.positions()
        e = np.linalg.norm(x[arrays.springs[:, 1]] - x[arrays.springs[:, 0]], axis=1) / arrays.rest_lengths - 1
        return e[soft].mean(), e[stiff].mean()

    (soft10, stiff10), (soft40, stiff40), (soft_dt, _) = strain(10), strain(40), strain(10, dt=0.001)
    assert soft10 > 0.02 and soft40 == pytest.approx(soft10, rel=0.01) and soft_dt == pytest.approx(soft10, rel=0.05)
    assert stiff10 < soft10 / 50 and stiff40 < stiff10 / 3   # rigid end: every iteration stiffens it


def test_energy_command_takes_substeps_and_iterations(tmp_path, monkeypatch):
    import csv

    import yaml

    from sandbox.cli import main
    from sandbox.lectures import energy

    seen, record = [], energy.record_energy
    monkeypatch.setattr(energy, "record_energy",
                        lambda sim, *a: seen.append((sim.dt, sim.solver.iterations)) or record(sim, *a))
    path, table = tmp_path / "chain.yaml", tmp_path / "chain.csv"
    path.write_text(yaml.safe_dump(chain_scene("xpbd")))
    assert main(["energy", str(path), "--integrators", "symplectic_euler", "--substeps", "4", "--iterations", "3",
                 "--duration", "0.01", "--samples", "5", "--csv", str(table)]) == 0
    assert seen == [(pytest.approx(DT / 4), 3)]
    dts = [float(row["dt_s"]) for row in csv.DictReader(table.open())]
    assert len(dts) > 1 and dts == pytest.approx([DT / 4] * len(dts))


def test_scene_reference_lists_the_xpbd_keys():
    from sandbox.schema_docs import scene_reference

    text = scene_reference()
    section = text[text.index("## Constraint `xpbd`"):]
    assert "relaxation gauss_seidel." in section.splitlines()[2]
    assert "| `compliance` | number or mapping | m/N | required | >= 0 |" in section
    assert "| `max_stretch` |" in text[text.index("## Constraint `distance`"):text.index("## Constraint `xpbd`")]


def small_cloth():
    weak = {"ks": 0.1, "kd": 0.002}
    return {"dt": 2e-3, "bodies": [{"type": "cloth", "size": [0.3, 0.3], "resolution": [6, 6], "mass": 0.05,
                                    "orientation": "horizontal", "pins": ["top_left", "top_right"],
                                    "springs": {"structural": weak, "shear": weak, "bending": weak}}],
            "constraints": [{"type": "xpbd", "compliance": {"structural": 1e-3, "shear": 1e-2, "bending": 0.1}}]}


def test_frame_mode_step_mode_and_python_path_agree():
    runs = {}
    for mode in ("python", "frame", "step"):
        sim = sandbox.Simulation(small_cloth(), precision="f64", fused=mode != "python")
        if mode == "step":
            sim.system.serial_forces = sim.system.serial = False   # parallel loops, a launch per step and per pass
        runs[mode] = []
        # passes unrolled into the step's second launch, one launch a pass, and the tolerance's early stop
        for iterations, tolerance in ((10, 0.0), (20, 0.0), (40, 1e-7)):
            sim.reset()
            sim.solver.iterations, sim.solver.tolerance = iterations, tolerance
            sim.step(50)
            runs[mode].append((sim.positions(), sim.constraint_iterations, sim.constraint_residual))
        x0 = sim.system.arrays.positions
        if mode != "python":
            assert sim._compiled.frame_mode == (mode == "frame")
    for mode in ("frame", "step"):
        for (x, used, residual), (x_ref, used_ref, residual_ref) in zip(runs[mode], runs["python"]):
            np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-9)
            assert used == used_ref and residual == pytest.approx(residual_ref, rel=1e-6, abs=1e-12)
    assert np.abs(runs["python"][0][0] - x0).max() > 0.02   # it fell
    assert [run[1] for run in runs["python"]][:2] == [10, 20] and 1 < runs["python"][2][1] < 40
    assert runs["python"][2][2] <= 1e-7 < runs["python"][0][2]


def test_residual_command_takes_substeps_and_iterations_and_skips_jacobi(tmp_path, monkeypatch, capsys):
    import csv

    import yaml

    from sandbox.cli import main
    from sandbox.lectures import residual

    seen, study = [], residual.study
    monkeypatch.setattr(residual, "study",
                        lambda sim, *a, **k: seen.append((sim.dt, sim.solver.iterations)) or study(sim, *a, **k))
    path, table = tmp_path / "chain.yaml", tmp_path / "residual.csv"
    path.write_text(yaml.safe_dump(chain_scene("xpbd")))
    assert main(["residual", str(path), "--substeps", "2", "--iterations", "3", "--at", "0.01",
                 "--max-iterations", "4", "--duration", "0.01", "--csv", str(table)]) == 0
    assert seen == [(pytest.approx(DT / 2), 3)]
    assert "jacobi skipped: the scene's constraints offer only gauss_seidel" in capsys.readouterr().out
    rows = list(csv.DictReader(table.open()))
    assert {row["method"] for row in rows} == {"gauss_seidel"} and len(rows) > 5


def test_the_plugin_guide_shows_xpbd_verbatim():
    import re

    root = SCENES.parent
    guide = (root / "docs" / "plugins.md").read_text()
    section = guide.split("### 6. A constraint with state across passes: XPBD")[1].split("\n## ")[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.DOTALL)
    assert len(blocks) == 1 and "def relax(self, dt):" in blocks[0]
    assert blocks[0] in (root / "constraints" / "xpbd.py").read_text()
