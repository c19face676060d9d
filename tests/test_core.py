"""Scene loading, cloth layout, forces, plugins and the Python API contract."""

import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

import sandbox
from sandbox.build import build_arrays


def cloth(**kw):
    body = {"type": "cloth", "size": [2.0, 1.0], "resolution": [5, 3], "mass": 1.5, "position": [0, 1, 0]}
    body.update(kw)
    return {"dt": 1e-3, "bodies": [body]}


# -- scenes -----------------------------------------------------------------------


def test_scene_defaults():
    scene = sandbox.load_scene({"dt": 0.01, "bodies": [{"type": "particles", "particles": [{"position": [1, 2, 3]}]}]})
    assert scene.gravity == (0.0, -9.81, 0.0)
    assert scene.drag == 0.0
    assert scene.integrator.name == "symplectic_euler"
    p = scene.bodies[0].particles[0]
    assert (p.velocity, p.mass, p.pinned) == ((0.0, 0.0, 0.0), 1.0, False)


def test_scene_from_yaml_file_reads_1e_minus_3_as_a_number(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("dt: 1e-3\nintegrator: {name: rk4}\nbodies:\n  - {type: cloth, resolution: [4, 4]}\n")
    scene = sandbox.load_scene(path)
    assert scene.dt == 1e-3
    assert scene.integrator.name == "rk4"
    assert scene.name == "s"


def test_scene_errors_name_the_key_path_and_line(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(textwrap.dedent("""\
        dt: 0.001
        gravty: [0, -9.81, 0]
        bodies:
          - type: particles
            particles:
              - {position: [0, 0, 0]}
              - {position: [1, 0, 0]}
            springs:
              - {i: 0, j: 1, ks: -5}
        """))
    with pytest.raises(sandbox.SceneError) as info:
        sandbox.load_scene(path)
    issues = {i.path: i for i in info.value.issues}
    assert issues["gravty"].line == 2 and "did you mean 'gravity'" in issues["gravty"].message
    assert issues["bodies[0].springs[0].ks"].line == 9
    assert "> 0" in issues["bodies[0].springs[0].ks"].message
    assert str(path) in str(info.value)


def test_spring_index_out_of_range_is_an_error():
    with pytest.raises(sandbox.SceneError, match=r"bodies\[0\]\.springs\[0\]\.j: particle index 7"):
        sandbox.load_scene({"dt": 0.1, "bodies": [{"type": "particles", "particles": [{"position": [0, 0, 0]}],
                                                  "springs": [{"i": 0, "j": 7, "ks": 1.0}]}]})


def test_cloth_layout_is_row_major_from_top_left():
    arrays = build_arrays(sandbox.load_scene(cloth(pins=["top_left", "top_right", 7])))
    x = arrays.positions
    assert len(x) == 15
    np.testing.assert_allclose(x[0], [-1.0, 1.5, 0.0])      # top-left
    np.testing.assert_allclose(x[4], [1.0, 1.5, 0.0])       # nx - 1 = top-right
    np.testing.assert_allclose(x[10], [-1.0, 0.5, 0.0])     # bottom-left
    np.testing.assert_allclose(arrays.masses, 0.1)
    assert np.flatnonzero(arrays.pinned).tolist() == [0, 4, 7]
    # 5x3 grid: structural 4*3 + 5*2, shear 2*4*2, bending 3*3 + 5*1
    assert len(arrays.springs) == 22 + 16 + 14
    assert arrays.bodies[0].triangles.shape == (2 * 4 * 2, 3)


def test_horizontal_cloth_lies_in_xz_plane_and_edges_pin():
    arrays = build_arrays(sandbox.load_scene(cloth(orientation="horizontal", pins=["top_edge"])))
    np.testing.assert_allclose(arrays.positions[:, 1], 1.0)
    assert np.ptp(arrays.positions[:, 2]) == pytest.approx(1.0)
    assert np.flatnonzero(arrays.pinned).tolist() == [0, 1, 2, 3, 4]


# -- forces ------------------------------------------------------------------------


def spring_pair(model="hooke", ks=10.0, kd=0.0, v1=(0, 0, 0)):
    return {"dt": 1e-3, "gravity": [0, 0, 0], "bodies": [{"type": "particles", "particles": [
        {"position": [0, 0, 0], "mass": 2.0}, {"position": [0, 1.5, 0], "velocity": list(v1), "mass": 1.0}],
        "springs": [{"i": 0, "j": 1, "ks": ks, "kd": kd, "rest_length": 0.5, "model": model}]}]}


@pytest.mark.parametrize("model,expected", [("hooke", 10.0 * 1.0), ("strain", 10.0 * 1.0 / 0.5)])
def test_spring_force_models(model, expected):
    sim = sandbox.Simulation(spring_pair(model), precision="f64")
    system = sim.system
    system.eval_acceleration(system.x, system.v, system.a)
    a = system.a.to_numpy()
    np.testing.assert_allclose(a[0], [0, expected / 2.0, 0])   # pulled towards j, mass 2
    np.testing.assert_allclose(a[1], [0, -expected / 1.0, 0])


def test_damper_force_along_the_spring():
    # relative velocity (1, 2, 0); only its component along r = +y is damped
    sim = sandbox.Simulation(spring_pair(ks=1e-9, kd=3.0, v1=(1.0, 2.0, 0.0)), precision="f64")
    system = sim.system
    system.eval_acceleration(system.x, system.v, system.a)
    a = system.a.to_numpy()
    np.testing.assert_allclose(a[1], [0, -3.0 * 2.0, 0], atol=1e-8)
    np.testing.assert_allclose(a[0], [0, 3.0 * 2.0 / 2.0, 0], atol=1e-8)


def test_pinned_particles_feel_no_force_and_coincident_ends_make_no_nan():
    scene = {"dt": 1e-3, "bodies": [{"type": "particles", "particles": [
        {"position": [0, 0, 0], "pinned": True}, {"position": [0, 0, 0]}, {"position": [1, 0, 0], "pinned": True}],
        "springs": [{"i": 0, "j": 1, "ks": 100.0, "rest_length": 0.2}, {"i": 0, "j": 2, "ks": 5.0}]}]}
    sim = sandbox.Simulation(scene, precision="f64")
    system = sim.system
    system.eval_acceleration(system.x, system.v, system.a)
    # coincident ends: no direction, so no spring force; only gravity acts on particle 1
    np.testing.assert_array_equal(system.a.to_numpy(), [[0, 0, 0], [0, -9.81, 0], [0, 0, 0]])
    sim.step(10)
    x = sim.positions()
    assert np.isfinite(x).all()
    np.testing.assert_array_equal(x[[0, 2]], [[0, 0, 0], [1, 0, 0]])


def test_energy_terms():
    scene = spring_pair(ks=10.0)
    scene["gravity"] = [0, -10.0, 0]
    sim = sandbox.Simulation(scene, precision="f64")
    e = sim.energy()
    assert e["spring"] == pytest.approx(0.5 * 10.0 * 1.0 ** 2)
    assert e["gravity"] == pytest.approx(1.0 * 10.0 * 1.5)
    assert e["kinetic"] == 0.0
    assert e["total"] == pytest.approx(e["spring"] + e["gravity"])



@pytest.mark.parametrize("scene", ["strain pair", "tear.yaml", "cape.yaml"])
def test_initial_energy_on_the_host_is_the_reductions(scene):
    # ParticleSystem.initial_energy (the divergence check's energy scale, without a kernel) against the
    # device's reduction of the same state: strain springs, moving particles, pins (which do not move),
    # springs that tear; the scenes' cloths start at rest, so they are shaken and stretched first
    from sandbox.scene import load_scene

    root = Path(__file__).resolve().parents[1]
    spec = spring_pair("strain", ks=7.0, v1=(0.3, -2.0, 1.0)) if scene == "strain pair" else load_scene(
        root / "scenes" / scene)
    system = sandbox.Simulation(spec, precision="f64").system
    if scene == "strain pair":
        start = system.initial_energy()
        assert start["kinetic"] == pytest.approx(0.5 * 1.0 * (0.3 ** 2 + 2.0 ** 2 + 1.0 ** 2))
        assert start["spring"] == pytest.approx(0.5 * 7.0 / 0.5 * 1.0 ** 2)
    else:
        rng = np.random.default_rng(3)
        arrays = system.arrays
        arrays.positions = arrays.positions + rng.normal(0.0, 0.01, arrays.positions.shape)
        arrays.velocities = rng.normal(0.0, 1.0, arrays.velocities.shape)
        system.reset()   # the state uploaded again from the arrays
        start = system.initial_energy()
        assert start["kinetic"] > 0.1 and start["spring"] > 1e-3
    device = system.energy()
    assert start["kinetic"] == pytest.approx(device["kinetic"], rel=1e-12)
    assert start["spring"] == pytest.approx(device["spring"], rel=1e-12)

# -- API ---------------------------------------------------------------------------


@pytest.mark.parametrize("precision", ["f32", "f64"])
def test_positions_read_and_written_in_one_launch_match_the_field(precision):
    # ParticleSystem.read_positions / write_positions (what the export's two processes send each frame)
    sim = sandbox.Simulation(cloth(pins=["top_edge"]), precision=precision)
    sim.step(20)
    system = sim.system
    x = system.read_positions()
    assert x.dtype == system.x.to_numpy().dtype and x.shape == (15, 3)
    np.testing.assert_array_equal(x, system.x.to_numpy())
    out = np.zeros_like(x)
    assert system.read_positions(out) is out and np.array_equal(out, x)
    moved = x + np.arange(45, dtype=np.float64).reshape(15, 3) * 1e-3
    system.write_positions(moved)
    np.testing.assert_array_equal(system.x.to_numpy(), moved.astype(x.dtype))
    np.testing.assert_array_equal(system.read_positions(), moved.astype(x.dtype))
    with pytest.raises(ValueError, match="15 x 3"):
        system.write_positions(np.zeros((14, 3)))


@pytest.mark.parametrize("precision", ["f32", "f64"])
def test_uploads_of_a_batch_fill_their_fields_in_one_kernel_as_from_numpy_would(precision, monkeypatch):
    import taichi as ti
    from sandbox import kernels, runtime

    sandbox.Simulation(cloth(), precision=precision)   # (the runtime in this precision)
    fp, rng = runtime.float_type(), np.random.default_rng(3)
    made = []
    real = kernels._fill_kernel
    monkeypatch.setattr(kernels, "_fill_kernel", lambda specs, serial: made.append(specs) or real(specs, serial))
    seen = []
    with runtime.batch():
        fields = [ti.field(fp, 5), ti.field(ti.i8, 4), ti.Vector.field(3, fp, 4), ti.Vector.field(2, ti.i32, 3),
                  ti.Matrix.field(3, 3, fp, 2), ti.field(fp, (2, 3)), ti.Vector.field(3, fp, (2, 2)),
                  ti.Matrix.field(2, 3, fp, (3, 2)), ti.field(ti.f64, 2)]
        values = [rng.normal(size=5), rng.integers(-128, 128, 4), rng.normal(size=(4, 3)), rng.integers(-9, 9, (3, 2)),
                  rng.normal(size=(2, 3, 3)), rng.normal(size=(2, 3)), rng.normal(size=(2, 2, 3)),
                  rng.normal(size=(3, 2, 2, 3)), np.array([0.1, 1 / 3])]
        runtime.write(lambda: seen.append(fields[0].to_numpy()))   # a job: after the uploads
        for field, value in zip(fields, values):
            runtime.upload(field, value)
    assert len(made) == 1 and len(made[0]) == len(fields)
    for field, value in zip(fields, values):
        got = field.to_numpy()
        np.testing.assert_array_equal(got, value.astype(got.dtype))
    np.testing.assert_array_equal(seen[0], values[0].astype(seen[0].dtype))
    runtime.upload(fields[0], np.arange(5.0))   # outside a batch: at once
    np.testing.assert_array_equal(fields[0].to_numpy(), np.arange(5.0))
    with pytest.raises(ValueError, match=r"values of shape \(4,\) for a field of shape \(5,\)"):
        kernels.fill([(fields[0], np.zeros(4))])
    shape_of = r"values of shape \(4, 2\) for a field of shape \(4,\) with elements of shape \(3,\)"
    with pytest.raises(ValueError, match=shape_of):
        with runtime.batch():   # refused where it is queued
            runtime.upload(fields[2], np.zeros((4, 2)))


def test_the_line_wrapper_of_source_positions_wraps_as_textwrap_does():
    # Taichi's frontend wraps each source line and its caret underline at 80 columns (rule 8)
    import textwrap

    from taichi.lang.ast import ast_transformer_utils

    from sandbox.kernels import LineWrapper

    sandbox.init()
    assert ast_transformer_utils.TextWrapper is LineWrapper
    lines = [line for path in sorted(Path(sandbox.__file__).parent.rglob("*.py")) for line in path.read_text().split("\n")]
    hints = [" " * (i % 40) + "^" * (i % 7) + " " * (len(line) - i % 40 - i % 7) for i, line in enumerate(lines)]
    odd = ["", " ", " " * 81, "  x  ", "\tx = 1", "x\t", "x\u00a0 ", "\u00a0", "a" * 80, "a" * 81, "^" * 85, "x\r",
           "é  ", "Hello. world", "w " * 40, "w " * 41, "a-b " * 25]
    ours, theirs = LineWrapper(width=80), textwrap.TextWrapper(width=80)
    assert sum(len(line) > 80 for line in lines) > 10   # some lines go through textwrap
    for text in lines + hints + odd:
        assert ours.wrap(text) == theirs.wrap(text), repr(text)
    indented = LineWrapper(width=80, initial_indent="> ")
    assert indented.wrap("x") == textwrap.TextWrapper(width=80, initial_indent="> ").wrap("x") == ["> x"]


def test_simulations_coexist():
    a = sandbox.Simulation(cloth(pins=["top_edge"]), integrator="verlet")
    b = sandbox.Simulation(cloth(pins=["top_edge"]), integrator="rk4")
    a.step(50)
    assert b.time == 0.0 and a.time == pytest.approx(0.05)
    np.testing.assert_array_equal(b.positions(), build_arrays(b.scene).positions.astype(np.float32))
    b.step(50)
    assert np.abs(a.positions() - b.positions()).max() < 1e-3
    assert a.positions().dtype == np.float64 and a.positions().shape == (15, 3)


def test_unknown_integrator_lists_names_with_did_you_mean():
    with pytest.raises(sandbox.PluginError, match="did you mean 'rk4'.*Available: .*symplectic_euler"):
        sandbox.integrator_class("rk44")
    with pytest.raises(sandbox.SceneError, match="integrator.*did you mean 'verlet'"):
        sandbox.Simulation({**cloth(), "integrator": "verlett"})


def test_integrator_parameters_from_scene_reach_the_constructor(tmp_path):
    plugin = tmp_path / "theta.py"
    plugin.write_text(textwrap.dedent("""\
        import sandbox
        from integrators.symplectic import SymplecticEuler

        @sandbox.register_integrator("scaled_euler")
        class ScaledEuler(SymplecticEuler):
            '''Symplectic Euler with a time scale, to test parameters.'''
            def __init__(self, scale=1.0):
                self.scale = scale
            def step(self, system, dt):
                super().step(system, dt * self.scale)
        """))
    sim = sandbox.Simulation({**cloth(), "integrator": {"name": f"{plugin}:ScaledEuler", "scale": 0.5}})
    assert sim.integrator.scale == 0.5
    with pytest.raises(sandbox.SceneError, match=r"integrator 'scaled_euler' has no parameter 'stiff' "
                                                 r"\(its parameters: scale\)"):
        sandbox.Simulation({**cloth(), "integrator": {"name": "scaled_euler", "stiff": 2}})


RALSTON = '''
import sandbox

@sandbox.register_integrator("ralston")
class Ralston(sandbox.ExplicitRK):
    """Ralston's second-order method (minimum error bound RK2)."""
    order, evaluations = 2, 2
    tableau = sandbox.ButcherTableau.of(a=[[0, 0], ["2/3", 0]], b=["1/4", "3/4"], c=[0, "2/3"])
'''


def test_user_file_plugin_by_tableau_alone(tmp_path):
    from sandbox.testing import measure_order
    path = tmp_path / "ralston.py"
    path.write_text(RALSTON)
    cls = sandbox.integrator_class(str(path))
    assert cls.__name__ == "Ralston" and "ralston" in sandbox.integrators()
    assert measure_order("ralston") == pytest.approx(2.0, abs=0.2)
    assert any(p.name == "ralston" and p.origin.startswith("file") for p in sandbox.integrator_plugins())


def test_entry_point_plugin(tmp_path, monkeypatch):
    pkg = tmp_path / "ep_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(RALSTON.replace('"ralston"', '"ralston_ep"'))
    dist = tmp_path / "ep_pkg-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: ep-pkg\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[cloth_sandbox.integrators]\nralston_ep = ep_pkg:Ralston\n"
                                          "broken = ep_pkg_missing:Nope\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    registry = sandbox.Registry("integrator", sandbox.Integrator, {}, "cloth_sandbox.integrators")
    assert {"ralston_ep", "broken"} <= set(registry.names())
    assert registry.get("ralston_ep").tableau.c == (0.0, 2.0 / 3.0)
    with pytest.warns(RuntimeWarning, match="ep_pkg_missing"):
        infos = registry.infos()
    assert [i.name for i in infos] == ["ralston_ep"] and infos[0].origin == "entry point (ep-pkg)"


@pytest.mark.parametrize("a,b,c,match", [
    ([[0, 1], [0, 0]], [0.5, 0.5], [0, 0], "strictly lower"),
    ([[0, 0], [1, 0]], [0.5, 0.6], [0, 1], "sum to 1"),
    ([[0, 0], [1, 0]], [0.5, 0.5], [0, 0.5], "row of 'a' must sum"),
])
def test_butcher_tableau_checks_itself(a, b, c, match):
    with pytest.raises(ValueError, match=match):
        sandbox.ButcherTableau.of(a, b, c)


def test_unknown_arch_and_precision_are_errors():
    with pytest.raises(ValueError, match="unknown arch"):
        sandbox.init("tpu")
    with pytest.raises(ValueError, match="precision"):
        sandbox.init("cpu", "f16")


def test_diverging_simulation_raises_with_time_integrator_and_dt():
    from sandbox.testing import oscillator_scene
    sim = sandbox.Simulation(oscillator_scene(ks=400.0, dt=0.05), integrator="explicit_euler")
    with pytest.raises(sandbox.Diverged) as info:
        sim.step(5000)
    err = info.value
    assert err.integrator == "explicit_euler" and err.dt == 0.05 and 0 < err.time < 250
    assert "smaller dt" in str(err)
    stable = sandbox.Simulation(oscillator_scene(ks=400.0, dt=0.05), integrator="symplectic_euler")
    stable.step(5000)
    assert math.isfinite(stable.energy()["total"])


def test_steady_wind_drags_a_particle_to_the_air_speed(integrator):
    # a = coupling (u - v): v(t) = u (1 - exp(-c t)) along the wind direction
    scene = {"dt": 1e-3, "gravity": [0, 0, 0], "wind": {"direction": [3, 0, 4], "speed": 2.0, "coupling": 1.5},
             "bodies": [{"type": "particles", "particles": [{"position": [0, 0, 0]}, {"position": [1, 0, 0],
                                                                                      "pinned": True}]}]}
    sim = sandbox.Simulation(scene, precision="f64", integrator=integrator)
    sim.step(1000)
    speed = 2.0 * (1 - math.exp(-1.5))
    tol = 2e-3 if sandbox.integrator_class(integrator).order == 1 else 1e-6
    np.testing.assert_allclose(sim.velocities()[0], [0.6 * speed, 0, 0.8 * speed], rtol=tol, atol=1e-12)
    np.testing.assert_array_equal(sim.positions()[1], [1, 0, 0])   # pinned particles feel no wind


def test_set_integrator_takes_a_configured_instance_and_api_errors_are_plain():
    from integrators.rk import RK4
    sim = sandbox.Simulation({"dt": 1e-3, "gravity": [0, -1, 0], "bodies": [
        {"type": "particles", "particles": [{"position": [0, 0, 0]}]}]}, precision="f64")
    instance = RK4()
    sim.set_integrator(instance)
    assert sim.integrator is instance and sim.integrator_name == "rk4"
    sim.step(1000)
    assert sim.positions()[0, 1] == pytest.approx(-0.5, rel=1e-9)
    with pytest.raises(TypeError, match="bad parameters for integrator 'rk4'"):
        sim.set_integrator("rk4", stiff=True)
