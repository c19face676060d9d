"""Constraints: distance projection, obstacles, relaxation, kinematic motion (issue 3)."""

import math
import re
from pathlib import Path

import numpy as np
import pytest

import sandbox

# (the compiled step; test_compiled.py checks it against the Python-level path on the cape,
# with moving pins, a moving capsule, the ground, distance constraints and friction)
from sandbox.motion import MotionPath, rotation_matrix
from sandbox.scene import load_scene

SCENES = Path(__file__).resolve().parent.parent / "scenes"
G = 9.81


def chain_scene(n=12, l0=0.1, iterations=40, method="gauss_seidel", integrator="verlet", dt=0.004):
    """A chain of ``n`` beads, the first pinned, starting horizontal."""
    particles = [{"position": [k * l0, 1.0, 0.0], "mass": 0.05, "pinned": k == 0} for k in range(n)]
    springs = [{"i": k, "j": k + 1, "ks": 1.0, "kd": 0.001} for k in range(n - 1)]
    return {"dt": dt, "integrator": integrator,
            "bodies": [{"type": "particles", "particles": particles, "springs": springs}],
            "constraints": [{"type": "distance"}], "relaxation": {"iterations": iterations, "method": method}}


def link_strain(x, l0=0.1):
    return np.abs(np.linalg.norm(np.diff(x, axis=0), axis=1) / l0 - 1.0)


def drop_scene(obstacle, height, integrator, dt=0.002, **particle):
    return {"dt": dt, "integrator": integrator, "obstacles": [obstacle],
            "bodies": [{"type": "particles", "particles": [{"position": [0.0, height, 0.0], "mass": 0.2,
                                                             **particle}]}]}


def sphere_cloth_scene(n=24):
    return {"dt": 0.002, "integrator": "symplectic_euler",
            "bodies": [{"type": "cloth", "size": [1.0, 1.0], "resolution": [n, n], "mass": 0.5,
                        "position": [0.0, 0.45, 0.0], "orientation": "horizontal",
                        "springs": {"structural": {"ks": 30.0, "kd": 0.02}, "shear": {"ks": 8.0, "kd": 0.01},
                                    "bending": {"ks": 0.5, "kd": 0.002}}}],
            "obstacles": [{"type": "sphere", "center": [0.0, 0.0, 0.0], "radius": 0.3}],
            "constraints": [{"type": "distance", "springs": "structural", "max_stretch": 0.05}],
            "relaxation": {"iterations": 10}}


# --------------------------------------------------------------------------- distance projection


def test_hanging_chain_keeps_its_links_and_residual_falls_with_iterations():
    residual, strain = {}, {}
    for iterations in (1, 5, 40):
        sim = sandbox.Simulation(chain_scene(iterations=iterations), precision="f64")
        sim.step(300)  # 1.2 s: the chain has fallen and swings
        strain[iterations] = link_strain(sim.positions()).max()
        residual[iterations] = sim.constraint_residual
        assert residual[iterations] == pytest.approx(strain[iterations] * 0.1, rel=1e-9)  # metres
    assert strain[40] < 1e-3
    assert residual[1] > 2 * residual[5] > 4 * residual[40]


def test_jacobi_converges_too_and_is_repeatable():
    runs = []
    for iterations in (5, 40, 40):
        sim = sandbox.Simulation(chain_scene(iterations=iterations, method="jacobi"), precision="f64")
        sim.step(300)
        runs.append((sim.constraint_residual, sim.positions()))
    assert runs[0][0] > 4 * runs[1][0]
    assert link_strain(runs[1][1]).max() < 3e-3
    assert np.array_equal(runs[1][1], runs[2][1])


def test_one_projection_of_masses_1_and_3_keeps_the_centre_of_mass_and_reaches_rest_length():
    scene = {"dt": 0.01, "gravity": [0.0, 0.0, 0.0],
             "bodies": [{"type": "particles",
                         "particles": [{"position": [0.0, 0.0, 0.0], "mass": 1.0},
                                       {"position": [1.5, 0.4, -0.2], "mass": 3.0}],
                         "springs": [{"i": 0, "j": 1, "ks": 1.0, "rest_length": 1.0}]}],
             "constraints": [{"type": "distance"}]}
    sim = sandbox.Simulation(scene, precision="f64")
    x0 = sim.positions()
    sim.solver.constraints[0].project(sim.system, sim.dt)  # exactly one projection
    x = sim.positions()
    m = np.array([1.0, 3.0])
    np.testing.assert_allclose(m @ x / 4, m @ x0 / 4, atol=1e-14)
    assert np.linalg.norm(x[1] - x[0]) == pytest.approx(1.0, abs=1e-14)
    # the light end moves three times as far, both along the spring
    moved = np.linalg.norm(x - x0, axis=1)
    assert moved[0] == pytest.approx(3 * moved[1], rel=1e-12)
    assert moved.sum() == pytest.approx(np.linalg.norm(x0[1] - x0[0]) - 1.0, rel=1e-12)


def test_pinned_points_do_not_move_bit_for_bit(integrator):
    scene = sphere_cloth_scene(n=8)
    scene["bodies"][0]["pins"] = ["top_left", "top_right", 20]
    scene["constraints"][0] = {"type": "distance"}
    sim = sandbox.Simulation(scene, integrator=integrator)
    pinned = [0, 7, 20]
    before = sim.positions()[pinned]
    sim.step(100)
    after = sim.positions()[pinned]
    assert after.tobytes() == before.tobytes()
    assert np.all(sim.velocities()[pinned] == 0.0)


def test_max_stretch_bounds_every_spring_after_relaxation():
    def hang(constraints, relaxation=None):
        scene = {"dt": 0.002, "integrator": "symplectic_euler",
                 "bodies": [{"type": "cloth", "size": [0.6, 0.6], "resolution": [12, 12], "mass": 0.5,
                             "position": [0.0, 1.0, 0.0], "pins": ["top_left", "top_right"],
                             "springs": {"structural": {"ks": 3.0, "kd": 0.01}, "shear": {"ks": 1.0, "kd": 0.0},
                                         "bending": {"ks": 0.1, "kd": 0.0}}}],
                 "constraints": constraints, "relaxation": relaxation or {}}
        sim = sandbox.Simulation(scene, precision="f64")
        sim.step(400)
        arrays = sim.system.arrays
        x = sim.positions()
        length = np.linalg.norm(x[arrays.springs[:, 1]] - x[arrays.springs[:, 0]], axis=1)
        return (length / arrays.rest_lengths).max(), sim.constraint_residual

    soft, _ = hang([])
    bounded, residual = hang([{"type": "distance", "max_stretch": 0.1}], {"iterations": 60})
    assert soft > 1.3  # the soft springs alone stretch far past the bound
    assert bounded <= 1.1 + 1e-3
    assert residual < 1e-3 * 0.6 / 11


def test_spring_selection_by_family_body_and_pairs():
    scene = sphere_cloth_scene(n=6)
    scene["bodies"].append({"type": "particles", "name": "pair",
                            "particles": [{"position": [2.0, 0.0, 0.0]}, {"position": [2.5, 0.0, 0.0]}],
                            "springs": [{"i": 0, "j": 1, "ks": 1.0}]})
    scene["obstacles"] = []
    cloth_springs = 2 * 6 * 5 + 2 * 5 * 5 + 2 * 6 * 4
    for spec, expected in [({"springs": "all"}, cloth_springs + 1), ({"springs": "structural"}, 60),
                           ({"springs": ["shear", "bending"]}, 50 + 48), ({"springs": "explicit"}, 1),
                           ({"body": "pair"}, 1), ({"body": 0, "springs": "bending"}, 48),
                           ({"pairs": [[0, 35], [36, 37]]}, 2)]:
        scene["constraints"] = [{"type": "distance", **spec}]
        sim = sandbox.Simulation(scene)
        assert sim.solver.constraints[0].count == expected, spec


# --------------------------------------------------------------------------- obstacles


@pytest.mark.parametrize("integrator_id", ["symplectic_euler", "verlet", "rk4"])
@pytest.mark.parametrize("shape", ["plane", "sphere"])
def test_a_dropped_particle_comes_to_rest_outside(integrator_id, shape):
    radius = 0.3
    obstacle = ({"type": "plane", "point": [0.0, 0.0, 0.0], "normal": [0.0, 1.0, 0.0]} if shape == "plane"
                else {"type": "sphere", "center": [0.0, 0.0, 0.0], "radius": radius})
    top = 0.0 if shape == "plane" else radius
    sim = sandbox.Simulation(drop_scene(obstacle, top + 0.5, integrator_id), precision="f64")
    lowest = np.inf
    for _ in range(50):
        sim.step(20)
        lowest = min(lowest, sim.obstacles[0].signed_distance(sim.positions())[0])
    assert lowest > -min(0.01 * radius, 0.005)  # never inside by more than 1 % of r (or 5 mm)
    # at rest on the default 5 mm margin, velocity down to one step of gravity
    assert sim.obstacles[0].signed_distance(sim.positions())[0] == pytest.approx(0.005, abs=1e-9)
    assert np.linalg.norm(sim.velocities()[0]) <= G * sim.dt + 1e-9


@pytest.mark.parametrize("integrator_id", ["symplectic_euler", "verlet", "rk4"])
def test_repulsion_alone_holds_a_particle_at_depth_g_over_stiffness(integrator_id):
    plane = {"type": "plane", "projection": False, "stiffness": 2e4, "damping": 200.0, "margin": 0.0}
    sim = sandbox.Simulation(drop_scene(plane, 0.05, integrator_id, dt=0.001), precision="f64")
    sim.step(3000)
    assert -sim.positions()[0, 1] == pytest.approx(G / 2e4, rel=1e-3)


def test_repulsion_force_direction_and_magnitude():
    k, c, r, margin = 5e3, 40.0, 0.3, 0.01
    sphere = {"type": "sphere", "center": [0.1, 0.2, 0.3], "radius": r, "stiffness": k, "damping": c,
              "margin": margin}
    scene = {"dt": 0.001, "gravity": [0.0, 0.0, 0.0], "obstacles": [sphere],
             "bodies": [{"type": "particles", "particles": [
                 {"position": [0.1 + 0.28 * 0.6, 0.2 + 0.28 * 0.8, 0.3], "velocity": [0.0, -0.5, 0.0], "mass": 2.0},
                 {"position": [0.1, 0.2 - r - 0.02, 0.3], "mass": 2.0}]}]}  # outside the margin
    sim = sandbox.Simulation(scene, precision="f64")
    system = sim.system
    system.eval_acceleration(system.x, system.v, system.a)
    force = system.a.to_numpy() * 2.0
    n = np.array([0.6, 0.8, 0.0])
    depth = margin - (0.28 - r)
    approach = np.dot([0.0, -0.5, 0.0], n)
    np.testing.assert_allclose(force[0], 2.0 * (k * depth - c * approach) * n, rtol=1e-12)
    np.testing.assert_array_equal(force[1], 0.0)


def test_box_and_capsule_push_particles_out_of_their_nearest_face():
    scene = {"dt": 0.001, "gravity": [0.0, 0.0, 0.0],
             "obstacles": [{"type": "box", "center": [0.0, 0.0, 0.0], "size": [1.0, 0.4, 2.0], "margin": 0.0},
                           {"type": "capsule", "a": [5.0, 0.0, 0.0], "b": [5.0, 1.0, 0.0], "radius": 0.2,
                            "margin": 0.0}],
             "bodies": [{"type": "particles", "particles": [
                 {"position": [0.4, 0.1, 0.0]}, {"position": [0.0, -0.15, 0.9]},
                 {"position": [5.05, 0.5, 0.0]}, {"position": [5.0, 1.1, 0.1]}]}]}
    sim = sandbox.Simulation(scene, precision="f64")
    sim.solver.constraints[-1].project(sim.system, sim.dt)
    # the second particle is 0.05 m from the bottom face, 0.1 m from the back face
    np.testing.assert_allclose(sim.positions(), [[0.5, 0.1, 0.0], [0.0, -0.2, 0.9], [5.2, 0.5, 0.0],
                                                 [5.0, 1.0 + 0.2 / math.sqrt(2), 0.2 / math.sqrt(2)]], atol=1e-12)


@pytest.mark.parametrize("mu", [0.0, 0.4])
def test_coulomb_friction_stops_a_sliding_particle_after_v0_squared_over_2_mu_g(mu):
    v0 = 2.0
    plane = {"type": "plane", "friction": mu, "margin": 0.0}
    sim = sandbox.Simulation(drop_scene(plane, 0.0, "symplectic_euler", dt=0.001, velocity=[v0, 0.0, 0.0]),
                             precision="f64")
    sim.step(1500)
    x = sim.positions()[0]
    if mu == 0:
        assert x[0] == pytest.approx(v0 * sim.time, rel=1e-9)
    else:
        assert x[0] == pytest.approx(v0 ** 2 / (2 * mu * G), rel=0.01)
        assert np.linalg.norm(sim.velocities()[0][[0, 2]]) < 1e-12  # static friction holds it
    assert abs(x[1]) < 1e-12


def test_cloth_on_sphere_is_repeatable_and_stays_outside():
    runs = []
    for _ in range(2):
        sim = sandbox.Simulation(sphere_cloth_scene(24))
        sim.step(300)
        runs.append(sim.positions())
    assert np.array_equal(runs[0], runs[1])
    assert np.isfinite(runs[0]).all()
    sphere = sim.obstacles[0]
    assert sphere.signed_distance(runs[0]).min() > -0.03 * sphere.radius
    assert runs[0][:, 1].max() == pytest.approx(0.3 + 0.005, abs=2e-3)  # draped over the top


def test_friction_carries_a_particle_on_a_moving_box():
    box = {"type": "box", "center": [0.0, -0.1, 0.0], "size": [1.0, 0.2, 1.0], "friction": 1.0, "margin": 0.0,
           "motion": {"type": "oscillate", "amplitude": [0.2, 0.0, 0.0], "period": 2.0}}
    sim = sandbox.Simulation(drop_scene(box, 0.0, "symplectic_euler", dt=0.001), precision="f64")
    for _ in range(4):
        sim.step(250)
        shift = sim.obstacles[0].pose_at(sim.time).center[0]
        assert sim.positions()[0, 0] == pytest.approx(shift, abs=2e-3)
    assert sim.obstacles[0].pose_at(1.0).center[0] == pytest.approx(0.2, abs=1e-12)


# --------------------------------------------------------------------------- kinematic motion


def test_motion_paths():
    orbit = MotionPath(load_scene({"dt": 0.1, "bodies": [{"type": "particles", "particles": [
        {"position": [1.0, 0.0, 0.0], "pinned": True,
         "motion": {"type": "orbit", "center": [0.0, 0.0, 0.0], "period": 4.0, "spin_up": 2.0}}]}]}
    ).bodies[0].particles[0].motion, [1.0, 0.0, 0.0])
    # constant angular acceleration for 2 s (angle omega t^2 / 4), then omega (t - 1)
    omega = 2 * math.pi / 4.0
    for t, angle in [(1.0, omega / 4), (2.0, omega), (3.0, 2 * omega)]:
        np.testing.assert_allclose(orbit.apply([[1.0, 0.0, 0.0]], t)[0], [math.cos(angle), 0.0, -math.sin(angle)],
                                   atol=1e-12)
    keys = load_scene({"dt": 0.1, "bodies": [{"type": "particles", "particles": [
        {"position": [0.0, 0.0, 0.0], "pinned": True,
         "motion": {"type": "keyframes", "axis": [0.0, 0.0, 1.0], "loop": True,
                    "keys": [{"time": 0.0}, {"time": 1.0, "offset": [1.0, 2.0, 0.0], "angle": 90.0}]}}]}]}
    ).bodies[0].particles[0].motion
    path = MotionPath(keys, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(path.apply([[1.0, 0.0, 0.0]], 0.5)[0],
                               [0.5 + math.cos(math.pi / 4), 1.0 + math.sin(math.pi / 4), 0.0], atol=1e-12)
    np.testing.assert_allclose(path.apply([[1.0, 0.0, 0.0]], 1.25)[0],
                               path.apply([[1.0, 0.0, 0.0]], 0.25)[0], atol=1e-12)  # looped


@pytest.mark.parametrize("integrator_id", ["symplectic_euler", "verlet", "rk4"])
def test_cape_top_edge_follows_the_moving_turning_anchor(integrator_id):
    motion = {"type": "orbit", "center": [-1.0, 0.0, 0.0], "period": 2.0, "spin_up": 0.5}
    scene = {"dt": 0.002, "integrator": integrator_id,
             "bodies": [{"type": "cloth", "size": [0.5, 0.5], "resolution": [6, 6], "mass": 0.1,
                         "springs": {"structural": {"ks": 5.0, "kd": 0.01}, "shear": {"ks": 1.0},
                                     "bending": {"ks": 0.1}},
                         "pins": [{"at": "top_edge", "motion": motion}]}],
             "constraints": [{"type": "distance", "springs": "structural", "max_stretch": 0.05}]}
    sim = sandbox.Simulation(scene, precision="f64")
    x0 = sim.positions()[:6]
    path = MotionPath(load_scene(scene).bodies[0].pins[0].motion, x0.mean(axis=0))
    sim.step(500)  # t = 1 s: 0.4 turns
    np.testing.assert_allclose(sim.positions()[:6], path.apply(x0, sim.time), atol=1e-12)
    edge = sim.positions()[5] - sim.positions()[0]
    turned = math.atan2(-edge[2], edge[0])
    assert turned == pytest.approx(math.pi * (1.0 - 0.25), abs=1e-9)  # omega (t - spin_up / 2)
    # the pins carry the velocity of their path, the cloth follows
    np.testing.assert_allclose(sim.velocities()[0], (path.apply(x0[:1], sim.time)[0]
                                                     - path.apply(x0[:1], sim.time - sim.dt)[0]) / sim.dt, atol=1e-9)
    assert np.linalg.norm(sim.positions()[6:].mean(axis=0) - sim.positions()[:6].mean(axis=0)) < 0.6


def test_rotation_matrix_is_right_handed():
    np.testing.assert_allclose(rotation_matrix([0, 0, 2], math.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15)


# --------------------------------------------------------------------------- simulation plumbing


def test_reset_and_integrator_switch_keep_constraints_working():
    sim = sandbox.Simulation(SCENES / "cape.yaml")
    sim.step(60)
    first = sim.positions()
    sim.reset()
    sim.step(60)
    assert np.array_equal(sim.positions(), first)  # pins and obstacles restart with the clock
    sim.set_integrator("verlet")
    sim.step(60)
    assert np.isfinite(sim.positions()).all()
    assert sim.constraint_residual < 0.01


def test_tolerance_stops_relaxation_early():
    scene = chain_scene(iterations=500)
    scene["relaxation"]["tolerance"] = 1e-5
    sim = sandbox.Simulation(scene, precision="f64")
    sim.step(50)
    assert 1 <= sim.constraint_iterations < 500
    assert sim.constraint_residual <= 1e-5


def test_scene_errors_point_at_constraint_keys(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("dt: 0.01\n"
                    "bodies: [{type: particles, particles: [{position: [0, 0, 0]}]}]\n"
                    "constraints:\n"
                    "  - {type: distance, max_strech: 0.1}\n"
                    "  - {type: relaxation, iterations: 20, method: jacobi}\n"
                    "  - {type: distanse}\n"
                    "relaxation: {iterations: 0}\n")
    with pytest.raises(sandbox.SceneError) as err:
        load_scene(path)
    text = str(err.value)
    assert "bad.yaml:4:" in text and "did you mean 'max_stretch'" in text
    assert "relaxation.iterations: expected a number >= 1" in text
    assert ("constraints[1].type: the relaxation settings are a top-level key now: remove this entry and write "
            "'relaxation: {iterations: 20, method: 'jacobi'}'") in text
    assert "unknown constraint 'distanse'; did you mean 'distance'?" in text
    base = {"dt": 0.01, "bodies": [{"type": "particles", "particles": [{"position": [0.0, 0.0, 0.0]}]}]}
    for key, value, message in [
            ("obstacles", [{"type": "capsule", "a": [0.0, 0.0, 0.0], "b": [0.0, 0.0, 0.0], "radius": 0.1}],
             "two distinct ends"),
            ("obstacles", [{"type": "plane", "normal": [0.0, 0.0, 0.0]}], "zero vector"),
            ("obstacles", [{"type": "sphere", "radius": 0.1, "friction": -1.0}], "obstacles[0].friction"),
            ("obstacles", [{"radius": 0.1}], "missing 'type'; expected one of 'sphere', 'plane'"),
            ("constraints", [{"type": "distance", "max_stretch": -0.1}], "constraints[0].max_stretch"),
            ("relaxation", {"method": "sor"}, "'gauss_seidel' or 'jacobi'")]:
        with pytest.raises(sandbox.SceneError, match=re.escape(message)):
            load_scene({**base, key: value})
    with pytest.raises(sandbox.SceneError, match="pinned: true"):
        load_scene({"dt": 0.01, "bodies": [{"type": "particles", "particles": [
            {"position": [0.0, 0.0, 0.0], "motion": {"type": "oscillate", "amplitude": [1.0, 0.0, 0.0],
                                                     "period": 1.0}}]}]})


def test_builtin_constraints_are_registered_and_collision_is_core():
    assert "distance" in sandbox.constraints() and "collision" not in sandbox.constraints()
    sim = sandbox.Simulation(SCENES / "cloth_on_sphere.yaml")
    assert type(sim.solver.constraints[-1]).__name__ == "Collision"   # added last, by the core


FLOOR = """import taichi as ti

import sandbox


@ti.data_oriented
class Floor(sandbox.Constraint):
    \"\"\"Particles stay above y = 0 (one method only: Gauss-Seidel).\"\"\"

    fused, uses_x_start = True, False

    @ti.func
    def relax(self, dt):
        for p in range(self.system.n):
            if self.system.inv_mass[p] > 0 and self.system.x[p][1] < 0.0:
                self.system.x[p][1] = 0.0
"""


def test_a_constraint_offering_one_method_is_refused_the_other_and_runs_with_its_own(tmp_path):
    (tmp_path / "floor.py").write_text(FLOOR)
    scene = {"dt": 0.01, "bodies": [{"type": "particles", "particles": [{"position": [0.0, 0.5, 0.0]}]}],
             "constraints": [{"type": str(tmp_path / "floor.py")}], "relaxation": {"method": "jacobi"}}
    with pytest.raises(sandbox.SceneError, match=r"constraints\[0\]\.type: constraint '.*floor.py' offers only "
                                                 r"gauss_seidel relaxation, not jacobi"):
        load_scene(scene)
    scene["relaxation"]["method"] = "gauss_seidel"
    sim = sandbox.Simulation(scene, precision="f64")
    sim.step(100)   # falls 0.5 m in 0.32 s, then rests on the floor
    assert sim.positions()[0, 1] == 0.0 and abs(sim.velocities()[0, 1]) < 0.1


@pytest.mark.parametrize("name", ["hanging_cloth", "cloth_on_sphere", "cloth_on_ground", "rope", "cape"])
def test_scene_runs_headless_with_finite_state(name):
    text = (SCENES / f"{name}.yaml").read_text()
    assert text.startswith("# ")  # a header saying what it shows and what to try
    sim = sandbox.Simulation(SCENES / f"{name}.yaml")
    sim.step(50)
    sim.check_divergence()
    assert np.isfinite(sim.positions()).all() and np.isfinite(sim.velocities()).all()
    assert sim.constraint_residual < 0.01
    for obstacle in sim.obstacles:
        assert obstacle.signed_distance(sim.positions(), sim.time).min() > -1e-3
