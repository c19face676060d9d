"""Headless export speed: ``cloth-sandbox render`` of a scene against a bare GGUI loop, same run.

The bare loop is what GGUI alone costs for the picture: an off-screen window
of the same size draws the scene's first frame (the same triangles, lights
and pins, built once with numpy as static fields, in one mesh and one
particles call) and reads every frame back with
``get_image_buffer_as_numpy``, and nothing else: no simulation, no
conversion, no encoding. The export runs the real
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
from sandbox.viewer.render import (BACKGROUND, CLOTH_COLOURS, OBSTACLE_COLOUR, PIN_COLOUR,  # noqa: E402
                                   scene_bounds)
from sandbox.viewer.shapes import obstacle_mesh  # noqa: E402
from sandbox.viewer.video import ViewerVideo, _window  # noqa: E402


class StaticPicture:
    """The scene's first frame as plain fields, built with numpy (not by the viewer), drawn by GGUI calls."""

    def __init__(self, sim):
        x = sim.positions()
        lo, hi = scene_bounds(sim)
        extent = float(np.linalg.norm(hi - lo)) or 1.0
        points, normals, colours = [], [], []
        for obstacle in sim.obstacles:
            body, body_n, triangles = obstacle_mesh(obstacle, extent)
            pose, corners = obstacle.state_at(0.0), triangles.reshape(-1)
            points.append(pose.center + body[corners] @ pose.rotation.T)
            normals.append(body_n[corners] @ pose.rotation.T)
            colours.append(np.tile(OBSTACLE_COLOUR, (len(corners), 1)))
        for body in sim.system.bodies:
            if body.type != "cloth":
                continue
            nx, ny = body.grid
            grid = x[body.first_particle:body.first_particle + nx * ny].reshape(ny, nx, 3)
            pad = np.pad(grid, ((1, 1), (1, 1), (0, 0)), mode="edge")
            n = np.cross(pad[1:-1, 2:] - pad[1:-1, :-2], pad[:-2, 1:-1] - pad[2:, 1:-1]).reshape(-1, 3)
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
            corners = body.triangles.reshape(-1)
            points.append(x[corners])
            normals.append(n[corners - body.first_particle])
            colours.append(np.tile(CLOTH_COLOURS[0][0], (len(corners), 1)))
        self.count = sum(len(p) for p in points)
        self.pos, self.normal, self.colour = (self._field(a) for a in (points, normals, colours))
        pinned = x[sim.system.inv_mass.to_numpy() == 0]
        self.n_pinned = len(pinned)
        self.pinned = self._field([pinned])
        self.radius = 0.01 * extent
        self.camera = OrbitCamera.framing(lo, hi, sim.scene.camera)

    @staticmethod
    def _field(arrays):
        data = np.concatenate(arrays).astype(np.float32) if arrays else np.zeros((0, 3), np.float32)
        field = ti.Vector.field(3, ti.f32, max(len(data), 1))
        if len(data):
            field.from_numpy(data)
        return field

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
            scene.particles(self.pinned, radius=self.radius, color=PIN_COLOUR, index_count=self.n_pinned)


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
        clock = getattr(self.backend, "clock", None)  # (an older exporter has none)
        if clock is not None:
            clock.start()
        super().advance()
        if clock is not None:
            clock.lap("simulation")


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
    return seconds, video.clock.medians() if hasattr(video, "clock") else {}, ffmpeg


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
