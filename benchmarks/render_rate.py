"""Headless export speed: ``cloth-sandbox render`` of a scene against a bare GGUI loop, same run.

The bare loop is what GGUI alone costs for the picture: an off-screen window
of the same size draws the scene's first frame (the same triangles, colours,
lights and pins, as static fields, with the same draw calls) and reads every
frame back with ``get_image_buffer_as_numpy``, and nothing else: no
simulation, no conversion, no encoding. The export runs the real
:class:`~sandbox.viewer.ViewerVideo` through the :class:`~sandbox.runner.Runner`
into an H.264 file, from opening the window to the renamed MP4; once with the
simulation and once paused, which is the export's own cost. Rounds alternate
bare, export, paused export; the figures are medians over rounds, the ratios
medians of round-by-round ratios. Then one ``cloth-sandbox render`` subprocess
gives the whole command's time, start-up and compilation included.

    python benchmarks/render_rate.py                     # the cape, 1280x720, 3 rounds of 60 frames
    python benchmarks/render_rate.py --frames 180 --rounds 5 --size 1280x720 [SCENE]

Target (issue 8): export <= 1.3x the bare loop.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("XDG_RUNTIME_DIR", "/tmp")

import numpy as np  # noqa: E402
import taichi as ti  # noqa: E402

import sandbox  # noqa: E402
from sandbox.cli import default_scene  # noqa: E402
from sandbox.runner import Runner  # noqa: E402
from sandbox.viewer.camera import OrbitCamera  # noqa: E402
from sandbox.viewer.render import BACKGROUND, PIN_COLOUR, DrawOptions, SceneRenderer, scene_bounds  # noqa: E402
from sandbox.viewer.video import ViewerVideo, _window  # noqa: E402


class StaticPicture:
    """The scene's first frame as plain fields, drawn with GGUI calls only."""

    def __init__(self, sim):
        renderer = SceneRenderer(sim)
        renderer.update()

        def copy(field, count=None):
            data = field.to_numpy()[:count]
            out = ti.Vector.field(3, ti.f32, max(len(data), 1))
            if len(data):
                out.from_numpy(data)
            return out

        self.count = renderer.n_corners
        self.pos, self.normal = copy(renderer.mesh_pos), copy(renderer.mesh_normal)
        self.colour = copy(renderer.mesh_checker)
        self.n_pinned = renderer.n_pinned
        self.pinned = copy(renderer.pinned, renderer.n_pinned)
        self.radius = renderer.radius
        self.camera = OrbitCamera.framing(*scene_bounds(sim), sim.scene.camera)

    def draw(self, scene, camera):
        eye = self.camera.eye()
        self.camera.apply(camera)
        scene.set_camera(camera)
        scene.ambient_light((0.35, 0.35, 0.38))
        scene.point_light(pos=tuple(float(c) for c in eye), color=(0.85, 0.85, 0.85))
        scene.point_light(pos=(float(eye[0]) + 5.0, float(eye[1]) + 10.0, float(eye[2]) - 3.0),
                          color=(0.35, 0.35, 0.35))
        if self.count:
            scene.mesh(self.pos, normals=self.normal, per_vertex_color=self.colour, two_sided=True)
        if self.n_pinned:
            scene.particles(self.pinned, radius=self.radius * 1.6, color=PIN_COLOUR, index_count=self.n_pinned)


def bare_loop(picture: StaticPicture, size, frames: int) -> float:
    """Seconds for a GGUI window to draw and read back ``frames`` frames (window creation included)."""
    start = time.perf_counter()
    window = _window("bare", size, show=False)
    canvas, scene, camera = window.get_canvas(), window.get_scene(), ti.ui.Camera()
    for _ in range(frames + 1):  # one more, as the export throws its first frame away
        picture.draw(scene, camera)
        canvas.set_background_color(BACKGROUND)
        canvas.scene(scene)
        window.get_image_buffer_as_numpy()
    window.destroy()
    return time.perf_counter() - start


class TimedRunner(Runner):
    """Books the simulation's share of a frame to the video's clock."""

    def advance(self):
        self.backend.clock.start()
        super().advance()
        self.backend.clock.lap("simulation")


def export(scene, size, frames: int, fps: float, paused: bool, out: Path):
    """Seconds for the exporter (open to renamed file), the stage medians [s], ffmpeg's CPU s a frame."""
    sim = sandbox.Simulation(scene)
    video = ViewerVideo(out, size=size, fps=fps, total_frames=frames, quiet=True)
    runner = TimedRunner(sim, video, fps=fps, frames=frames)
    runner.paused = paused
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    runner.run()
    seconds = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    ffmpeg = (after.ru_utime + after.ru_stime - children.ru_utime - children.ru_stime) / frames
    return seconds, video.clock.medians(), ffmpeg


def command(scene, size, frames: int, fps: float, out: Path) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "sandbox", "render", str(scene), "-o", str(out), "--quiet",
                    "--duration", repr(frames / fps), "--fps", repr(fps), "--size", f"{size[0]}x{size[1]}"],
                   check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", nargs="?", type=Path, default=default_scene())
    parser.add_argument("--size", default="1280x720")
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--no-command", action="store_true", help="skip the cloth-sandbox render subprocess")
    args = parser.parse_args(argv)
    size = tuple(int(v) for v in args.size.split("x"))
    sandbox.init("cpu", "f32")
    picture = StaticPicture(sandbox.Simulation(args.scene))
    bare_loop(picture, size, 2)  # compile GGUI's copy kernels
    rows = {"bare": [], "export": [], "paused": []}
    stages, ffmpeg = [], []
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "out.mp4"
        export(args.scene, size, 4, args.fps, False, out)  # compile everything once
        for k in range(args.rounds):
            rows["bare"].append(bare_loop(picture, size, args.frames))
            seconds, medians, cpu = export(args.scene, size, args.frames, args.fps, False, out)
            rows["export"].append(seconds)
            stages.append(medians)
            ffmpeg.append(cpu)
            rows["paused"].append(export(args.scene, size, args.frames, args.fps, True, out)[0])
            print(f"round {k + 1}: bare {rows['bare'][-1]:.2f} s, export {seconds:.2f} s, "
                  f"paused {rows['paused'][-1]:.2f} s", flush=True)
        whole = None if args.no_command else command(args.scene, size, args.frames, args.fps, out)
    n = args.frames
    print(f"\n{args.scene.name}, {size[0]}x{size[1]}, {n} frames, {args.rounds} rounds, arch=cpu, "
          f"{os.cpu_count()} CPUs (medians)")
    print(f"{'run':<34}{'s':>8}{'ms/frame':>10}{'x bare':>8}")
    for label, key in (("bare GGUI loop (render + readback)", "bare"), ("export, simulated", "export"),
                       ("export, simulation paused", "paused")):
        ratios = [a / b for a, b in zip(rows[key], rows["bare"])]
        med = statistics.median(rows[key])
        print(f"{label:<34}{med:8.2f}{1e3 * med / n:10.1f}{statistics.median(ratios):8.2f}")
    if whole is not None:
        print(f"{'cloth-sandbox render (process)':<34}{whole:8.2f}{1e3 * whole / n:10.1f}"
              f"{whole / statistics.median(rows['bare']):8.2f}")
    print("\nexport stages, ms a frame (medians; encoding runs beside them in ffmpeg):")
    for stage in stages[0]:
        print(f"  {stage:<20}{1e3 * statistics.median(s[stage] for s in stages):8.2f}")
    print(f"  {'ffmpeg CPU':<20}{1e3 * statistics.median(ffmpeg):8.2f}")


if __name__ == "__main__":
    main()
