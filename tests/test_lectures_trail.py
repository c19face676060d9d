"""The trail: the recent path of chosen particles, in the buffers and in a rendered video."""

from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

import sandbox
from sandbox.cli import main
from sandbox.scene import SceneError
from sandbox.viewer.trail import trail_of

SPIRAL = Path(__file__).resolve().parent.parent / "scenes" / "euler_spiral.yaml"


def spiral(frames=50, **extra):
    scene = sandbox.scene.load_scene(SPIRAL, [f"trail={{particles: [1], frames: {frames}}}"])
    return sandbox.Simulation(scene, integrator="explicit_euler", **extra)


def test_the_spiral_is_a_spiral():
    sim = spiral(frames=50)
    trail = trail_of(sim)
    seen = []
    for _ in range(80):  # 80 frames of 3 steps: the buffer keeps the last 50
        trail.update()
        seen.append(sim.positions()[1])
        sim.step(3)
    order = (trail.head - trail.count + np.arange(trail.count)) % trail.frames
    path = trail.points[0, order]
    np.testing.assert_allclose(path, np.array(seen[-50:]), atol=1e-6)
    radius = np.linalg.norm(path - sim.positions()[0], axis=1)
    assert np.all(np.diff(radius) > 0)  # explicit Euler: outwards at every frame
    assert trail.drawn == 2 * 49
    sim.reset()  # time goes back: the trail starts again
    trail.update()
    assert trail.count == 1 and trail.drawn == 0


def test_paused_time_adds_no_point():
    sim = spiral()
    trail = trail_of(sim)
    trail.update()
    sim.step(1)
    trail.update()
    trail.update()
    assert trail.count == 2


def test_a_particle_that_does_not_exist_is_named():
    with pytest.raises(SceneError, match=r"trail.particles\[1\]: particle 7 does not exist"):
        sandbox.scene.load_scene(SPIRAL, ["trail.particles=[1,7]"])


def test_the_video_shows_the_trail(tmp_path):
    frames = {}
    for name, extra in (("plain", ["--set", "trail="]), ("trail", ["--trail", "1"])):   # the scene has one
        out = tmp_path / f"{name}.mp4"
        assert main(["render", str(SPIRAL), "-o", str(out), "--duration", "1", "--fps", "10",
                     "--size", "160x120", "--quiet", "--no-caption", *extra]) == 0
        frames[name] = iio.imread(out, index=None).astype(float)
    difference = np.abs(frames["trail"] - frames["plain"]).max(axis=3) > 40
    assert difference[0].mean() == 0  # one point: nothing to draw yet
    assert difference[-1].mean() > difference[3].mean() > 0.001  # the path grows
