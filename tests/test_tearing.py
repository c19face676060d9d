"""Tearing: a spring past its ``tear_at`` strain breaks for good and leaves the force path.

The right springs break (the weaker of two in series, at its strain; on the tear scene only
the springs across the pull), momentum is kept at the break, a broken spring has no force
and no energy, trial states of a multi-stage method break nothing, the grid and general
paths agree, reset mends, nothing is allocated per step, and the drawn mesh splits.
"""

import numpy as np
import pytest
import taichi as ti
from taichi.lang import impl

import sandbox
from sandbox.build import build_arrays
from sandbox.system import ParticleSystem

SCENE = "scenes/tear.yaml"


def chain(pull=0.5):
    """0 pinned, 1 free between two equal springs, 2 pinned and pulled along x at ``pull`` m/s; the
    second spring tears at 20 %, the first at 50 %."""
    motion = {"type": "keyframes", "keys": [{"time": 0.0}, {"time": 10.0, "offset": [10 * pull, 0.0, 0.0]}]}
    return {"dt": 1e-3, "gravity": [0, 0, 0], "bodies": [{"type": "particles", "particles": [
        {"position": [0, 0, 0], "pinned": True}, {"position": [1, 0, 0], "mass": 0.1},
        {"position": [2, 0, 0], "pinned": True, "motion": motion}],
        "springs": [{"i": 0, "j": 1, "ks": 500.0, "kd": 1.0, "tear_at": 0.5},
                    {"i": 1, "j": 2, "ks": 500.0, "kd": 1.0, "tear_at": 0.2}]}]}


@pytest.mark.parametrize("method,fused", [("symplectic_euler", True), ("rk4", False), ("backward_euler", True)])
def test_the_weaker_spring_breaks_at_its_strain(method, fused):
    sim = sandbox.Simulation(chain(), precision="f64", integrator=method, fused=fused)
    broke = None
    while sim.time < 2.5:
        sim.step(5)
        if broke is None and len(sim.system.broken_springs()):
            broke = sim.time
    # both springs stretch alike (the middle particle follows quasi-statically): 20 % each when
    # the pulled end has gone 0.4 m, at t = 0.8 s (a few steps later: the damper lags)
    assert sim.system.broken_springs().tolist() == [1]
    assert broke == pytest.approx(0.8, abs=0.01)
    # then the intact spring pulls the middle particle back to its rest length
    assert sim.positions()[1, 0] == pytest.approx(1.0, abs=2e-3)


def test_momentum_is_kept_at_the_break_and_a_broken_spring_is_gone():
    # two free particles flying apart on a spring that tears at 30 %
    scene = {"dt": 1e-3, "gravity": [0, 0, 0], "bodies": [{"type": "particles", "particles": [
        {"position": [0, 0, 0], "velocity": [-1.0, 0.2, 0.0], "mass": 1.0},
        {"position": [1, 0, 0], "velocity": [2.0, 0.1, 0.0], "mass": 3.0}],
        "springs": [{"i": 0, "j": 1, "ks": 40.0, "kd": 0.5, "tear_at": 0.3}]}]}
    sim = sandbox.Simulation(scene, precision="f64")
    p0 = sim.momentum()
    step_of_break = None
    for k in range(400):
        sim.step()
        np.testing.assert_allclose(sim.momentum(), p0, rtol=0, atol=1e-12)
        if step_of_break is None and len(sim.system.broken_springs()):
            step_of_break = k
    assert step_of_break is not None and 10 < step_of_break < 300
    assert np.linalg.norm(sim.positions()[1] - sim.positions()[0]) > 1.3   # past the break
    # no force and no energy from a broken spring: the particles coast
    v = sim.velocities()
    sim.step(100)
    np.testing.assert_allclose(sim.velocities(), v, rtol=0, atol=1e-14)
    assert sim.energy()["spring"] == 0.0
    sim.reset()   # mends
    assert len(sim.system.broken_springs()) == 0 and sim.energy()["spring"] == pytest.approx(0.0, abs=1e-12)


@pytest.fixture(scope="module")
def torn():
    """The tear scene after 2.5 s, and the count of SNode trees before and after the steps."""
    sim = sandbox.Simulation(SCENE)
    trees = impl.get_runtime().prog.get_snode_tree_size()
    sim.step(2500)
    return sim, (trees, impl.get_runtime().prog.get_snode_tree_size())


def pieces(n, edges):
    """Connected components of the particles joined by ``edges`` (union-find)."""
    parent = list(range(n))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for i, j in edges:
        parent[find(i)] = find(j)
    return len({find(a) for a in range(n)})


def test_the_tear_scene_splits_between_the_pulled_pin_groups(torn):
    sim, _ = torn
    arrays = sim.system.arrays
    broken = sim.system.broken_springs()
    columns = arrays.springs[broken] % 20
    # only springs across the line between column 9 (left group) and 10 (right group) broke ...
    assert np.all((columns.min(axis=1) <= 9) & (columns.max(axis=1) >= 10))
    # ... and every one of them: the cloth hangs in two pieces
    across = (arrays.springs % 20).min(axis=1) <= 9
    across &= (arrays.springs % 20).max(axis=1) >= 10
    assert set(broken) == set(np.flatnonzero(across))
    alive = np.ones(len(arrays.springs), bool)
    alive[broken] = False
    assert pieces(sim.system.n, arrays.springs[alive]) == 2


def test_nothing_is_allocated_per_step(torn):
    sim, (before, after) = torn
    assert len(sim.system.broken_springs()) > 0
    assert after == before


def test_the_mesh_splits_where_the_cloth_tore(torn):
    from sandbox.viewer.render import SceneRenderer

    sim, _ = torn
    renderer = SceneRenderer(sim)
    renderer.update()
    corners = renderer.mesh_pos.to_numpy()[renderer.n_obstacle_corners:].reshape(-1, 3, 3)
    collapsed = np.all(corners == corners[:, :1], axis=(1, 2))
    # a triangle is drawn exactly when all three of its edges' springs hold
    edges = renderer.edge_springs.to_numpy().reshape(-1, 3)
    assert np.all(edges >= 0)
    torn_edge = np.isin(edges, sim.system.broken_springs()).any(axis=1)
    assert 0 < torn_edge.sum() < len(edges) // 4
    np.testing.assert_array_equal(collapsed, torn_edge)


def test_grid_and_general_paths_break_the_same_springs():
    sandbox.init("cpu", "f64")
    scene = sandbox.load_scene(SCENE)
    arrays = build_arrays(scene)
    rng = np.random.default_rng(2)
    # stretched 30 to 50 % along x, with noise: some springs of each family past 40 %, some not
    x = arrays.positions * np.array([1.4, 1.0, 1.0]) + rng.normal(scale=0.01, size=arrays.positions.shape)
    results = []
    for grid in (True, False):
        system = ParticleSystem(arrays, scene.gravity, scene.drag, grid=grid)
        assert system.tearing and bool(system.grids) == grid
        # a trial state (an integrator's own field) breaks nothing ...
        trial = ti.Vector.field(3, ti.f64, system.n)
        trial.from_numpy(x)
        system.eval_acceleration(trial, system.v, system.a)
        assert len(system.broken_springs()) == 0
        # ... the state does
        system.x.from_numpy(x)
        system.eval_acceleration(system.x, system.v, system.a)
        results.append((system.broken_springs(), system.a.to_numpy()))
    (b_grid, a_grid), (b_general, a_general) = results
    assert 0 < len(b_grid) < len(arrays.springs) and set(arrays.family[b_grid]) == {0, 1, 2}
    np.testing.assert_array_equal(b_grid, b_general)
    np.testing.assert_allclose(a_grid, a_general, rtol=0, atol=1e-9 * np.abs(a_grid).max())
