"""The plugin author's kit: the guide's examples pass `check`, the built-ins pass the kit's own checks,
the entry-point package installs and runs, and the scaffold writes plugins that pass."""

import math
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import sandbox
from sandbox.cli import main
from sandbox.testing import (check_constraint, check_integrator, cloth_check, evaluations_per_step, format_table,
                             measure_order, pinned_drift, stability_limit)

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "plugins"

#: the stability limit in w dt of each built-in on the undamped oscillator (PHYSICS.md): None where it is
#: unstable at every step, inf where it is stable at every step
LIMITS = {"symplectic_euler": 2.0, "verlet": 2.0, "velocity_verlet": 2.0, "rk4": 2 * math.sqrt(2),
          "explicit_euler": None, "midpoint": None, "rk2": None, "backward_euler": math.inf}


def failures(rows):
    return [(r.name, r.measured) for r in rows if r.passed is False]


def test_builtins_through_the_kit(integrator):
    # what tests/test_integrators.py does not already measure per integrator: evaluations counted
    # against the declared count, pins and a small cloth, the stability limit by bisection
    cls = sandbox.integrator_class(integrator)
    counted = evaluations_per_step(integrator)
    assert counted is None or counted == cls.evaluations
    assert pinned_drift(integrator) == 0.0
    cloth = cloth_check(integrator)
    assert cloth["finite"] and cloth["pin_drift"] == 0.0 and 0.1 < cloth["sag"] < 0.3
    if integrator in LIMITS:
        found, expected = stability_limit(integrator), LIMITS[integrator]
        if expected is None:
            assert found.dt is None
        elif math.isinf(expected):
            assert not found.bounded and found.dt > 1e4
        else:
            assert found.dt == pytest.approx(expected, rel=0.01)


#: the built-in constraints' parameters for the kit's bench; each acts between particles (momentum kept)
CONSTRAINT_PARAMS = {"distance": {}, "xpbd": {"compliance": 1e-6}, "self_collision": {"thickness": 0.02}}


@pytest.mark.parametrize("name", sandbox.constraints())
def test_builtin_constraints_through_the_kit(name):
    if name not in CONSTRAINT_PARAMS:
        pytest.skip(f"no bench parameters for the constraint '{name}' yet")
    rows = check_constraint(name, CONSTRAINT_PARAMS[name], internal=True)
    assert failures(rows) == [], format_table(rows)
    assert all(r.passed for r in rows)   # internal: every row is judged, none only described


@pytest.mark.parametrize("example,order,limit", [("ralston.py", 2.0, None), ("leapfrog.py", 2.0, 2.0),
                                                 ("fixed_point_euler.py", 1.0, 1.0)])
def test_the_guides_integrator_examples_pass_every_check(example, order, limit):
    rows = check_integrator(str(EXAMPLES / example), precisions=("f64",))
    assert failures(rows) == [], format_table(rows)
    by_name = {r.name: r for r in rows}
    assert float(by_name["convergence order (f64)"].measured) == pytest.approx(order, abs=0.05)
    found = stability_limit(str(EXAMPLES / example))
    assert found.dt is None if limit is None else found.dt == pytest.approx(limit, rel=0.01)


def test_check_command_prints_the_table_and_fails_a_wrong_declaration(tmp_path, capsys):
    assert main(["check", str(EXAMPLES / "ralston.py")]) == 0
    out = capsys.readouterr().out
    assert re.search(r"convergence order \(f64\) +pass +2\.007", out) and "free fall (f32)" in out
    assert "12 of 12 checks passed or described, 0 failed" in out
    wrong = tmp_path / "wrong.py"   # Ralston declared third order with one evaluation
    wrong.write_text((EXAMPLES / "ralston.py").read_text().replace('"ralston"', '"wrong"')
                     .replace("order, evaluations = 2, 2", "order, evaluations = 3, 1"))
    assert main(["check", str(wrong), "--precision", "f64"]) == 5
    out = capsys.readouterr().out
    assert re.search(r"convergence order \(f64\) +FAIL +2\.007 +3 \+- 0\.3", out)
    assert re.search(r"evaluations per step +FAIL +2 +1 \(declared\)", out)
    assert "2 failed" in out


def test_the_sloped_plane_holds_the_cloth_above_it(tmp_path):
    rows = check_constraint(str(EXAMPLES / "sloped_plane.py"), {"normal": [0.2, 1, 0]})
    assert failures(rows) == [], format_table(rows)
    scene = tmp_path / "slope.yaml"   # lists from YAML reach the plugin's model, positions checked
    scene.write_text(textwrap.dedent(f"""\
        dt: 0.001
        bodies: [{{type: cloth, resolution: [5, 5], size: [0.4, 0.4], position: [0, 0.1, 0],
                  orientation: horizontal}}]
        constraints: [{{type: {EXAMPLES / 'sloped_plane.py'}, normal: [0.2, 1, 0], offset: -0.05}}]
        """))
    sim = sandbox.Simulation(scene, precision="f64")
    sim.step(500)
    x = sim.positions()
    n = [0.2 / math.hypot(0.2, 1), 1 / math.hypot(0.2, 1), 0]
    heights = x @ n
    assert heights.min() >= -0.05 - 1e-9 and heights.min() < -0.05 + 1e-3   # resting on the plane
    assert sim.constraint_residual < 1e-9
    with pytest.raises(sandbox.SceneError, match=r"normal.*expected"):
        sandbox.load_scene({"dt": 0.001, "bodies": [{"type": "cloth", "resolution": [3, 3]}],
                            "constraints": [{"type": str(EXAMPLES / "sloped_plane.py"), "normal": [0, 1]}]})


@pytest.fixture
def installed_extras(tmp_path):
    """The example package pip-installed (editable, from a copy) into the running venv, uninstalled after."""
    source = tmp_path / "extras_package"
    shutil.copytree(EXAMPLES / "extras_package", source)
    pip = [sys.executable, "-m", "pip", "-q", "--disable-pip-version-check"]
    subprocess.run(pip + ["install", "--no-deps", "--no-build-isolation", "--no-index", "-e", str(source)],
                   check=True, capture_output=True)
    import importlib
    importlib.invalidate_caches()
    sys.path.insert(0, str(source))   # the running process: the editable finder is read at start-up
    try:
        yield source
    finally:
        sys.path.remove(str(source))
        subprocess.run(pip + ["uninstall", "-y", "cloth-sandbox-extras"], check=True, capture_output=True)
        for name in [m for m in sys.modules if m.startswith("sandbox_extras")]:
            del sys.modules[name]


def test_the_entry_point_package_installs_and_both_plugins_run(installed_extras):
    registries = [sandbox.Registry(kind, base, {}, f"cloth_sandbox.{kind}s")
                  for kind, base in (("integrator", sandbox.Integrator), ("constraint", sandbox.Constraint))]
    assert "kutta3" in registries[0].names() and "box" in registries[1].names()
    kutta = registries[0].get("kutta3")
    assert registries[0].origin("kutta3") == "entry point (cloth-sandbox-extras)"
    assert measure_order(kutta, dt=0.04) == pytest.approx(3.0, abs=0.1)
    box = registries[1].get("box")
    sim = sandbox.Simulation({"dt": 0.001, "integrator": "rk4", "bodies": [
        {"type": "particles", "particles": [{"position": [0, 0.5, 0], "velocity": [3, 0, 0]}]}],
        "constraints": [{"type": f"{box.__module__}:Box", "lower": [-1, 0, -1], "upper": [0.2, 2, 1]}]},
        precision="f64")
    sim.step(200)
    assert sim.positions()[0, 0] == pytest.approx(0.2, abs=1e-12)   # stopped at the box's wall
    out = subprocess.run([sys.executable, "-m", "sandbox", "plugins"], capture_output=True, text=True, check=True)
    assert "kutta3" in out.stdout and "entry point (cloth-sandbox-extras): sandbox_extras.box:Box" in out.stdout


# --------------------------------------------------------------------------- the guide

GUIDE = (EXAMPLES.parent.parent / "docs" / "plugins.md").read_text()


def test_the_guide_copies_the_contracts_attributes_and_examples_from_their_sources():
    from sandbox.plugin_docs import render

    assert render(GUIDE) == GUIDE, "docs/plugins.md is stale: run python -m sandbox.plugin_docs"
    for item in ("## The integrator contract (I1–I", "## The constraint contract (C1–C", "```text\nn, n_springs",
                 "<!-- generated: file examples/plugins/sloped_plane.py -->"):
        assert item in GUIDE
    readme = (EXAMPLES.parent.parent / "README.md").read_text()
    assert "(docs/plugins.md)" in readme


# --------------------------------------------------------------------------- the scaffold


@pytest.mark.parametrize("kind", ["integrator", "constraint"])
def test_new_writes_a_plugin_a_scene_and_a_test_that_pass(kind, tmp_path, capsys):
    import importlib.util

    name = f"my_{kind}"
    assert main(["new", kind, name, "--folder", str(tmp_path)]) == 0
    files = [tmp_path / f"{name}.py", tmp_path / f"{name}.yaml", tmp_path / f"test_{name}.py"]
    assert all(f.is_file() for f in files) and f"wrote {files[0]}" in capsys.readouterr().out
    assert main(["validate", str(files[1])]) == 0            # the scene runs the plugin for a few steps
    assert f"{files[1]}: ok" in capsys.readouterr().out
    spec = importlib.util.spec_from_file_location(f"test_{name}", files[2])
    tests = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tests)
    for test in [getattr(tests, t) for t in dir(tests) if t.startswith("test_")]:
        test()                                                # the generated pytest file's tests pass
    assert main(["new", kind, name, "--folder", str(tmp_path)]) == 2   # never overwrites
    assert "not overwriting" in capsys.readouterr().err
    assert main(["new", kind, "Bad-Name", "--folder", str(tmp_path)]) == 2
