"""Tearing: a spring past its ``tear_at`` strain breaks for good and leaves the force path.

The right springs break (the weaker of two in series, at its strain; on the tear scene only
the springs across the pull), momentum is kept at the break, a broken spring has no force
and no energy, trial states of a multi-stage method break nothing, the grid and general
paths agree, reset mends, nothing is allocated per step, and the drawn mesh splits.

Distance (and xpbd) constraints with ``tear_at``: a chain pulled between two pins breaks
where and when its relaxation puts the strain (Gauss–Seidel and Jacobi, compiled and Python
steps, f32 and f64), with no impulse; a torn pair is no longer projected; on springs the
spring breaks with it (no force, the mesh splits) and a spring that tears by itself is let go;
reset mends.
"""

from types import SimpleNamespace

import numpy as np
import pytest
import taichi as ti
import yaml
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
    corners = renderer.mesh_pos.to_numpy()[renderer.first_cloth_corner:].reshape(-1, 3, 3)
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


# --------------------------------------------------------------------------- distance constraints that tear

PULL, L0, DT = 1.2, 1.0, 2e-3   # [m/s], [m], [s]


def pulled_chain(method, selection, tear_at=0.5, spring_tear_at=None):
    """0 pinned, 1 free (0.1 kg), 2 pinned and pulled along +x at PULL, no gravity; a distance constraint
    (40 passes of ``method``, ``tear_at``) on the two links of length L0: listed ``pairs`` or the
    ``springs`` (weak, 1 N/m; the first one tearing by itself at ``spring_tear_at``)."""
    motion = {"type": "keyframes", "keys": [{"time": 0.0}, {"time": 10.0, "offset": [10 * PULL, 0.0, 0.0]}]}
    body = {"type": "particles", "particles": [
        {"position": [0, 0, 0], "pinned": True}, {"position": [L0, 0, 0], "mass": 0.1},
        {"position": [2 * L0, 0, 0], "pinned": True, "motion": motion}]}
    constraint = {"type": "distance", **({} if tear_at is None else {"tear_at": tear_at})}
    if selection == "springs":
        first = {} if spring_tear_at is None else {"tear_at": spring_tear_at}
        body["springs"] = [{"i": 0, "j": 1, "ks": 1.0, **first}, {"i": 1, "j": 2, "ks": 1.0}]
    else:
        constraint["pairs"] = [[0, 1], [1, 2]]
    return {"dt": DT, "gravity": [0, 0, 0], "integrator": "symplectic_euler", "bodies": [body],
            "constraints": [constraint], "relaxation": {"iterations": 40, "method": method}}


def run_to_break(sim, expected):
    """Steps to a few steps before ``expected`` [s] at once, then one by one until something breaks.
    Returns (the time the breaking step started [s], the free particle's momentum before it and after)."""
    constraint = sim.solver.constraints[0]
    sim.step(int(expected / sim.dt) - 3 - sim.steps)
    for _ in range(10):
        before, start = float(sim.velocities()[1, 0]) * 0.1, sim.time
        sim.step()
        if len(constraint.broken_pairs()):
            return start, before, float(sim.velocities()[1, 0]) * 0.1
    raise AssertionError(f"nothing broke by t = {sim.time:.4f} s (expected {expected:.4f} s)")


# Gauss–Seidel projects (0, 1), then (1, 2): each pass ends with particle 1 at L0 from the pulled
# pin, so (0, 1) carries the whole pull, strain PULL t / L0. Jacobi's averaged corrections leave
# particle 1 half way: both links at strain PULL t / (2 L0), both break in the same step. (Jacobi
# gets there at about 0.3 s: from the chain at rest, with pair (0, 1) exactly at its length, its
# passes first alternate between two positions; the break comes well after.)
# method: (the pairs that break, when [s] at tear_at 0.5, particle 1's speed before it [m/s])
BREAKS = {"gauss_seidel": ([[0, 1]], 0.5 * L0 / PULL, PULL),
          "jacobi": ([[0, 1], [1, 2]], 2 * 0.5 * L0 / PULL, PULL / 2)}


@pytest.fixture(scope="module", ids=lambda p: "-".join(str(v) for v in p), params=[
    ("gauss_seidel", True, "pairs", "f64"), ("gauss_seidel", False, "springs", "f32"),
    ("jacobi", True, "springs", "f64"), ("jacobi", False, "pairs", "f32")])
def pulled(request):
    """The pulled chain just past its break, with what was seen there (see :func:`run_to_break`)."""
    method, fused, selection, precision = request.param
    sim = sandbox.Simulation(pulled_chain(method, selection), precision=precision, fused=fused)
    trees = impl.get_runtime().prog.get_snode_tree_size()
    start, before, after = run_to_break(sim, BREAKS[method][1])
    return SimpleNamespace(sim=sim, method=method, selection=selection, precision=precision, start=start,
                           before=before, after=after,
                           trees=(trees, impl.get_runtime().prog.get_snode_tree_size()))


def test_a_pulled_chain_breaks_at_the_strain_its_solver_gives(pulled):
    sim = pulled.sim
    pairs, expected, _ = BREAKS[pulled.method]
    assert sim.solver.constraints[0].broken_pairs().tolist() == pairs
    # the strain is read on the state a step starts from: the first step that starts past the time
    assert expected < pulled.start <= expected + DT + 1e-9
    # on springs the springs break with their pairs (the system turned tearing on for them)
    on_springs = pulled.selection == "springs"
    assert sim.system.broken_springs().tolist() == ([0, 1][:len(pairs)] if on_springs else [])
    assert sim.system.tearing == on_springs
    trees_before, trees_after = pulled.trees
    assert trees_after == trees_before   # nothing allocated per step


def test_momentum_is_kept_at_the_constraints_break(pulled):
    # a velocity is (x - x_free) / dt, so it is known to a few float epsilons of |x| (up to 3 m) over dt
    tol = max(1e-12, 0.1 * 4 * float(np.finfo(pulled.precision.replace("f", "float")).eps) * 3.0 / DT)
    # particle 1 moved with the pull (Gauss–Seidel: at the pin's speed; Jacobi: half of it, half way) ...
    assert pulled.before == pytest.approx(0.1 * BREAKS[pulled.method][2], abs=tol)
    # ... and the break gives it no impulse
    assert pulled.after == pytest.approx(pulled.before, abs=tol)


def test_a_torn_pair_is_no_longer_projected(pulled):
    sim, method, precision = pulled.sim, pulled.method, pulled.precision
    x0 = sim.positions()
    sim.step(50)
    x, t = sim.positions(), sim.time
    tol = 1e-9 if precision == "f64" else 2e-5
    pin = 2 * L0 + PULL * t
    assert x[2, 0] == pytest.approx(pin, abs=tol)
    if method == "gauss_seidel":   # (1, 2) holds: particle 1 trails the pin; (0, 1) is long past its limit
        assert x[1, 0] == pytest.approx(pin - L0, abs=tol) and x[1, 0] - x[0, 0] > 1.5 * L0 + 0.05
    else:                          # nothing holds particle 1 any more: it coasts at half the pull's speed
        assert x[1, 0] == pytest.approx(x0[1, 0] + PULL / 2 * 50 * DT, abs=tol)
    assert sim.constraint_residual < tol   # a broken pair violates nothing


def test_reset_mends_the_torn_pairs_and_the_break_repeats(pulled):
    sim, constraint = pulled.sim, pulled.sim.solver.constraints[0]
    sim.reset()
    assert len(constraint.broken_pairs()) == 0 and len(sim.system.broken_springs()) == 0
    # the mended pairs hold again until the same break, in the same step, bit for bit
    assert run_to_break(sim, BREAKS[pulled.method][1]) == (pulled.start, pulled.before, pulled.after)
    assert constraint.broken_pairs().tolist() == BREAKS[pulled.method][0]


@pytest.mark.parametrize("fused", [True, False])
def test_a_spring_that_tears_by_itself_is_no_longer_held(fused):
    # Jacobi holds particle 1 half way, both springs at strain PULL t / (2 L0): the first spring
    # tears by itself at 20 % (t = 0.4 L0 / PULL); the constraint (no tear_at of its own) lets go
    # of it, so particle 1 swings to L0 from the pulled pin instead of staying half way
    sim = sandbox.Simulation(pulled_chain("jacobi", "springs", tear_at=None, spring_tear_at=0.2),
                             precision="f64", fused=fused)
    constraint = sim.solver.constraints[0]
    assert constraint.breaks and not constraint.tears
    expected = 0.4 * L0 / PULL
    start, _, _ = run_to_break(sim, expected)
    assert expected < start <= expected + DT + 1e-9
    assert sim.system.broken_springs().tolist() == [0] and constraint.broken_pairs().tolist() == [[0, 1]]
    sim.step(5)
    x = sim.positions()
    assert x[2, 0] - x[1, 0] == pytest.approx(L0, abs=1e-9)
    assert sim.constraint_residual < 1e-9


def gap_cloth():
    """A 6 x 4 cloth of free particles (no gravity, no damping, springs that never tear by themselves),
    every spring held by a distance constraint that tears at 40 %."""
    return {"dt": 1e-3, "gravity": [0, 0, 0], "integrator": "symplectic_euler", "bodies": [{
        "type": "cloth", "size": [0.5, 0.3], "resolution": [6, 4], "mass": 0.24, "orientation": "vertical",
        "springs": {"structural": {"ks": 50.0}, "shear": {"ks": 20.0}, "bending": {"ks": 5.0}}}],
        "constraints": [{"type": "distance", "tear_at": 0.4}]}


def test_a_constraint_breaks_its_springs_and_the_mesh_splits_there():
    from sandbox.viewer.render import SceneRenderer

    sim = sandbox.Simulation(gap_cloth(), precision="f64")
    system, arrays = sim.system, sim.system.arrays
    assert system.tearing and not np.isfinite(arrays.tear_at).any()   # turned on by the constraint
    # columns 3 to 5 moved a spacing further along x: the springs across the gap stretch 50 to 100 %
    # (structural to 2, shear to sqrt(5 / 2), bending to 1.5 times their rest length), the others not
    spacing = 0.1
    x = arrays.positions.copy()
    right = np.arange(system.n) % 6 >= 3
    x[right, 0] += spacing
    system.x.from_numpy(x)
    sim.step()
    across = np.flatnonzero(right[arrays.springs[:, 0]] != right[arrays.springs[:, 1]])
    assert len(across) == 4 + 6 + 8   # structural, shear (3 rows of 2) and bending (4 rows of 2)
    np.testing.assert_array_equal(system.broken_springs(), across)
    alive = np.ones(len(arrays.springs), bool)
    alive[across] = False
    assert pieces(system.n, arrays.springs[alive]) == 2
    # a broken spring pulls nothing: the acceleration of a jostled state is that of the intact springs
    x = sim.positions() + np.random.default_rng(3).normal(scale=0.05 * spacing, size=x.shape)
    system.x.from_numpy(x)
    d = x[arrays.springs[:, 1]] - x[arrays.springs[:, 0]]
    length = np.linalg.norm(d, axis=1)
    f = (arrays.ks * (length - arrays.rest_lengths) / length)[:, None] * d * alive[:, None]
    expected = np.zeros_like(x)
    np.add.at(expected, arrays.springs[:, 0], f)
    np.add.at(expected, arrays.springs[:, 1], -f)
    system.eval_acceleration(system.x, system.v, system.a)
    np.testing.assert_allclose(system.a.to_numpy(), expected / arrays.masses[:, None], rtol=0, atol=1e-9)
    # and the drawn mesh drops exactly the triangles with a broken edge
    renderer = SceneRenderer(sim)
    renderer.update()
    corners = renderer.mesh_pos.to_numpy()[renderer.first_cloth_corner:].reshape(-1, 3, 3)
    collapsed = np.all(corners == corners[:, :1], axis=(1, 2))
    edges = renderer.edge_springs.to_numpy().reshape(-1, 3)
    torn_edge = np.isin(edges, across).any(axis=1)
    assert torn_edge.sum() == 2 * 3   # the gap's column of cells, two triangles a cell
    np.testing.assert_array_equal(collapsed, torn_edge)
    sim.reset()
    assert len(system.broken_springs()) == 0


def test_the_tear_scene_held_by_a_jacobi_distance_constraint_splits_down_the_middle():
    # the scene's "Try" line, with the springs' own tear_at taken out: every spring is held at its
    # rest length, the stretch is left between the pulled pin groups, and the constraint alone
    # breaks the springs there
    with open(SCENE) as f:
        scene = yaml.safe_load(f)
    for family in scene["bodies"][0]["springs"].values():
        del family["tear_at"]
    scene["constraints"] = [{"type": "distance", "tear_at": 0.4}]
    scene["relaxation"] = {"method": "jacobi"}
    sim = sandbox.Simulation(scene)
    sim.step(2500)
    springs = sim.system.arrays.springs
    across = np.flatnonzero(((springs % 20).min(axis=1) <= 9) & ((springs % 20).max(axis=1) >= 10))
    np.testing.assert_array_equal(sim.system.broken_springs(), across)
    assert len(sim.solver.constraints[0].broken_pairs()) == len(across) == 98
    alive = np.ones(len(springs), bool)
    alive[across] = False
    assert pieces(sim.system.n, springs[alive]) == 2


@pytest.mark.parametrize("fused", [True, False])
def test_an_xpbd_pair_tears_like_a_spring_of_stiffness_one_over_its_compliance(fused):
    # two free particles (1 and 3 kg) flying apart at 3 m/s on a compliant pair (alpha = 1/40 m/N,
    # l0 = 1 m), which tears at 30 %: the stretch of a spring k = 40 N/m over the reduced mass
    # mu = 0.75 kg, s(t) = (3 / w) sin(w t) with w = sqrt(k / mu), passes 0.3 m at
    # t = asin(0.3 w / 3) / w = 0.1122 s
    scene = {"dt": 1e-3, "gravity": [0, 0, 0], "integrator": "symplectic_euler", "bodies": [{
        "type": "particles", "particles": [
            {"position": [0, 0, 0], "velocity": [-1.0, 0.2, 0.0], "mass": 1.0},
            {"position": [1, 0, 0], "velocity": [2.0, 0.2, 0.0], "mass": 3.0}]}],
        "constraints": [{"type": "xpbd", "compliance": 1 / 40, "pairs": [[0, 1]], "tear_at": 0.3}]}
    sim = sandbox.Simulation(scene, precision="f64", fused=fused)
    w = np.sqrt(40 / 0.75)
    expected = np.arcsin(0.3 * w / 3) / w
    constraint, p0 = sim.solver.constraints[0], sim.momentum()
    start = None
    for _ in range(150):
        t = sim.time
        sim.step()
        # through the break too; a velocity fix (x - x_free) / dt rounds to about eps |x| / dt, 1e-12 kg m/s
        # a step for these masses, which adds up over the steps
        np.testing.assert_allclose(sim.momentum(), p0, rtol=0, atol=1e-10)
        if start is None and len(constraint.broken_pairs()):
            start = t
    # seen at the start of the first step past it; the compliant step loses about (w dt)^2 / 2 of the
    # amplitude a step (0.3 % by the break), which delays it by less than another step (0.89 dt
    # measured, 0.55 dt at dt / 4)
    assert expected < start <= expected + 2 * sim.dt
    v = sim.velocities()
    sim.step(20)   # nothing holds them any more
    np.testing.assert_allclose(sim.velocities(), v, rtol=0, atol=1e-14)
    assert sim.constraint_residual == 0.0
    sim.reset()
    assert len(constraint.broken_pairs()) == 0


@pytest.mark.parametrize("constraint, key, message", [
    ({"type": "distance", "tear_at": 0.0}, "constraints[0].tear_at", "expected a number > 0"),
    ({"type": "distance", "tear_at": "0.5"}, "constraints[0].tear_at", "number"),
    ({"type": "distance", "max_stretch": 0.5, "tear_at": 0.5}, "constraints[0]",
     "must exceed max_stretch (0.5)"),
    ({"type": "xpbd", "compliance": 1e-3, "tear_at": -1.0}, "constraints[0].tear_at", "expected a number > 0"),
])
def test_bad_tear_at_on_a_constraint_names_its_key(constraint, key, message):
    from sandbox.scene import SceneError, load_scene

    scene = pulled_chain("gauss_seidel", "springs")
    scene["constraints"] = [constraint]
    with pytest.raises(SceneError) as info:
        load_scene(scene)
    issue = info.value.issues[0]
    assert len(info.value.issues) == 1 and issue.path == key and message in issue.message, str(info.value)
