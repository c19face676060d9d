"""Self-collision on the heap scene: no two particles that share no spring come closer than the
thickness (minus a tolerance) over the whole run, and without it they do; the run is the same
bit for bit; the contact lists never overflow; a scene asking for Gauss-Seidel is refused.
On a coarse cloth, a particle rests on a triangle's face at the thickness, slides to a stop
as Coulomb's law says and then sticks, and a contact with a free cloth keeps the momentum."""

import numpy as np
import pytest
import yaml

import sandbox

SCENE = "scenes/cloth_heap.yaml"
THICKNESS = 0.04


def closest_unjoined(sim, steps=2500, every=10):
    """The smallest distance between two particles joined by no spring, sampled every ``every`` steps [m]."""
    arrays = sim.system.arrays
    joined = np.eye(sim.system.n, dtype=bool)
    joined[arrays.springs[:, 0], arrays.springs[:, 1]] = True
    joined |= joined.T
    closest = np.inf
    for _ in range(steps // every):
        sim.step(every)
        x = sim.positions()
        d = np.linalg.norm(x[:, None] - x[None], axis=-1)
        closest = min(closest, float(d[~joined].min()))
    return closest


@pytest.fixture(scope="module")
def heap():
    sim = sandbox.Simulation(SCENE)
    return sim, closest_unjoined(sim)


def test_the_heap_keeps_its_thickness_over_the_whole_run(heap):
    sim, closest = heap
    x = sim.positions()
    # it came down folded: half of it on the ground, the rest in layers above, on half the footprint
    assert x[:, 1].max() < 0.11 and np.ptp(x[:, 2]) < 0.6
    assert (x[:, 1] < 0.01).sum() > 150 and (x[:, 1] > 0.75 * THICKNESS).sum() > 100
    assert THICKNESS - 2e-4 < closest <= THICKNESS * 1.01
    assert int(sim.solver.constraints[0].overflow[None]) == 0


def test_without_self_collision_the_layers_pass_through():
    scene = yaml.safe_load(open(SCENE))
    scene["constraints"] = []
    assert closest_unjoined(sandbox.Simulation(scene), steps=2000, every=20) < 0.25 * THICKNESS


def test_the_run_is_the_same_bit_for_bit(heap):
    sim, _ = heap
    sim.reset()
    sim.step(600)
    first = sim.positions()
    sim.reset()
    sim.step(600)
    np.testing.assert_array_equal(sim.positions(), first)


def test_step_mode_gives_the_same_run(heap):
    # parallel loops (a GPU, a large system on many threads): the same contacts in the same order,
    # a run that repeats bit for bit, and the serial run's positions to round-off (fast math lets
    # the compiler contract a*b - c*d differently in the two kernels; the fold amplifies it later)
    sim, _ = heap
    sim.reset()
    builds = sim.solver.constraints[0].builds[None]
    sim.step(600)
    parallel = sandbox.Simulation(SCENE)
    parallel.system.serial_forces = parallel.system.serial = False
    parallel.step(600)
    frame = parallel.positions()
    assert np.abs(frame - sim.positions()).max() < 1e-5
    serial_lists, parallel_lists = sim.solver.constraints[0], parallel.solver.constraints[0]
    assert serial_lists.builds[None] - builds == parallel_lists.builds[None] > 40
    for lists, count in (("neighbours", "neighbour_count"), ("triangles", "triangle_count"), ("as_corner", "corner_count")):
        live = [[row[:n] for row, n in zip(getattr(c, lists).to_numpy(), getattr(c, count).to_numpy())]
                for c in (serial_lists, parallel_lists)]
        assert all(np.array_equal(a, b) for a, b in zip(*live)), lists
        assert sum(map(len, live[0])) > 0 or lists == "neighbours"   # (few partners on a cloth come so near)
    parallel.reset()
    parallel.step(600)
    np.testing.assert_array_equal(parallel.positions(), frame)


def test_the_python_path_builds_in_prepare_step_and_gives_the_same_run(heap):
    # every part from Python (fused=False): the lists are built by prepare_step, after the
    # integrator, as in the compiled step; the same builds, and positions to round-off (the
    # two paths sum the springs in other orders and the fold amplifies it: 2.8e-5 m measured)
    sim, _ = heap
    sim.reset()
    compiled = sim.solver.constraints[0]
    before = compiled.builds[None]
    sim.step(700)
    slow = sandbox.Simulation(SCENE, fused=False)
    slow.step(700)
    python = slow.solver.constraints[0]
    assert compiled.builds[None] - before == python.builds[None] > 10
    assert int(python.triangle_count.to_numpy().sum()) > 0   # (the cloth has begun to fold onto itself)
    assert np.abs(slow.positions() - sim.positions()).max() < 1e-4


def test_gauss_seidel_is_refused():
    scene = yaml.safe_load(open(SCENE))
    scene["relaxation"] = {"iterations": 4}
    with pytest.raises(sandbox.SceneError, match="jacobi"):
        sandbox.Simulation(scene)


H = 0.05   # the thickness of the coarse-cloth scenes


def coarse(particle: dict, gravity, friction=0.3, pins=("top_left", "top_right", "bottom_left", "bottom_right")):
    """A 2 x 2 m horizontal cloth of 2 x 2 particles (two triangles; the free particle of each test
    stays 0.6 m and more from every corner, so only the faces can hold it) and one free particle."""
    return {"dt": 1e-3, "gravity": list(gravity), "integrator": "symplectic_euler",
            "bodies": [{"type": "cloth", "size": [2.0, 2.0], "resolution": [2, 2], "mass": 1.0,
                        "position": [0, 0, 0], "orientation": "horizontal", "pins": list(pins),
                        "springs": {"structural": {"ks": 10.0}}},
                       {"type": "particles", "particles": [particle]}],
            "constraints": [{"type": "self_collision", "thickness": H, "friction": friction}],
            "relaxation": {"iterations": 4, "method": "jacobi"}}


def test_a_particle_slides_on_a_face_to_a_coulomb_stop_and_sticks():
    # a slope of tan 0.1 (gravity tilted), thrown uphill at 1 m/s: it decelerates at
    # g (mu cos + sin), stops after v0^2 / (2 that), and stays (tan 0.1 < mu: static friction holds)
    g, slope, mu, v0 = 9.81, np.arctan(0.1), 0.3, 1.0
    gravity = (-g * np.sin(slope), -g * np.cos(slope), 0.0)
    sim = sandbox.Simulation(coarse({"position": [-0.6, H, 0.3], "mass": 0.01, "velocity": [v0, 0, 0]}, gravity, mu))
    heights, path = [], []
    for _ in range(80):
        sim.step(10)
        x = sim.positions()[4]
        heights.append(x[1])
        path.append(x[0])
    stop = v0 ** 2 / (2 * g * (mu * np.cos(slope) + np.sin(slope)))   # 0.128 m, after 0.26 s
    assert np.asarray(sim.system.arrays.positions[:4] - sim.positions()[:4]).max() == 0   # (pinned)
    assert abs(max(path) - (-0.6) - stop) < 0.01 * stop
    assert max(path) - path[-1] < 1e-4                           # it stays where it stopped
    assert H - 1e-4 < min(heights) and max(heights) < H + 1e-4   # on the face, at the thickness
    assert int(sim.solver.constraints[0].overflow[None]) == 0


def test_a_contact_with_a_free_cloth_keeps_the_momentum():
    # no gravity, nothing pinned: a 0.1 kg particle thrown at a 1 kg cloth's face at 2 m/s
    sim = sandbox.Simulation(coarse({"position": [-0.3, 0.2, 0.3], "mass": 0.1, "velocity": [0, -2.0, 0]},
                                    (0, 0, 0), pins=()), precision="f64")
    masses = sim.system.arrays.masses[:, None]
    before = (masses * sim.velocities()).sum(axis=0)
    sim.step(200)   # the contact starts at 0.075 s
    v = sim.velocities()
    np.testing.assert_allclose((masses * v).sum(axis=0), before, atol=1e-12)
    assert v[4, 1] > -0.5 and (masses[:4] * v[:4]).sum(axis=0)[1] < -0.15   # it passed its momentum on
    assert sim.solver.residual(sim.system) < 1e-6   # and stays out of the face


def test_a_torn_triangle_is_no_contact():
    # a particle resting on a coarse cloth's face; one corner of its triangle is pulled away
    # until the triangle's edge springs tear: then it is no contact (the drawn mesh drops it
    # too), and the particle falls through the hole
    layout = sandbox.Simulation(coarse({"position": [0, 1, 0]}, (0, -9.81, 0))).system.arrays
    corners = layout.bodies[0].triangles
    t = int(np.flatnonzero((corners == 3).any(axis=1))[0])   # a triangle at the bottom right corner
    centre = layout.positions[corners[t]].mean(axis=0)
    scene = coarse({"position": [float(centre[0]), H, float(centre[2])], "mass": 0.01}, (0, -9.81, 0),
                   pins=("top_left", "top_right", "bottom_left"))
    cloth = scene["bodies"][0]
    cloth["springs"] = {"structural": {"ks": 10.0, "tear_at": 0.1}, "shear": {"ks": 10.0, "tear_at": 0.1}}
    cloth["pins"].append({"at": "bottom_right", "motion": {"type": "keyframes", "keys": [
        {"time": 0.2}, {"time": 0.7, "offset": [1.0, 0.0, 1.0]}]}})
    sim = sandbox.Simulation(scene)
    contact = sim.solver.constraints[0]
    sim.step(150)
    assert t in contact.triangles.to_numpy()[4, :contact.triangle_count[4]]
    assert abs(sim.positions()[4, 1] - H) < 1e-4 and not len(sim.system.broken_springs())
    sim.step(650)
    assert len(sim.system.broken_springs()) and t not in contact.triangles.to_numpy()[4, :contact.triangle_count[4]]
    assert sim.positions()[4, 1] < -0.5
