"""Viewer frame rate: ``cloth-sandbox view`` of a scene against a bare GGUI window, same run.

The bare window is what GGUI alone costs: a window of the same size draws the
scene's first frame (the same triangles, lights and pins as static fields, in
one mesh and one particles call; see render_rate.py) and a panel with as many widgets as the
viewer's (texts, buttons, sliders, checkboxes), polls events and presents, and
nothing else. The viewer is the real :class:`~sandbox.viewer.ViewerWindow`
driven by the :class:`~sandbox.runner.Runner`, once simulating and once
paused (its own cost). Both windows get the same frame-rate cap (``--fps``).
Rounds alternate bare, viewer, paused viewer; figures are medians over
rounds, ratios medians of round-by-round ratios. Last, the first frame of a
``cloth-sandbox view`` process (warm kernel cache): from the start of the
process to the state dump its first frame writes.

Needs a display and a Vulkan driver; without ``DISPLAY`` it starts its own
Xvfb (``apt-get install xvfb``; Mesa's lavapipe renders on the CPU).

    python benchmarks/viewer_rate.py                 # the cape, 1280x720, 3 rounds of 120 frames
    python benchmarks/viewer_rate.py --frames 300 --rounds 5 [SCENE]

Target (issue 8): the viewer at >= 0.8x the bare window's frame rate, real
time, first frame <= 5 s with a warm cache.
"""

from __future__ import annotations

import argparse
import atexit
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("XDG_RUNTIME_DIR", "/tmp")


def _start_xvfb():
    for n in range(90, 200):
        if not Path(f"/tmp/.X11-unix/X{n}").exists() and not Path(f"/tmp/.X{n}-lock").exists():
            break
    xvfb = subprocess.Popen(["Xvfb", f":{n}", "-screen", "0", "1920x1080x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for _ in range(100):
        if Path(f"/tmp/.X11-unix/X{n}").exists():
            break
        time.sleep(0.05)
    os.environ["DISPLAY"] = f":{n}"
    return xvfb


def bare_window(picture, size, frames: int, fps: float) -> float:
    """Frames per second of a GGUI window drawing ``picture`` with a panel (first frame excluded)."""
    import taichi as ti

    from sandbox.viewer.render import BACKGROUND
    from sandbox.viewer.video import _window

    window = _window("bare", size, show=True, fps=fps)
    canvas, scene, camera = window.get_canvas(), window.get_scene(), ti.ui.Camera()
    gui = window.get_gui()
    values = {"f": [0.5] * 6, "b": [True] * 6}
    times = []
    for _ in range(frames + 1):
        window.get_events(ti.ui.PRESS)
        window.get_cursor_pos()
        picture.draw(scene, camera)
        canvas.set_background_color(BACKGROUND)
        canvas.scene(scene)
        with gui.sub_window("bare", 0.7, 0.0, 0.3, 1.0) as w:
            for k in range(6):
                w.text(f"line {k}: {time.perf_counter():.3f}")
            for k in range(4):
                w.button(f"button {k}")
            for k in range(6):
                values["f"][k] = w.slider_float(f"slider {k}", values["f"][k], 0.0, 1.0)
            for k in range(6):
                values["b"][k] = w.checkbox(f"box {k}", values["b"][k])
            for k in range(12):
                w.text(f"{'key':>10}  control {k}")
        window.show()
        times.append(time.perf_counter())
    window.destroy()
    return (len(times) - 2) / (times[-1] - times[1])


def viewer(scene, size, frames: int, fps: float, paused: bool, arch: str = "cpu", adaptive: bool = False):
    """Frames per second of the viewer (first frame excluded), real-time factor, stage means [s].

    ``adaptive``: as ``cloth-sandbox view`` runs without ``--fps``: each frame advances the
    wall-clock time since the last one in whole steps of dt (``Runner(adaptive=True)``), and
    the window draws as fast as it can, capped at ``fps``."""
    import sandbox
    from sandbox.runner import Runner
    from sandbox.viewer.window import ViewerWindow

    class Window(ViewerWindow):
        def show(self, runner):
            super().show(runner)
            self.shown.append((time.perf_counter(), runner.simulation.time))

    first = 1   # the frames measured start here: the first opens the window and compiles

    class TimedRunner(Runner):
        def advance(self):
            clock = getattr(self.backend, "clock", None)  # (an older viewer has none)
            if clock is not None:
                clock.start()
            super().advance()
            if clock is not None:
                clock.lap("simulation")
                if self.frame == first:  # (the first frame opens the window and compiles): not in the split
                    clock.clear()

    sim = sandbox.Simulation(scene, arch=arch)
    window = Window(size=size, fps=fps, paused=paused)
    window.shown = []
    TimedRunner(sim, window, fps=fps, frames=frames + 1, adaptive=adaptive).run()
    (w0, t0), (w1, t1) = window.shown[first], window.shown[-1]
    means = window.clock.means() if hasattr(window, "clock") else {}  # (an older viewer has none)
    return (len(window.shown) - 1 - first) / (w1 - w0), (t1 - t0) / (w1 - w0), means


def first_frame(scene, size, arch: str = "cpu") -> float:
    """Seconds from starting ``cloth-sandbox view`` to its first frame (the first state dump)."""
    with tempfile.TemporaryDirectory() as folder:
        dump = Path(folder) / "state.json"
        start = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "sandbox", "view", str(scene),
                                 "--size", f"{size[0]}x{size[1]}", "--state-dump", str(dump), "--arch", arch],
                                cwd=folder,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            while not dump.exists():
                if proc.poll() is not None:
                    raise RuntimeError(f"cloth-sandbox view exited with {proc.returncode}")
                time.sleep(0.01)
            return time.perf_counter() - start
        finally:
            proc.kill()
            proc.wait()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", nargs="?", type=Path)
    parser.add_argument("--size", default="1280x720")
    parser.add_argument("--frames", type=int, default=120)
    parser.add_argument("--fps", type=float, default=60.0, help="the frame-rate cap of both windows (60)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--arch", default="cpu", help="Taichi backend of the simulation (cpu)")
    parser.add_argument("--adaptive", action="store_true",
                        help="the viewer as 'cloth-sandbox view' runs it without --fps: each frame advances "
                             "the wall-clock time since the last one, so it keeps real time at any frame rate")
    args = parser.parse_args(argv)
    xvfb = None
    if not os.environ.get("DISPLAY"):
        if not shutil.which("Xvfb"):
            sys.exit("no DISPLAY and no Xvfb to start one (apt-get install xvfb)")
        xvfb = _start_xvfb()
    try:
        run(args)
    finally:
        if xvfb is not None:
            xvfb.terminate()
            xvfb.wait(10)


def run(args):
    import sandbox
    from sandbox.cli import default_scene

    sys.path.insert(0, str(Path(__file__).parent))
    from render_rate import StaticPicture

    scene = (args.scene or default_scene()).resolve()
    folder = tempfile.mkdtemp(prefix="viewer_rate.")
    atexit.register(shutil.rmtree, folder, True)
    os.chdir(folder)  # GGUI leaves imgui.ini in the current folder
    size = tuple(int(v) for v in args.size.split("x"))
    sandbox.init(args.arch, "f32")
    # (without the ground's grid, as the figures in the README were measured; render_rate.py draws it)
    picture = StaticPicture(sandbox.Simulation(scene, arch=args.arch), size[1], grid=False)
    bare_window(picture, size, 3, args.fps)
    viewer(scene, size, 3, args.fps, False, args.arch)  # compile everything once (and fill the kernel cache)
    bare, live, paused, realtime, stages = [], [], [], [], []
    for k in range(args.rounds):
        bare.append(bare_window(picture, size, args.frames, args.fps))
        fps, factor, medians = viewer(scene, size, args.frames, args.fps, False, args.arch, args.adaptive)
        live.append(fps)
        realtime.append(factor)
        stages.append(medians)
        paused.append(viewer(scene, size, args.frames, args.fps, True, args.arch)[0])
        print(f"round {k + 1}: bare {bare[-1]:.1f} fps, viewer {fps:.1f} fps ({factor:.2f}x real time), "
              f"paused {paused[-1]:.1f} fps", flush=True)
    first = first_frame(scene, size, args.arch)
    print(f"\n{scene.name}, {size[0]}x{size[1]}, cap {args.fps:g} fps, {args.frames} frames, "
          f"{args.rounds} rounds, arch={args.arch}, {os.cpu_count()} CPUs, "
          f"DISPLAY={os.environ['DISPLAY']} (medians)")
    print(f"{'run':<28}{'fps':>8}{'x bare':>8}")
    print(f"{'bare GGUI window + panel':<28}{statistics.median(bare):8.1f}{1.0:8.2f}")
    for label, rows in (("viewer, simulating", live), ("viewer, paused", paused)):
        ratio = statistics.median(a / b for a, b in zip(rows, bare))
        print(f"{label:<28}{statistics.median(rows):8.1f}{ratio:8.2f}")
    substeps = round(1 / (args.fps * sandbox.Simulation(scene).dt))
    pacing = ("adaptive: each frame the wall-clock time since the last, in steps of dt"
              if args.adaptive else f"{substeps} substeps a frame")
    print(f"viewer real-time factor: {statistics.median(realtime):.2f}x (simulated seconds per second; {pacing})")
    print(f"first frame of 'cloth-sandbox view' (warm cache): {first:.2f} s")
    print("\nviewer stages after the first frame, ms a frame (means, medians over rounds):")
    for stage in stages[0]:
        print(f"  {stage:<20}{1e3 * statistics.median(s[stage] for s in stages):8.2f}")
    print(f"  {'sum':<20}{1e3 * statistics.median(sum(s.values()) for s in stages):8.2f}"
          f"   (1000 / fps: {1e3 / statistics.median(live):.2f})")


if __name__ == "__main__":
    main()
