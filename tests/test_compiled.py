"""The compiled step against the Python-level path, and the grid force path against the general one."""

from pathlib import Path

import numpy as np
import pytest

import sandbox
from sandbox.build import build_arrays
from sandbox.forces import STRIP_COLUMNS, _remainder_lanes, grid_strips
from sandbox.system import ParticleSystem


def small_cloth(model="strain", nx=5, ny=4):
    springs = {family: {"ks": 40.0 + 7.0 * k, "kd": 0.3 + 0.1 * k, "model": model}
               for k, family in enumerate(("structural", "shear", "bending"))}
    return {"dt": 1e-3, "gravity": [0.0, -9.81, 0.0], "drag": 0.05,
            "bodies": [{"type": "cloth", "size": [0.8, 0.6], "resolution": [nx, ny], "mass": 0.3,
                        "position": [0.0, 1.0, 0.0], "springs": springs, "pins": ["top_left"]}]}


def perturbed(system, seed=3):
    rng = np.random.default_rng(seed)
    x = system.arrays.positions + rng.normal(scale=0.02, size=(system.n, 3))
    v = rng.normal(scale=0.5, size=(system.n, 3))
    system.x.from_numpy(x)
    system.v.from_numpy(v)
    return x, v


def example_accelerations(x, v, nx, ny, quad, spring_y, dashpot, mass, pinned, gravity):
    """Taichi's mass_spring_3d_ggui.py force, particle by particle, in numpy (no drag: it is a factor there)."""
    a = np.zeros_like(x)
    index = lambda i, j: j * nx + i
    offsets = [(i, j) for i in range(-2, 3) for j in range(-2, 3) if (i, j) != (0, 0) and abs(i) + abs(j) <= 2]
    for j in range(ny):
        for i in range(nx):
            p = index(i, j)
            if pinned[p]:
                continue
            force = np.zeros(3)
            for di, dj in offsets:
                if 0 <= i + di < nx and 0 <= j + dj < ny:
                    q = index(i + di, j + dj)
                    x_ij, v_ij = x[p] - x[q], v[p] - v[q]
                    d = x_ij / np.linalg.norm(x_ij)
                    original = quad * np.hypot(di, dj)
                    force += -spring_y * d * (np.linalg.norm(x_ij) / original - 1)   # spring
                    force += -np.dot(v_ij, d) * d * dashpot * quad                   # dashpot
            a[p] = force / mass + gravity
    return a


def test_grid_path_equals_general_path_and_the_taichi_example():
    sandbox.init("cpu", "f64")
    scene = sandbox.load_scene(small_cloth())
    arrays = build_arrays(scene)
    results = []
    for grid in (True, False):
        system = ParticleSystem(arrays, scene.gravity, 0.0, grid=grid)
        assert bool(system.grids) == grid
        x, v = perturbed(system)
        system.eval_acceleration(system.x, system.v, system.a)
        results.append(system.a.to_numpy())
    for other in results[1:]:
        np.testing.assert_allclose(other, results[0], rtol=1e-12, atol=1e-12)
    assert np.abs(results[0]).max() > 10.0   # the perturbation does stretch the springs

    # the example's cloth: one Young-like modulus for every spring (strain model) and a dashpot
    spring_y, dashpot, quad = 40.0, 2.0, 0.2
    springs = {f: {"ks": spring_y, "kd": dashpot * quad, "model": "strain"} for f in ("structural", "shear", "bending")}
    cloth = small_cloth(nx=5, ny=5)
    cloth["bodies"][0].update(size=[4 * quad, 4 * quad], springs=springs)
    scene = sandbox.load_scene(cloth)
    system = ParticleSystem(build_arrays(scene), scene.gravity, 0.0)
    x, v = perturbed(system, seed=5)
    system.eval_acceleration(system.x, system.v, system.a)
    mass = 0.3 / 25
    expected = example_accelerations(x, v, 5, 5, quad, spring_y, dashpot, mass, system.arrays.pinned,
                                     np.array(scene.gravity))
    np.testing.assert_allclose(system.a.to_numpy(), expected, rtol=1e-10, atol=1e-10)


def test_the_grid_strips_cover_the_cloth_and_leave_whole_vectors_where_they_can():
    for nx in range(1, 600):
        strips, columns = grid_strips(nx)
        assert columns <= STRIP_COLUMNS and (strips - 1) * columns < nx <= strips * columns, nx
    # a cloth of whole vectors, up to two strips' width: no spring left to a scalar remainder
    assert [nx for nx in range(16, 2 * STRIP_COLUMNS + 1, 8) if _remainder_lanes(nx, *grid_strips(nx))] == []
    assert _remainder_lanes(32, 1, 32) == 27   # (in one strip, of the row's 187 springs)


@pytest.mark.parametrize("nx, ny", [(2 * STRIP_COLUMNS + 9, 4), (2, 3)])
def test_the_vectorised_strips_give_the_per_particle_grid_path_and_the_general_path(nx, ny):
    # (and the general path's vectorised chunks give its one loop over the springs)
    # (2 * STRIP_COLUMNS + 9, 4): three strips (one between two, the last narrower), rows with neighbours on all
    # sides; (2, 3): narrow
    assert grid_strips(nx)[0] == (3 if nx > 2 else 1)
    sandbox.init("cpu", "f64")
    scene = sandbox.load_scene(small_cloth(nx=nx, ny=ny))
    arrays = build_arrays(scene)
    rng = np.random.default_rng(nx)
    dx, dv = rng.normal(size=(len(arrays.positions), 3)), rng.normal(size=(len(arrays.positions), 3))
    results = {}
    for path in ("strips", "per particle", "general", "general, one loop"):
        general = path.startswith("general")
        system = ParticleSystem(arrays, scene.gravity, 0.05, grid=not general)
        if path == "per particle":
            system.grid_strips = False   # (read when the kernels compile: the GPU's path)
            system._allocate_grid_force()
        if path == "general, one loop":
            system.serial_forces = False   # one (parallel) loop over the springs, not chunks of STRIP
        assert bool(system.grids) == (not general) and system.grid_strips == (path != "per particle")
        perturbed(system, seed=nx)
        system.eval_acceleration(system.x, system.v, system.a)
        out = [system.a.to_numpy()]
        fields = [system.vector_field() for _ in range(3)]
        fields[0].from_numpy(dx)
        fields[1].from_numpy(dv)
        for definite in (False, True):
            system.eval_force_differential(system.x, system.v, fields[0], fields[1], fields[2], definite=definite)
            out.append(fields[2].to_numpy())
        results[path] = out
    assert np.abs(results["strips"][0]).max() > 10.0 and np.abs(results["strips"][1]).max() > 10.0
    for path in ("per particle", "general"):
        for got, want in zip(results["strips"], results[path]):   # round-off of the sums' order
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.abs(want).max())
    for got, want in zip(results["general"], results["general, one loop"]):   # (a parallel loop rounds apart)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.abs(want).max())


CAPE = Path(__file__).resolve().parent.parent / "scenes" / "cape.yaml"


def cape(**kwargs):
    sim = sandbox.Simulation(CAPE, precision="f64", **kwargs)
    sim.check_interval = 10 ** 9
    return sim


@pytest.mark.parametrize("method", ["verlet"])
def test_compiled_frame_and_step_modes_match_the_python_path_on_the_cape(method):
    # pins on an orbit, a moving capsule and the ground, distance constraints, wind gusts, drag
    runs = {}
    for mode in ("python", "frame", "step"):
        sim = cape(integrator=method, fused=mode != "python")
        if mode == "step":
            sim.system.serial_forces = False   # parallel loops, a launch per step and per pass
        sim.step(90)
        assert sim.runs_fused == (mode != "python")
        if mode != "python":
            assert sim._compiled.frame_mode == (mode == "frame")
        runs[mode] = (sim.positions(), sim.velocities(), sim.time, sim.constraint_iterations)
    x, v, t, used = runs["python"]
    assert np.ptp(x, axis=0).max() > 0.5 and np.abs(v).max() > 0.5   # the cape moved
    for mode in ("frame", "step"):
        np.testing.assert_allclose(runs[mode][0], x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(runs[mode][1], v, rtol=0, atol=1e-6)
        assert runs[mode][2] == t and runs[mode][3] == used == 6


class Rule38(sandbox.ExplicitRK):
    """Kutta's 3/8 rule: stage 3 reads stages 0-2, so the stage loop keeps derivatives for later."""

    order, evaluations = 4, 4
    tableau = sandbox.ButcherTableau.of(a=[[0, 0, 0, 0], ["1/3", 0, 0, 0], ["-1/3", 1, 0, 0], [1, -1, 1, 0]],
                                        b=["1/8", "3/8", "3/8", "1/8"], c=[0, "1/3", "2/3", 1])


@pytest.mark.parametrize("method", ["midpoint", Rule38, "velocity_verlet"])
def test_the_stage_loop_gives_the_plan_stage_by_stage(method):
    # frame mode runs the stages in a runtime loop around one force evaluation (ExplicitRK and
    # velocity Verlet); the Python path runs the plan (the stages unrolled), and both compute the
    # same operations in the same order
    # (gusty wind: a force that depends on the stage's time)
    scene = dict(small_cloth(), wind={"direction": [1.0, 0.0, 0.4], "speed": 3.0, "coupling": 0.8, "gust": 0.6,
                                      "gust_frequency": 5.0})
    runs = []
    for fused in (True, False):
        sim = sandbox.Simulation(scene, precision="f64", fused=fused)
        sim.set_integrator(method if isinstance(method, str) else method())
        assert sim.runs_fused == fused and sim.integrator._looped()
        x0, _ = perturbed(sim.system)
        sim.step(200)
        runs.append((sim.positions(), sim.velocities()))
    (x, v), (x_plan, v_plan) = runs
    assert np.abs(x - x0).max() > 0.01   # it moved
    np.testing.assert_allclose(x, x_plan, rtol=0, atol=1e-12)
    np.testing.assert_allclose(v, v_plan, rtol=0, atol=1e-10)


def test_switching_back_to_an_integrator_reuses_its_compiled_step_and_forgets_its_history():
    runs = []
    for keep in (True, False):
        sim = sandbox.Simulation(small_cloth(), precision="f64", integrator="verlet")
        perturbed(sim.system)
        sim.step(20)
        verlet, compiled = sim.integrator, sim._compiled
        sim.set_integrator("verlet")   # the one running: kept as it is
        assert sim.integrator is verlet and sim._compiled is compiled
        sim.set_integrator("symplectic_euler")
        sim.step(20)
        if not keep:
            sim._kept.clear()   # a fresh Verlet, bound and compiled anew
        sim.set_integrator("verlet")
        assert (sim.integrator is verlet) == keep
        sim.step(20)
        assert (sim._compiled is compiled) == keep
        runs.append((sim.positions(), sim.velocities()))
    # a kept Verlet starts from the state as a new one does (no history from before the switch)
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


@pytest.mark.parametrize("fused", [True, False])
def test_a_dragged_particle_follows_the_hand_on_both_paths(fused):
    sim = sandbox.Simulation(small_cloth(), precision="f64", fused=fused)
    p = 7
    runner_start = sim.positions()[p]
    sim.system.inv_mass[p] = 0.0      # held, as Interaction.grab does
    goal = runner_start + np.array([0.1, 0.05, 0.2])
    sim.step(10, drag=(p, runner_start, goal))
    np.testing.assert_allclose(sim.positions()[p], goal, atol=1e-12)
    np.testing.assert_allclose(sim.velocities()[p], (goal - runner_start) / (10 * sim.dt), atol=1e-9)
    assert sim.runs_fused == fused
    sim.step(1)                       # let go (still held: it coasts at the hand's velocity)
    speed = (goal - runner_start) / (10 * sim.dt)
    np.testing.assert_allclose(sim.positions()[p], goal + sim.dt * speed, atol=1e-12)


def test_step_checks_its_argument_and_a_diverged_simulation_refuses_to_step():
    sim = sandbox.Simulation(small_cloth(), precision="f64")
    for bad, error in ((2.5, TypeError), ("3", TypeError), (True, TypeError), (-1, ValueError)):
        with pytest.raises(error):
            sim.step(bad)
    sim.step(np.int64(2))
    for bad in (0.0, -1e-3, float("nan"), float("inf")):
        with pytest.raises(ValueError):
            sim.dt = bad
    sim.system.scale_springs(1e9, 0.0)   # far past the stability limit
    with pytest.raises(sandbox.Diverged):
        sim.step(2000)
    with pytest.raises(sandbox.Diverged, match="reset"):
        sim.step(1)
    sim.reset()
    sim.system.scale_springs(1.0, 1.0)
    sim.step(5)
    assert sim.system.state_is_finite()


@pytest.mark.parametrize("interval, call", [(32, 5000), (7, 5)])
def test_the_compiled_frame_checks_divergence_on_the_steps_the_python_path_does(interval, call):
    # the frame kernel measures the state every check_interval steps (counted across calls) and stops
    # after the check that finds it diverged: the same step, time and state as the host's checks
    from sandbox.testing import oscillator_scene
    seen = []
    for fused in (True, False):
        sim = sandbox.Simulation(oscillator_scene(ks=400.0, dt=0.05), integrator="explicit_euler",
                                 precision="f64", fused=fused)
        sim.check_interval = interval
        with pytest.raises(sandbox.Diverged) as info:
            for _ in range(5000 // call):
                sim.step(call)
        seen.append((sim.steps, info.value.time, sim.positions()))
    (steps, time, x), (python_steps, python_time, python_x) = seen
    assert steps == python_steps and steps % interval == 0 and 0 < steps < 5000
    assert time == python_time
    np.testing.assert_allclose(x, python_x, rtol=1e-12)


def test_obstacles_alone_project_particle_by_particle_as_the_pass_by_pass_path_does():
    # a cloth dropped onto a sphere and the ground with friction: particle-local constraints only
    cloth = small_cloth(nx=8, ny=8)
    cloth["bodies"][0].update(orientation="horizontal", position=[0.1, 0.3, 0.0], pins=[], size=[1.2, 1.2])
    cloth["obstacles"] = [{"type": "sphere", "center": [0.0, 0.0, 0.0], "radius": 0.25, "friction": 0.4},
                          {"type": "plane", "point": [0.0, 0.0, 0.0], "normal": [0.0, 1.0, 0.0], "friction": 0.6}]
    cloth["relaxation"] = {"iterations": 3}
    runs = {}
    for mode in ("python", "frame", "step"):
        sim = sandbox.Simulation(cloth, precision="f64", fused=mode != "python")
        assert sim.solver.particle_local
        if mode == "step":
            sim.system.serial_forces = False
        sim.step(500)
        runs[mode] = sim.positions(), sim.velocities()
    x, v = runs["python"]
    assert x[:, 1].min() < 0.006 and x[:, 1].max() > 0.2   # on the ground (margin 5 mm) and over the sphere
    for mode in ("frame", "step"):
        np.testing.assert_allclose(runs[mode][0], x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(runs[mode][1], v, rtol=0, atol=1e-6)


def test_launch_gives_taichis_call_past_its_python_path_and_falls_back_where_taichi_would_compile():
    import taichi as ti
    from taichi.lang import kernel_impl

    from sandbox.kernels import Launch

    sandbox.init("cpu", "f64")

    @ti.data_oriented
    class Sum:
        def __init__(self):
            self.out = ti.field(ti.f64, 4)

        @ti.kernel
        def add(self, values: ti.types.ndarray(), k: ti.i32, scale: float):
            for i in range(4):
                self.out[i] += scale * values[i] + k

        @ti.kernel
        def templated(self, n: ti.template()):
            self.out[0] = n

    through_taichi, launched = Sum(), Sum()
    add = Launch(launched, "add")
    calls = []
    original = kernel_impl.Kernel.__call__
    kernel_impl.Kernel.__call__ = lambda self, *a, **k: (calls.append(self.func.__name__), original(self, *a, **k))[1]
    try:
        rng = np.random.default_rng(5)
        arguments = [(rng.normal(size=4), int(k), float(rng.normal())) for k in range(-2, 3)]
        for values, k, scale in arguments:
            through_taichi.add(values, k, scale)
        taichi_calls = calls.count("add")
        for values, k, scale in arguments:
            add(values, k, scale)
        assert calls.count("add") - taichi_calls == 1   # the first call only: it compiles
        assert np.array_equal(launched.out.to_numpy(), through_taichi.out.to_numpy())   # bit for bit
        # an array of another dtype: Taichi's path once, which compiles another instance; then either
        for dtype in (np.float32, np.float64, np.float32):
            add(np.arange(4, dtype=dtype), 1, 2.0)
            through_taichi.add(np.arange(4, dtype=dtype), 1, 2.0)
        assert calls.count("add") - taichi_calls - 3 == 2   # Launch's trips in all: its first call, its first f32 one
        assert np.array_equal(launched.out.to_numpy(), through_taichi.out.to_numpy())
    finally:
        kernel_impl.Kernel.__call__ = original
    with pytest.raises(TypeError, match="templated's argument n"):
        Launch(launched, "templated")
    with pytest.raises(TypeError, match="not a kernel method"):
        Launch(launched, "__init__")
    with pytest.raises(TypeError, match="takes 3 arguments"):
        Launch(launched, "add")(np.zeros(4), 1)
