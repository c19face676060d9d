"""The command line: validate, plugins, --set overrides, exit codes; and the runner behind it."""

import gc
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import sandbox
from sandbox.cli import default_scene, main
from sandbox.scene.overrides import apply_overrides, parse_override
from sandbox.runner import Runner, frame_dt, substeps_per_frame
from sandbox.viewer.video import ViewerNull

GOOD = """
dt: 0.001
bodies:
  - type: cloth
    resolution: [4, 4]
    pins: [top_edge]
"""
BAD = """
dt: -0.001
bodies:
  - type: cloth
    resolution: [4, 4]
    pinz: [top_edge]
"""


@pytest.fixture
def good(tmp_path):
    path = tmp_path / "good.yaml"
    path.write_text(GOOD)
    return path


@pytest.fixture
def bad(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(BAD)
    return path


def test_validate_ok_and_problems_with_positions(good, bad, capsys):
    assert main(["validate", str(good)]) == 0
    assert capsys.readouterr().out.strip() == f"{good}: ok"
    assert main(["validate", str(good), str(bad)]) == 2
    out = capsys.readouterr().out
    assert f"{bad}:2:" in out and "dt" in out           # line 2: dt
    assert f"{bad}:6:" in out and "pinz" in out and "did you mean 'pins'" in out


def test_set_overrides_reach_validation(good, capsys):
    assert main(["validate", str(good), "--set", "dt=-1"]) == 2
    assert "dt" in capsys.readouterr().out
    assert main(["validate", str(good), "--set", "bodies.0.springs.structural.ks=800",
                 "--set", "wind.speed=4"]) == 0
    assert main(["validate", str(good), "--set", "bodies.3.mass=1"]) == 2
    assert "not an index" in capsys.readouterr().out
    assert main(["validate", str(good), "--set", "nonsense"]) == 2


def test_override_values_are_yaml_1_2():
    assert parse_override("dt=1e-3") == (("dt",), 1e-3)            # a float in YAML 1.2, text in 1.1
    assert parse_override("bodies.0.pins=[0, 3]") == (("bodies", 0, "pins"), [0, 3])
    assert parse_override("wind.enabled=false") == (("wind", "enabled"), False)
    assert parse_override("name=on") == (("name",), "on")             # not a boolean in YAML 1.2
    data = {"dt": 0.01, "bodies": [{"type": "cloth", "springs": {"structural": {"ks": 1.0}}}]}
    out = apply_overrides(data, ["bodies.0.springs.structural.ks=800", "bodies.0.springs.structural.ks=900"])
    assert out["bodies"][0]["springs"]["structural"]["ks"] == 900
    assert data["bodies"][0]["springs"]["structural"]["ks"] == 1.0   # the input is not changed
    scene = sandbox.load_scene(data, ["bodies.0.springs.structural.ks=800", "dt=0.0005"])
    assert scene.dt == 0.0005 and scene.bodies[0].springs.structural.ks == 800.0


def test_plugins_lists_every_integrator_with_description_and_origin(capsys):
    assert main(["plugins"]) == 0
    out = capsys.readouterr().out
    lines = {line.split()[0]: line for line in out.splitlines() if line.startswith("  ")}
    for name in sandbox.integrators():
        assert name in lines
        assert "built-in" in lines[name] or "entry point" in lines[name] or "file" in lines[name]
    assert "Classic fourth-order" in lines["rk4"]
    assert "constraints:" in out


def test_usage_errors_exit_2(good, tmp_path, capsys):
    assert main([]) == 2
    assert main(["render", "--no-such-flag"]) == 2
    assert main(["render", str(good), "--size", "12by10"]) == 2
    assert main(["render", str(tmp_path / "missing.yaml")]) == 2
    assert "cannot read scene file" in capsys.readouterr().err
    assert main(["render", str(good), "--integrator", "rk5", "-o", str(tmp_path / "x.mp4")]) == 2
    assert "did you mean 'rk4'" in capsys.readouterr().err
    assert not (tmp_path / "x.mp4").exists()


def test_view_without_a_display_says_so_and_suggests_render(good):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = subprocess.run([sys.executable, "-m", "sandbox", "view", str(good)], env=env,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 4
    assert "no display" in result.stderr and "render" in result.stderr
    assert "Traceback" not in result.stderr


def test_default_scene_is_shipped_and_valid():
    assert default_scene().is_file()
    scene = sandbox.load_scene(default_scene())
    assert scene.name == "cape"
    packaged = Path(sandbox.__file__).parent / "data" / "cape.yaml"
    assert sandbox.load_scene(packaged).name == "cape"
    repo_copy = Path(__file__).parent.parent / "scenes" / "cape.yaml"
    if repo_copy.exists():
        assert packaged.read_text() == repo_copy.read_text(), \
            "sandbox/data/cape.yaml (what an installed cloth-sandbox renders) must be a copy of scenes/cape.yaml"


# --------------------------------------------------------------------------- runner


class Recorder(ViewerNull):
    """A backend that remembers the time of every frame shown and carries on after divergence."""

    def __init__(self, carry_on=True):
        self.times, self.errors, self.carry_on = [], [], carry_on

    def show(self, runner):
        self.times.append(runner.simulation.time)

    def diverged(self, runner, error):
        self.errors.append(error)
        return self.carry_on


def _pendulum(dt=0.001, integrator="symplectic_euler", ks=50.0):
    return sandbox.Simulation({
        "dt": dt, "gravity": [0.0, -9.81, 0.0], "integrator": integrator,
        "bodies": [{"type": "particles", "particles": [
            {"position": [0.0, 0.0, 0.0], "pinned": True}, {"position": [0.5, 0.0, 0.0], "mass": 0.1}],
            "springs": [{"i": 0, "j": 1, "ks": ks}]}]})


def test_substeps_per_frame_is_round_one_over_fps_dt():
    assert substeps_per_frame(60, 0.001) == 17
    assert substeps_per_frame(30, 0.0005) == 67
    assert substeps_per_frame(30, 0.1) == 1


def test_frame_dt_puts_frames_at_exactly_k_over_fps():
    assert frame_dt(30, 0.02) == 1 / 60            # 1.67 steps per frame: 2 of 1/60 s (euler_explodes)
    assert frame_dt(30, 0.01) == 1 / 90            # 3.33: 3 of 1/90 s (euler_spiral)
    assert frame_dt(60, 1 / 600) == 1 / 600        # already divides the frame
    assert frame_dt(30, 1.0) == 1.0                # a step of 30 frames
    assert frame_dt(30, 0.05) == 2 / 30            # 1.5 frames per step: 2 of them
    assert [substeps_per_frame(30, 1 / 15, k) for k in range(5)] == [1, 0, 1, 0, 1]
    for fps, dt in [(30, 0.02), (30, 0.01), (24, 0.0015), (60, 0.07), (29.97, 0.001)]:
        backend = Recorder()
        Runner(_pendulum(dt=frame_dt(fps, dt)), backend, fps=fps, frames=61).run()
        step = frame_dt(fps, dt)
        shown = [math.floor(k / (fps * step) + 1e-9) * step for k in range(61)]  # the last step at or before k / fps
        assert np.allclose(backend.times, shown, rtol=1e-6, atol=1e-9), (fps, dt)
        assert backend.times[-1] == pytest.approx(60 / fps, rel=1e-6, abs=step)
    runner = Runner(_pendulum(), ViewerNull(), fps=50)
    runner.set_dt(0.0011)                          # the viewer's dt slider: 18.2 steps per frame
    assert runner.simulation.dt == 1 / 900 and runner.substeps == 18


def test_runner_frames_advance_one_frame_of_substeps_each():
    backend = Recorder()
    Runner(_pendulum(), backend, fps=50, frames=5).run()
    assert np.allclose(np.diff(backend.times), 20 * 0.001)
    assert len(backend.times) == 5 and backend.times[0] == 0.0


def test_an_adaptive_runner_advances_the_wall_clock_in_whole_steps(monkeypatch):
    import sandbox.runner as runner_module

    wall = [100.0]
    monkeypatch.setattr(runner_module.time, "perf_counter", lambda: wall[0])
    sim = _pendulum(dt=1 / 600)
    runner = Runner(sim, ViewerNull(), fps=60, adaptive=True)
    runner.advance()                               # the first frame: one frame of 1 / fps
    assert runner.last_substeps == 10 and sim.time == pytest.approx(10 / 600)
    steps = []
    for gap in (0.040, 0.0425, 0.0425, 0.0425, 0.1):   # a display drawing 25, then 23.5, then 10 frames/s
        wall[0] += gap
        runner.advance()
        steps.append(runner.last_substeps)
    assert steps == [24, 25, 26, 25, 60]           # the remainder of a step is carried to the next frame
    assert sim.time == pytest.approx((10 + 24 + 25 + 26 + 25 + 60) / 600)
    assert 10 / 600 + 0.2675 - sim.time < 1 / 600  # simulated time keeps to the wall clock within a step
    wall[0] += 3.0                                 # a long frame (a compilation) is caught up only so far
    runner.advance()
    assert runner.last_substeps == round(runner_module.CATCH_UP_LIMIT * 600)
    runner.paused = True
    runner.advance()
    runner.paused = False
    wall[0] += 5.0                                 # resuming after a pause owes nothing for the pause
    runner.advance()
    assert runner.last_substeps == 10
    runner.request_step()                          # a single step (n) is a frame of 1 / fps, whatever the gap
    wall[0] += 2.0
    runner.advance()
    assert runner.last_substeps == 10 and runner.paused
    runner.paused = False
    runner.advance()
    step_frame = runner.interaction.step_frame

    def compiling(substeps):                       # a step that takes 1.5 s (a new integrator compiles)
        wall[0] += 1.5
        step_frame(substeps)

    runner.interaction.step_frame = compiling
    wall[0] += 0.05
    runner.advance()
    runner.interaction.step_frame = step_frame
    wall[0] += 0.05
    runner.advance()                               # the compilation is not owed: 50 ms are 30 steps
    assert runner.last_substeps == 30
    fixed = Runner(_pendulum(dt=1 / 600), ViewerNull(), fps=60)   # --fps given: 1 / fps a frame
    wall[0] += 0.1
    fixed.advance()
    assert fixed.last_substeps == 10


def test_divergence_is_handed_to_the_backend_and_the_last_finite_state_kept():
    sim = _pendulum(dt=0.05, integrator="explicit_euler", ks=5000.0)
    backend = Recorder(carry_on=True)
    runner = Runner(sim, backend, fps=20, frames=40)
    runner.run()
    assert len(backend.errors) == 1 and runner.paused
    assert sim.system.state_is_finite()
    assert backend.times[-1] == backend.times[-2]         # paused after the divergence
    with pytest.raises(sandbox.Diverged):                  # a backend that does not carry on ends the run
        Runner(_pendulum(dt=0.05, integrator="explicit_euler", ks=5000.0), Recorder(carry_on=False),
               fps=20, frames=40).run()


def test_the_runner_takes_the_compiled_frames_measurement_and_still_stops_at_the_diverging_frame(monkeypatch):
    # a frame compiled in frame mode measures the state it leaves (Simulation.state_checked), so the
    # runner launches no reduction of its own for it; a diverging simulation is caught at the same
    # frame as on the Python path, which the runner checks after every frame (the in-kernel checks
    # every check_interval steps are out of the way here)
    from sandbox.system import ParticleSystem

    calls = []
    health = ParticleSystem.health
    monkeypatch.setattr(ParticleSystem, "health", lambda self: calls.append(1) or health(self))
    seen = {}
    for fused in (True, False):
        sim = _pendulum(dt=0.05, integrator="explicit_euler", ks=5000.0)
        sim.fused, sim.check_interval = fused, 10 ** 9
        backend, calls[:] = Recorder(carry_on=True), []
        Runner(sim, backend, fps=20, frames=40).run()
        seen[fused] = backend.times, backend.errors[0].time, len(calls)
        assert len(backend.errors) == 1 and sim.system.state_is_finite()
        assert sim.state_checked is False   # (restored after the divergence: not measured since)
    (times, when, fused_calls), (python_times, python_when, python_calls) = seen[True], seen[False]
    assert times == python_times and when == python_when and len(times) == 40
    assert fused_calls == 1 and python_calls == times.index(times[-1]) + 1   # the alarm's own; one a frame
    sim = _pendulum()
    sim.step(10)
    assert sim.state_checked
    sim.reset()
    assert not sim.state_checked


def test_drag_moves_the_grabbed_particle_to_the_target_over_the_substeps():
    sim = _pendulum()
    runner = Runner(sim, ViewerNull(), fps=50)
    interaction = runner.interaction
    assert interaction.pick([0.5, 0.0, 5.0], [0.0, 0.0, -1.0]) == 1
    assert interaction.pick([3.0, 3.0, 5.0], [0.0, 0.0, -1.0]) is None
    interaction.grab(1)
    interaction.follow = 1.0
    interaction.drag_to([0.6, 0.2, 0.0])
    runner.advance()
    assert np.allclose(sim.positions()[1], [0.6, 0.2, 0.0], atol=1e-6)
    assert np.allclose(sim.velocities()[1], [0.1 / 0.02, 0.2 / 0.02, 0.0], rtol=1e-5)
    interaction.release()                                  # thrown with the hand's velocity
    assert float(sim.system.inv_mass[1]) == pytest.approx(10.0)
    assert not interaction.toggle_pin(0)                   # the anchor comes free
    assert interaction.toggle_pin(1)
    runner.advance()
    assert np.allclose(sim.positions()[1], [0.6, 0.2, 0.0], atol=1e-6)


def test_the_command_line_starts_without_taichi_so_ctrl_c_at_start_up_is_handled():
    # the signal handlers are installed first thing in main(); everything heavy is imported after
    code = "import sys, sandbox.cli; print('taichi' in sys.modules, 'sandbox.simulation' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]
    assert sandbox.Simulation.__module__ == "sandbox.simulation"   # names still load on first use
    assert {"Simulation", "register_integrator", "Evaluate"} <= set(dir(sandbox))


def test_a_runner_refuses_an_object_that_is_not_a_backend():
    class Half:
        def open(self, runner):
            pass

        def show(self, runner):
            pass

    with pytest.raises(TypeError, match="Half is not a viewer backend: it lacks is_open, diverged, close"):
        Runner(_pendulum(), Half(), fps=50)


def test_the_video_progress_bar_counts_frames_on_a_terminal_and_is_silent_elsewhere():
    import io

    from sandbox.viewer.video import Progress

    terminal, pipe = io.StringIO(), io.StringIO()
    bars = [Progress(10, enabled=True, stream=terminal), Progress(10, stream=pipe)]   # a StringIO is no tty
    for bar in bars:
        bar.restart()
        for k in range(1, 11):
            bar.update(k)
        bar.finish()
    assert " 3/10" in terminal.getvalue() and "10/10" in terminal.getvalue() and "frames" in terminal.getvalue()
    assert pipe.getvalue() == ""


def test_the_command_keeps_its_start_up_heap_out_of_the_cycle_collector(monkeypatch):
    # cli.entry, the console script and ``python -m sandbox``, freezes what start-up made before main
    # runs and what is left when it returns (its finalisation then walks none of it), after ending
    # Taichi's runtime (which writes the offline cache as it is collected); main, which the tests
    # call, does neither
    from sandbox import cli, runtime

    root = Path(__file__).resolve().parents[1]
    assert 'cloth-sandbox = "sandbox.cli:entry"' in (root / "pyproject.toml").read_text()
    assert "sys.exit(entry())" in (root / "sandbox" / "__main__.py").read_text()
    gc.collect()
    before, seen = gc.get_freeze_count(), []
    monkeypatch.setattr(cli, "main", lambda: seen.append(gc.get_freeze_count()) or 3)
    monkeypatch.setattr(runtime, "finish", lambda: seen.append("finish"))   # (not this process's runtime)
    try:
        assert cli.entry() == 3
        assert seen[0] > before and seen[1:] == ["finish"] and gc.get_freeze_count() >= seen[0]
    finally:
        gc.unfreeze()
    assert gc.get_freeze_count() == 0
