"""Hot reload: a plugin file edited on disk, reloaded, runs its new code from the state it had."""

import numpy as np
import pytest

import sandbox
from sandbox.reload import reload_plugins, switch_integrator

PLUGIN = '''
import taichi as ti
import sandbox

@sandbox.register_integrator("reloadable")
@ti.data_oriented
class Reloadable(sandbox.Integrator):
    """Symplectic Euler with a velocity factor, to see which code runs."""
    def plan(self):
        s = self.system
        return [sandbox.Evaluate(s.x, s.v, s.a), sandbox.Update(self._kick_drift)]

    @ti.func
    def _kick_drift(self, p, dt):
        self.system.v[p] = FACTOR * (self.system.v[p] + dt * self.system.a[p])
        self.system.x[p] += dt * self.system.v[p]
'''
SCENE = {"dt": 0.01, "gravity": [0, -10, 0], "bodies": [{"type": "particles", "particles": [
    {"position": [0, 0, 0], "velocity": [1, 0, 0]}]}]}


def test_an_edited_plugin_runs_its_new_code_from_the_same_state(tmp_path):
    path = tmp_path / "reloadable.py"
    path.write_text(PLUGIN.replace("FACTOR", "1.0"))
    sim = sandbox.Simulation({**SCENE, "integrator": str(path)}, precision="f64")
    sim.step(10)
    np.testing.assert_allclose(sim.velocities()[0], [1.0, -1.0, 0.0], atol=1e-12)   # v = v0 + g t
    x, t = sim.positions(), sim.time
    path.write_text(PLUGIN.replace("FACTOR", "0.0"))         # the new code stops the particle dead
    message = reload_plugins(sim)
    assert "reloaded reloadable.py" in message and "runs its new code" in message
    np.testing.assert_array_equal(sim.positions(), x)        # the state is kept, time too
    assert sim.time == t and sim.integrator_name == "reloadable"
    sim.step(3)
    np.testing.assert_array_equal(sim.velocities()[0], [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(sim.positions(), x)

    path.write_text(PLUGIN.replace("FACTOR", "0.5").replace("def plan", "def plan(:"))   # a syntax error
    with pytest.raises(sandbox.PluginError, match=rf"{path}:\d+: SyntaxError"):
        reload_plugins(sim)
    path.write_text(PLUGIN.replace("FACTOR", "undefined_factor"))   # a Taichi compile error
    with pytest.raises(sandbox.PluginError, match=rf"{path}:15: .*undefined_factor"):
        reload_plugins(sim)
    sim.step(2)                                              # the previous code was kept each time
    assert sim.time == pytest.approx(t + 0.05) and sim.integrator_name == "reloadable"
    np.testing.assert_array_equal(sim.velocities()[0], [0.0, 0.0, 0.0])


def test_switching_to_a_failing_integrator_keeps_the_previous_one_and_the_state(tmp_path):
    path = tmp_path / "broken.py"
    path.write_text(PLUGIN.replace('"reloadable"', '"broken"').replace("FACTOR", "missing_name"))
    sim = sandbox.Simulation(SCENE, precision="f64", integrator="verlet")
    sim.step(5)
    x, v = sim.positions(), sim.velocities()
    with pytest.raises(sandbox.PluginError, match=rf"{path}:15"):
        switch_integrator(sim, str(path))
    assert sim.integrator_name == "verlet" and sim.steps == 5
    np.testing.assert_array_equal(sim.positions(), x)
    np.testing.assert_array_equal(sim.velocities(), v)


def test_the_viewers_u_key_reloads_the_plugin_and_keeps_running_on_a_broken_edit(tmp_path):
    import shutil

    if not (shutil.which("Xvfb") and shutil.which("xdotool")):
        pytest.skip("needs Xvfb and xdotool")
    from test_viewer import SCENE, Viewer, _free_display  # the viewer's own harness
    import subprocess
    import time
    from pathlib import Path

    n = _free_display()
    xvfb = subprocess.Popen(["Xvfb", f":{n}", "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    while not Path(f"/tmp/.X11-unix/X{n}").exists():
        time.sleep(0.05)
    plugin = tmp_path / "reloadable.py"
    plugin.write_text(PLUGIN.replace("FACTOR", "1.0"))
    scene = SCENE.replace("gravity: [0.0, 0.0, 0.0]", "gravity: [0.0, -9.81, 0.0]").replace(
        "integrator: symplectic_euler", "integrator: ./reloadable.py")
    v = Viewer(f":{n}", tmp_path, scene_text=scene)
    try:
        start = v.wait_running()
        assert start["integrator"] == "reloadable"
        plugin.write_text(PLUGIN.replace("FACTOR", "0.0"))          # the cloth stops dead
        v.xdotool("key", "u")
        reloaded = v.wait_for(lambda s: "runs its new code" in s["message"])
        later = v.wait_for(lambda s: s["time"] > reloaded["time"] + 0.05)
        again = v.wait_for(lambda s: s["time"] > later["time"] + 0.05)
        np.testing.assert_array_equal(again["positions"], later["positions"])
        plugin.write_text(PLUGIN.replace("FACTOR", "undefined_factor"))   # a broken edit: old code runs on
        v.xdotool("key", "u")
        failed = v.wait_for(lambda s: "reload failed" in s["message"])
        assert f"{plugin}:15" in failed["message"] and failed["integrator"] == "reloadable"
        v.wait_for(lambda s: s["time"] > failed["time"] + 0.05)
        v.xdotool("key", "Escape")
        v.proc.communicate(timeout=30)
        assert v.proc.returncode == 0
    finally:
        v.close()
        xvfb.terminate()
        xvfb.wait(10)
