"""Headless export speed: ``cloth-sandbox render`` of a scene against a bare GGUI loop, same run.

The bare loop is what GGUI alone costs for the picture: an off-screen window
of the same size draws the scene's first frame (the same triangles, lights
and pins, built once with numpy as static fields, in one mesh and one
particles call; the ground's grid lines are the viewer's own quads, placed
once for the camera) and reads every frame back with
``get_image_buffer_as_numpy``, and nothing else: no simulation, no
conversion, no encoding. The export runs the real
:class:`~sandbox.viewer.ViewerVideo` through the :class:`~sandbox.runner.Runner`
into an H.264 file, from opening the window to the renamed MP4; once with the
simulation and once paused, which is the export's own cost. Rounds alternate
bare, export, paused export; the figures are medians over rounds, the ratios
medians of round-by-round ratios: of the whole run ("total", window creation,
compilation and the encoder's last flush included) and of a frame's median
wall time after the first step ("ms/frame"). The first step of a new
simulation compiles (or loads) its kernels and is shown apart. Then ``--processes``
alternations of a ``cloth-sandbox render`` process and of ``bare_render.py``
(the same bare loop as a process of its own, which imports only numpy and
Taichi and reads the picture from a file) give the whole command's time against
the bare loop's, start-up included on both sides; each alternation also runs the bare loop without
the grid's quads (which the bare loop lacked until 2026-12-24: the export's ratio to it is printed
too). (The export rounds run in this process, where
Taichi is already running, so they draw in line; the command draws in a process of its own,
``sandbox/viewer/beside.py``, and only the ``--processes`` figures measure that.)

    python benchmarks/render_rate.py                     # the cape, 1280x720, 3 rounds of 60 frames
    python benchmarks/render_rate.py --frames 180 --rounds 5 --processes 3 --size 1280x720 [SCENE]

Target (issue 8): export <= 1.3x the bare loop.
"""

from __future__ import annotations

import argparse
import atexit
import os
import resource
import shutil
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
from sandbox.viewer.render import (BACKGROUND, CLOTH_COLOURS, GRID_COLOUR, OBSTACLE_COLOUR,  # noqa: E402
                                   PIN_COLOUR, SceneRenderer, scene_bounds)
from sandbox.viewer.shapes import obstacle_mesh  # noqa: E402
from sandbox.viewer.video import ViewerVideo, _window  # noqa: E402


class StaticPicture:
    """The scene's first frame as plain fields, built with numpy (not by the viewer), drawn by GGUI calls;
    the ground's grid lines (unless not ``grid``) are the viewer's quads, placed for a view ``height_px`` high."""

    def __init__(self, sim, height_px: int = 720, grid: bool = True):
        x = sim.positions()
        lo, hi = scene_bounds(sim)
        extent = float(np.linalg.norm(hi - lo)) or 1.0
        self.camera = OrbitCamera.framing(lo, hi, sim.scene.camera)
        points, normals, colours = [], [], []
        if grid:  # (first, as in the viewer's triangle soup)
            renderer = SceneRenderer(sim)
            renderer.place_grid(self.camera, height_px)
            corners = renderer.n_grid_corners
            points.append(renderer.mesh_pos.to_numpy()[:corners])
            normals.append(renderer.mesh_normal.to_numpy()[:corners])
            colours.append(np.tile(GRID_COLOUR, (corners, 1)))
        for obstacle in sim.obstacles:
            body, body_n, triangles = obstacle_mesh(obstacle, extent)
            pose, corners = obstacle.pose_at(0.0), triangles.reshape(-1)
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
        self.arrays = {key: np.concatenate(a).astype(np.float32) if a else np.zeros((0, 3), np.float32)
                       for key, a in (("pos", points), ("normal", normals), ("colour", colours))}
        self.arrays["pinned"] = x[sim.system.inv_mass.to_numpy() == 0].astype(np.float32)
        self.pos, self.normal, self.colour, self.pinned = (
            self._field(self.arrays[key]) for key in ("pos", "normal", "colour", "pinned"))
        self.n_pinned = len(self.arrays["pinned"])
        self.radius = 0.01 * extent

    @staticmethod
    def _field(data):
        field = ti.Vector.field(3, ti.f32, max(len(data), 1))
        if len(data):
            field.from_numpy(data)
        return field

    def lights(self):
        """The ambient light, the point lights' places and their colours, as :meth:`draw` sets them."""
        eye = self.camera.eye()
        return ((0.35, 0.35, 0.38), [tuple(float(c) for c in eye), (float(eye[0]) + 5.0, float(eye[1]) + 10.0,
                                                                     float(eye[2]) - 3.0)],
                [(0.85, 0.85, 0.85), (0.35, 0.35, 0.35)])

    def save(self, path) -> None:
        """The picture as the ``.npz`` that ``bare_render.py`` draws (with the camera posed as :meth:`draw` does)."""
        camera = _PosedCamera()
        self.camera.apply(camera)  # (as draw poses it)
        ambient, lights, colours = self.lights()
        np.savez(path, **self.arrays, radius=self.radius, eye=camera.values["position"],
                 target=camera.values["lookat"], up=camera.values["up"], fov=camera.values["fov"][0],
                 ambient=ambient, lights=lights, light_colours=colours, pin_colour=PIN_COLOUR,
                 background=BACKGROUND)

    def draw(self, scene, camera):
        self.camera.apply(camera)
        scene.set_camera(camera)
        ambient, lights, colours = self.lights()
        scene.ambient_light(ambient)
        for light, colour in zip(lights, colours):
            scene.point_light(pos=light, color=colour)
        if self.count:
            scene.mesh(self.pos, normals=self.normal, per_vertex_color=self.colour, two_sided=True)
        if self.n_pinned:
            scene.particles(self.pinned, radius=self.radius, color=PIN_COLOUR, index_count=self.n_pinned)


class _PosedCamera:
    """Records what ``OrbitCamera.apply`` sets on a ``ti.ui.Camera``."""

    def __init__(self):
        self.values = {}

    def __getattr__(self, name):
        return lambda *values: self.values.__setitem__(name, [float(v) for v in values])


def bare_loop(picture: StaticPicture, size, frames: int) -> dict:
    """Seconds for a GGUI window to draw and read back ``frames`` frames (window creation included)."""
    start = time.perf_counter()
    window = _window("bare", size, show=False)
    canvas, scene, camera = window.get_canvas(), window.get_scene(), ti.ui.Camera()
    marks = []
    for _ in range(frames):  # as many as the export draws
        picture.draw(scene, camera)
        canvas.set_background_color(BACKGROUND)
        canvas.scene(scene)
        window.get_image_buffer_as_numpy()
        marks.append(time.perf_counter())
    window.destroy()
    frame = float(np.median(np.diff(marks[1:])))
    return {"total": time.perf_counter() - start, "frame": frame, "first step": 0.0}


class TimedRunner(Runner):
    """Marks each frame and books the simulation's share of it to the video's clock."""

    def advance(self):
        self.marks.append(time.perf_counter())
        clock = getattr(self.backend, "clock", None)  # (an older exporter has none)
        if clock is not None:
            clock.start()
        super().advance()
        if clock is not None:
            clock.lap("simulation")
        if len(self.marks) == 1:  # the first frames open the window and compile: not in the split
            self.first_step = time.perf_counter() - self.marks[0]
            if clock is not None:
                clock.clear()


def export(scene, size, frames: int, fps: float, paused: bool, out: Path, arch: str = "cpu") -> dict:
    """The exporter's seconds (open to renamed file; the first step, which compiles the simulation; a frame's
    median after that), the stage medians [s] and ffmpeg's CPU seconds a frame."""
    sim = sandbox.Simulation(scene, arch=arch)
    video = ViewerVideo(out, size=size, fps=fps, total_frames=frames, quiet=True)
    runner = TimedRunner(sim, video, fps=fps, frames=frames)
    runner.paused, runner.marks, runner.first_step = paused, [], 0.0
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    runner.run()
    seconds = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    ffmpeg = (after.ru_utime + after.ru_stime - children.ru_utime - children.ru_stime) / frames
    stages = video.clock.means() if hasattr(video, "clock") else {}
    frames = np.diff(runner.marks[1:])
    return {"total": seconds, "frame": float(np.median(frames)), "mean frame": float(np.mean(frames)),
            "first step": runner.first_step, "stages": stages, "ffmpeg": ffmpeg}


def command(scene, size, frames: int, fps: float, out: Path, arch: str = "cpu") -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "sandbox", "render", str(scene), "-o", str(out), "--quiet",
                    "--arch", arch,
                    "--duration", repr(frames / fps), "--fps", repr(fps), "--size", f"{size[0]}x{size[1]}"],
                   check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def bare_process(picture_file: Path, size, frames: int) -> float:
    """Seconds of a ``bare_render.py`` process: start-up, the picture's fields, the window and the loop."""
    start = time.perf_counter()
    subprocess.run([sys.executable, str(Path(__file__).with_name("bare_render.py")), str(picture_file),
                    str(frames), f"{size[0]}x{size[1]}"], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", nargs="?", type=Path, default=default_scene())
    parser.add_argument("--size", default="1280x720")
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--arch", default="cpu", help="Taichi backend of the simulation (cpu)")
    parser.add_argument("--no-command", action="store_true", help="skip the cloth-sandbox render subprocess")
    parser.add_argument("--processes", type=int, default=1,
                        help="alternations of the render command and the bare loop as a process (1)")
    args = parser.parse_args(argv)
    args.scene = args.scene.resolve()
    folder = tempfile.mkdtemp(prefix="render_rate.")
    atexit.register(shutil.rmtree, folder, True)
    os.chdir(folder)  # GGUI leaves imgui.ini in the current folder
    size = tuple(int(v) for v in args.size.split("x"))
    sandbox.init(args.arch, "f32")
    first = sandbox.Simulation(args.scene, arch=args.arch)
    picture, gridless = StaticPicture(first, size[1]), StaticPicture(first, size[1], grid=False)
    bare_loop(picture, size, 3)  # compile GGUI's copy kernels
    rows = {"bare": [], "export": [], "paused": []}
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "out.mp4"
        export(args.scene, size, 4, args.fps, False, out, args.arch)  # compile everything once
        for k in range(args.rounds):
            rows["bare"].append(bare_loop(picture, size, args.frames))
            rows["export"].append(export(args.scene, size, args.frames, args.fps, False, out, args.arch))
            rows["paused"].append(export(args.scene, size, args.frames, args.fps, True, out, args.arch))
            totals = ", ".join(f"{key} {row[-1]['total']:.2f} s" for key, row in rows.items())
            print(f"round {k + 1}: {totals}", flush=True)
        picture_file, gridless_file = Path(folder) / "picture.npz", Path(folder) / "gridless.npz"
        picture.save(picture_file)
        gridless.save(gridless_file)
        whole, bare_whole, gridless_whole = [], [], []
        for _ in range(0 if args.no_command else args.processes):
            bare_whole.append(bare_process(picture_file, size, args.frames))
            whole.append(command(args.scene, size, args.frames, args.fps, out, args.arch))
            gridless_whole.append(bare_process(gridless_file, size, args.frames))
    n = args.frames

    def median(key, what):
        return statistics.median(r[what] for r in rows[key])

    def ratio(key, what):
        return statistics.median(a[what] / b[what] for a, b in zip(rows[key], rows["bare"]))

    print(f"\n{args.scene.name}, {size[0]}x{size[1]}, {n} frames, {args.rounds} rounds, arch={args.arch}, "
          f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f} (medians)")
    print(f"{'run':<36}{'total s':>8}{'x bare':>8}{'1st step s':>11}{'ms/frame':>10}{'x bare':>8}")
    for label, key in (("bare GGUI loop (render + readback)", "bare"), ("export, simulated", "export"),
                       ("export, simulation paused", "paused")):
        print(f"{label:<36}{median(key, 'total'):8.2f}{ratio(key, 'total'):8.2f}"
              f"{median(key, 'first step'):11.2f}"
              f"{1e3 * median(key, 'frame'):10.1f}{ratio(key, 'frame'):8.2f}")
    if whole:
        print(f"\nwhole processes, start-up included ({len(whole)} alternations; x: median of their ratios):")
        print(f"{'bare loop (bare_render.py)':<36}{statistics.median(bare_whole):8.2f}{1.0:8.2f}")
        print(f"{'cloth-sandbox render':<36}{statistics.median(whole):8.2f}"
              f"{statistics.median(a / b for a, b in zip(whole, bare_whole)):8.2f}")
        print(f"{'bare loop without the grid':<36}{statistics.median(gridless_whole):8.2f}"
              f"{statistics.median(a / b for a, b in zip(gridless_whole, bare_whole)):8.2f}"
              f"   (the render: {statistics.median(a / b for a, b in zip(whole, gridless_whole)):.2f} x this)")
    stages = [r["stages"] for r in rows["export"]]
    print("\nexport stages after the first step, ms a frame (means, medians over rounds;"
          " ffmpeg encodes beside them, in its own process):")
    for stage in stages[0]:
        print(f"  {stage:<20}{1e3 * statistics.median(s[stage] for s in stages):8.2f}")
    print(f"  {'sum':<20}{1e3 * statistics.median(sum(s.values()) for s in stages):8.2f}"
          f"   (a frame's mean wall time: {1e3 * median('export', 'mean frame'):.2f})")
    print(f"  {'ffmpeg CPU':<20}{1e3 * median('export', 'ffmpeg'):8.2f}")


if __name__ == "__main__":
    main()
