"""Headless video export, end to end: real GGUI rendering (Vulkan, lavapipe on a CPU) and ffmpeg."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import imageio.v3 as iio
import imageio_ffmpeg
import numpy as np
import pytest

import sandbox.cli
from sandbox.cli import main

SCENE = """
name: render-test
dt: 0.001
camera: {position: [0.0, -0.2, 2.6], target: [0.0, -0.2, 0.0]}
bodies:
  - type: cloth
    size: [1.0, 1.0]
    resolution: [10, 10]
    mass: 0.5
    springs:
      structural: {ks: 150.0, kd: 0.1}
      shear: {ks: 40.0, kd: 0.05}
      bending: {ks: 8.0, kd: 0.01}
    pins: [top_left]
"""
WIDTH, HEIGHT, FPS = 320, 240, 24


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path_factory, monkeypatch):
    monkeypatch.chdir(tmp_path_factory.mktemp("cwd"))  # GGUI writes imgui.ini into the current folder


@pytest.fixture
def scene(tmp_path):
    path = tmp_path / "render-test.yaml"
    path.write_text(SCENE)
    return path


def _env(**extra):
    return {**os.environ, "XDG_RUNTIME_DIR": os.environ.get("XDG_RUNTIME_DIR", "/tmp"), **extra}


def _cli(*args, **env):
    return subprocess.run([sys.executable, "-m", "sandbox", *map(str, args)], env=_env(**env),
                          capture_output=True, text=True, timeout=300, cwd=os.getcwd())


def _video_info(path) -> tuple[dict, int]:
    """ffmpeg's metadata of a video and the number of frames it decodes to."""
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    return meta, sum(1 for _ in reader)


@pytest.fixture
def no_simulation(monkeypatch):
    """Fail the test if the CLI gets as far as building a simulation."""
    def refuse(args, scene):
        raise AssertionError("the simulation was built before the output was checked")
    monkeypatch.setattr(sandbox.cli, "_simulation", refuse)


def test_one_second_video_has_every_frame_and_shows_the_cloth_falling(scene, tmp_path):
    out = tmp_path / "out.mp4"
    rc = main(["render", str(scene), "-o", str(out), "--duration", "1", "--fps", str(FPS),
               "--size", f"{WIDTH}x{HEIGHT}", "--quiet"])
    assert rc == 0
    meta, count = _video_info(out)  # encoded by ffmpeg from the writer thread: H.264, every frame
    assert meta["codec"].startswith("h264") and meta["pix_fmt"].startswith("yuv420p")
    assert meta["size"] == (WIDTH, HEIGHT) and meta["fps"] == FPS and count == FPS
    frames = iio.imread(out, index=None)
    assert frames.shape == (FPS, HEIGHT, WIDTH, 3)
    caption_rows = HEIGHT - 70  # the caption sits in the bottom-left corner
    for frame in frames[[0, -1]]:
        scene_part = frame[:caption_rows].astype(float)
        assert scene_part.std() > 10  # not one flat colour
        assert (scene_part.max(axis=2) > 150).mean() > 0.02  # the cloth covers part of the frame
    # the caption is drawn: bright text on its dark box
    assert (frames[0][caption_rows:, :200].max(axis=2) > 200).mean() > 0.005
    # pinned at one corner, the cloth swings down: the picture changes
    moved = np.abs(frames[-1][:caption_rows].astype(float) - frames[0][:caption_rows].astype(float))
    assert (moved.max(axis=2) > 60).mean() > 0.05
    assert not [p for p in tmp_path.iterdir() if "partial" in p.name]


def test_png_frames_instead_of_a_video(scene, tmp_path):
    folder = tmp_path / "frames"
    rc = main(["render", str(scene), "--frames", str(folder), "--duration", "0.25", "--fps", "8",
               "--size", "64x48", "--quiet", "--no-caption"])
    assert rc == 0
    files = sorted(folder.glob("frame_*.png"))
    assert [f.name for f in files] == [f"frame_{k:05d}.png" for k in range(2)]
    assert iio.imread(files[0]).shape[:2] == (48, 64)


def _interrupt_long_render(scene, output_args, ready):
    """Start a 600 s render, press Ctrl-C once ``ready()`` holds; returns (exit code, stderr)."""
    proc = subprocess.Popen([sys.executable, "-m", "sandbox", "render", str(scene), *output_args,
                             "--duration", "600", "--size", "64x48", "--quiet"],
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not ready():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, err


CAPE = Path(__file__).resolve().parent.parent / "scenes" / "cape.yaml"


def test_the_render_process_draws_the_frames_of_the_render_loop(tmp_path):
    # `cloth-sandbox render` in a fresh process draws in a child (sandbox/viewer/beside.py) from the
    # states its parent sends; with Taichi already running here, the same command draws in line.
    # The cape (a moving obstacle, orbiting pins, wind, a caption whose time changes each frame)
    # must come out the same, pixel for pixel (x264 with one thread is deterministic)
    import sandbox
    from sandbox.viewer.beside import beside

    args = ["--duration", "0.4", "--fps", "10", "--size", "160x96", "--quiet"]
    beside_out, inline_out, two_out = tmp_path / "beside.mp4", tmp_path / "inline.mp4", tmp_path / "two.mp4"
    result = _cli("render", CAPE, "-o", beside_out, *args)
    assert result.returncode == 0, result.stderr
    # two children, each drawing every other frame while it follows every state (the camera rides along)
    result = _cli("render", CAPE, "-o", two_out, "--render-processes", "2", *args)
    assert result.returncode == 0, result.stderr
    assert not Path("imgui.ini").exists()  # the child's window leaves none in the current folder
    sandbox.init("cpu")
    assert beside("video", None) == "video"  # Taichi runs in this process: no child
    assert main(["render", str(CAPE), "-o", str(inline_out), *args]) == 0
    ours, theirs = iio.imread(beside_out), iio.imread(inline_out)
    assert ours.shape == theirs.shape == (4, 96, 160, 3)
    assert np.ptp(ours.astype(int), axis=0).max() > 30  # the cape moves: the frames differ
    assert np.array_equal(ours, theirs)
    assert np.array_equal(iio.imread(two_out), theirs)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["beside.mp4", "inline.mp4", "two.mp4"]


def test_the_render_command_and_its_drawing_process_keep_their_kernels_in_the_offline_cache(tmp_path):
    # both processes end without collecting their garbage (cli.entry freezes it; the child leaves by
    # os._exit), which is when Taichi's program would write its offline cache: runtime.finish ends
    # it first. The frame kernel is the command's, the renderer's frame kernel the child's alone
    cache = tmp_path / "ticache"
    result = _cli("render", Path(__file__).resolve().parent.parent / "scenes" / "single_spring.yaml",
                  "-o", tmp_path / "v.mp4", "--duration", "0.1", "--size", "64x48", "--quiet",
                  TI_OFFLINE_CACHE_FILE_PATH=str(cache))
    assert result.returncode == 0, result.stderr
    kernels = [p.read_bytes() for p in cache.rglob("*.tic")]
    for name in (b"_frame_still_c", b"_update_c"):
        assert any(name in kernel for kernel in kernels), name


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="Linux scheduling policies")
def test_the_render_parent_waits_its_turn_as_a_batch_thread_and_is_put_back():
    # RenderProcess makes its thread SCHED_BATCH after the fork (so that, woken by a child's message,
    # it does not preempt that child) and close() puts the policy back; an idle thread is left as it is
    import threading

    from sandbox.viewer.beside import _as_batch, _restore_scheduling

    seen = []

    def thread(start_idle):
        if start_idle:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
        before = _as_batch()
        seen.append((before, os.sched_getscheduler(0)))
        _restore_scheduling(before)
        seen.append(os.sched_getscheduler(0))

    for start_idle in (False, True):
        worker = threading.Thread(target=thread, args=(start_idle,))
        worker.start()
        worker.join()
    assert seen[0][0][0] == os.SCHED_OTHER and seen[0][1] == os.SCHED_BATCH and seen[1] == os.SCHED_OTHER
    assert seen[2] == (None, os.SCHED_IDLE) and seen[3] == os.SCHED_IDLE
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # (this thread untouched)


def test_a_render_whose_process_is_killed_leaves_no_file(scene, tmp_path):
    # SIGKILL gives the command no chance to clean up; the child drawing its frames sees the pipe
    # close and removes the partial file, and ffmpeg stops as its input ends
    out = tmp_path / "long.mp4"
    proc = subprocess.Popen([sys.executable, "-m", "sandbox", "render", str(scene), "-o", str(out),
                             "--duration", "600", "--size", "64x48", "--quiet"],
                            env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not any("partial" in p.name and p.stat().st_size > 0 for p in tmp_path.iterdir()):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
        with open(f"/proc/{proc.pid}/task/{proc.pid}/children") as listing:
            children = [int(pid) for pid in listing.read().split()]
        assert len(children) == 2  # the process that draws, and ffmpeg
        proc.kill()
        proc.wait(timeout=30)
        deadline = time.monotonic() + 30
        while any("partial" in p.name for p in tmp_path.iterdir()) or any(map(_alive, children)):
            assert time.monotonic() < deadline, sorted(p.name for p in tmp_path.iterdir())
            time.sleep(0.1)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert sorted(p.name for p in tmp_path.iterdir()) == [scene.name]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as stat:  # a zombie (exited, not yet reaped) is gone
        return stat.read().rsplit(")", 1)[1].split()[0] != "Z"


def test_interrupted_render_leaves_no_file(scene, tmp_path):
    out = tmp_path / "long.mp4"
    # interrupted once frames are being encoded into the temporary file beside the output
    code, err = _interrupt_long_render(
        scene, ["-o", str(out)], lambda: any("partial" in p.name and p.stat().st_size > 0 for p in tmp_path.iterdir()))
    assert code == 130
    assert "interrupted" in err
    assert "Traceback" not in err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [scene.name]


@pytest.mark.parametrize("log, message", [
    ("ffmpeg: broken on purpose", "the video encoder failed: ffmpeg: broken on purpose"),
    ("[out#0/mp4 @ 0x1] Error writing trailer: No space left on device", "the disk is full"),
])
def test_encoder_failure_exits_4(scene, tmp_path, log, message):
    # a fake ffmpeg that takes two frames, then fails as a real one does (a full disk, say)
    fake = tmp_path / "ffmpeg"
    fake.write_text(f"#!/bin/sh\nhead -c 20000 >/dev/null\necho '{log}' >&2\nexit 1\n")
    fake.chmod(0o755)
    out = tmp_path / "out.mp4"
    result = _cli("render", scene, "-o", out, "--duration", "0.5", "--size", "64x48", "--quiet",
                  IMAGEIO_FFMPEG_EXE=str(fake))
    assert result.returncode == 4, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr
    assert "Broken pipe" not in result.stderr and "-pix_fmt" not in result.stderr  # no ffmpeg command line
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([scene.name, "ffmpeg"])


def test_unwritable_output_exits_4(scene, tmp_path):
    rc = main(["render", str(scene), "-o", str(tmp_path / "missing" / "out.mp4"), "--quiet"])
    assert rc == 4


def test_diverging_render_exits_3_and_names_time_and_integrator(tmp_path):
    path = tmp_path / "unstable.yaml"
    path.write_text(SCENE.replace("dt: 0.001", "dt: 0.02").replace("ks: 150.0", "ks: 5000.0")
                    + "integrator: explicit_euler\n")
    out = tmp_path / "unstable.mp4"
    result = _cli("render", path, "-o", out, "--duration", "2", "--size", "64x48", "--quiet")
    assert result.returncode == 3, result.stderr
    assert "diverged at t =" in result.stderr and "explicit_euler" in result.stderr
    assert "smaller dt" in result.stderr and "Traceback" not in result.stderr
    assert not out.exists()


def test_collapsed_cloth_gets_finite_normals():
    # zero-area triangles (every particle at one point) must not put NaN into the mesh
    import sandbox
    from sandbox.viewer.render import SceneRenderer

    sim = sandbox.Simulation({"dt": 1e-3, "bodies": [{"type": "cloth", "resolution": [5, 4]}]})
    sim.system.x.fill(0.25)
    renderer = SceneRenderer(sim)
    renderer.update()
    normals = renderer.normal.to_numpy()
    assert np.isfinite(normals).all()
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, rtol=1e-6)
    assert np.isfinite(renderer.mesh_normal.to_numpy()).all()


class _NaNHeap:
    """numpy, except that a new uninitialised array holds NaN: the worst a heap can leave in one."""

    def __getattr__(self, name):
        return getattr(np, name)

    @staticmethod
    def ndarray(shape, dtype=float):
        return np.full(shape, np.nan, dtype)


def test_the_scene_is_drawn_whatever_the_heap_leaves_in_ggui_vertex_buffers(monkeypatch, tmp_path):
    # Taichi 1.7 makes each GGUI vertex buffer with np.ndarray and writes no texture coordinates into it.
    # Where the heap had left NaN there (in CI: test_framing's in-process render of cloth_on_ground after
    # cloth_heap's simulation), lavapipe drew the background alone from the second frame on. Here every
    # uninitialised array of Taichi's staging module is NaN; the render's frames must show the scene.
    import taichi.ui  # noqa: F401  (the staging module, under a name the package's attributes hide)

    monkeypatch.setattr(sys.modules["taichi.ui.staging_buffer"], "np", _NaNHeap())
    scene = CAPE.with_name("cloth_on_ground.yaml")
    main(["render", str(scene), "--frames", str(tmp_path), "--size", "128x72", "--fps", "2", "--duration", "1",
          "--quiet", "--no-caption"])
    frames = [iio.imread(path) for path in sorted(tmp_path.glob("frame_*.png"))]
    assert len(frames) == 2
    for k, image in enumerate(frames):
        colours = len(np.unique(image.reshape(-1, 3), axis=0))
        assert colours > 100, f"frame {k}: {colours} colours (the background alone is one)"


# -- what the exporter writes ------------------------------------------------------------


def _frame_buffer(size=(64, 48)):
    """A real GGUI read-back (``width x height x 4`` float) of the cape's first frame."""
    import taichi as ti

    import sandbox
    from sandbox.viewer.camera import OrbitCamera
    from sandbox.viewer.render import BACKGROUND, DrawOptions, SceneRenderer, scene_bounds
    from sandbox.viewer.video import _window

    sim = sandbox.Simulation(sandbox.cli.default_scene())
    window = _window("test", size, show=False)
    try:
        canvas, scene, camera = window.get_canvas(), window.get_scene(), ti.ui.Camera()
        view = OrbitCamera.framing(*scene_bounds(sim), sim.scene.camera)
        view.apply(camera)
        renderer = SceneRenderer(sim)
        renderer.update()
        for _ in range(2):
            scene.set_camera(camera)
            renderer.draw(scene, DrawOptions(), view)
            canvas.set_background_color(BACKGROUND)
            canvas.scene(scene)
            buffer = window.get_image_buffer_as_numpy()
    finally:
        window.destroy()
    return buffer


def test_kernel_conversion_equals_image_from_buffer():
    from sandbox.viewer.video import image_from_buffer, image_into

    buffer = _frame_buffer()
    expected = image_from_buffer(buffer)
    assert expected.shape == (48, 64, 3) and expected.std() > 10  # a picture, not a flat colour
    assert np.array_equal(image_into(buffer, np.empty_like(expected)), expected)
    # out of range, exact steps of 1/255 and a size that is no multiple of the 16-pixel tiles
    rng = np.random.default_rng(1)
    odd = np.concatenate([rng.uniform(-0.2, 1.2, (70, 25, 4)), rng.integers(0, 256, (70, 25, 4)) / 255.0],
                         axis=1).astype(np.float32)
    expected = image_from_buffer(odd)
    assert np.array_equal(image_into(odd, np.empty_like(expected)), expected)


def test_export_conversion_equals_image_from_buffer_on_ggui_values():
    # the export's numpy path relies on GGUI's values being 8-bit steps k / 255 (it divides its 8-bit
    # pixels): a real read-back, then every step 0..255 in each channel at an odd size
    from sandbox.viewer.video import frame_into, image_from_buffer

    buffer = _frame_buffer()
    w, h = buffer.shape[:2]
    frame = np.full((h, w, 4), 7, np.uint8)
    image = frame_into(buffer, np.empty((w, h, 4), np.uint8), frame)[..., :3]
    assert np.array_equal(image, image_from_buffer(buffer)) and image.std() > 10
    rng = np.random.default_rng(2)
    pixels = rng.integers(0, 256, (37, 23, 4))
    pixels.reshape(-1, 4)[:256] = np.arange(256)[:, None]  # every step, in every channel
    values = (pixels / 255.0).astype(np.float32)  # what GGUI does: float(pixel) / 255
    out = frame_into(values, np.empty((37, 23, 4), np.uint8), np.empty((23, 37, 4), np.uint8))
    assert np.array_equal(out[..., :3], image_from_buffer(values))
    assert np.array_equal(out[..., 3], pixels[:, :, 3].T[::-1])  # the fourth byte is GGUI's alpha


def test_caption_is_pillows_drawing_of_the_text_on_the_darkened_box():
    from PIL import Image, ImageDraw

    from sandbox.viewer.caption import BOX, TEXT, Caption

    rng = np.random.default_rng(3)
    lines = ["cape   symplectic_euler   dt = 0.00166667 s", "t =   1.23 s"]
    for size in ((1280, 720), (160, 120), (64, 48)):
        frame = rng.integers(0, 256, (size[1], size[0], 4)).astype(np.uint8)
        caption, before = Caption(size), frame.copy()
        caption.draw(frame[..., :3], lines)  # a view, as the export draws it
        # the reference: the box through a Pillow image, Pillow's own text (the unaccelerated way)
        expected = before[..., :3].copy()
        line, pad = round(1.25 * caption.font.size), caption.pad
        w = min(size[0], 2 * pad + max(round(caption.font.getlength(text)) for text in lines))
        h = min(size[1], 2 * pad + line * len(lines))
        x0, y0 = min(pad, size[0] - w), size[1] - h - min(pad, size[1] - h)
        region = expected[y0:y0 + h, x0:x0 + w]
        box = Image.fromarray((0.25 * region + 0.75 * np.array(BOX)).astype(np.uint8))
        for k, text in enumerate(lines):
            ImageDraw.Draw(box).text((pad, pad + k * line), text, font=caption.font, fill=TEXT)
        region[...] = np.asarray(box)
        assert np.array_equal(frame[..., :3], expected), size
        assert np.array_equal(frame[..., 3], before[..., 3])  # nothing outside the view is touched
        assert (frame[..., :3] != before[..., :3]).any(axis=2).mean() > 0.05  # a box was drawn


def test_mesh_update_is_one_kernel_that_matches_the_state():
    # positions, grid normals, triangle corners, posed obstacles and pins, against numpy
    import sandbox
    from sandbox.viewer.render import SceneRenderer, scene_bounds
    from sandbox.viewer.shapes import obstacle_mesh

    sim = sandbox.Simulation({
        "dt": 2e-3, "bodies": [{"type": "cloth", "resolution": [6, 5], "pins": ["top_left", "top_right"]}],
        "obstacles": [{"type": "sphere", "center": [0.0, -0.6, 0.3], "radius": 0.2,
                       "motion": {"type": "orbit", "center": [0.3, 0.0, 0.0], "period": 2.0}},
                      {"type": "plane", "point": [0.0, -1.5, 0.0], "normal": [0.0, 1.0, 0.0]}]})
    renderer = SceneRenderer(sim)
    sim.step(60)
    launches = []
    kernel = renderer._launch_update  # (the _update kernel, launched through sandbox.kernels.Launch)
    renderer._launch_update = lambda *args: launches.append(1) or kernel(*args)
    renderer.update()
    assert len(launches) == 1
    x = sim.positions()
    np.testing.assert_allclose(renderer.pos.to_numpy(), x, atol=1e-6)
    grid = x.reshape(5, 6, 3)  # rows top to bottom
    pad = np.pad(grid, ((1, 1), (1, 1), (0, 0)), mode="edge")
    normal = np.cross(pad[1:-1, 2:] - pad[1:-1, :-2], pad[:-2, 1:-1] - pad[2:, 1:-1]).reshape(-1, 3)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    np.testing.assert_allclose(renderer.normal.to_numpy(), normal, atol=1e-5)
    corners = renderer.mesh_pos.to_numpy()
    first = renderer.first_cloth_corner
    np.testing.assert_allclose(corners[first:], x[renderer.triangle_indices], atol=1e-6)
    lo, hi = scene_bounds(sim)
    extent = float(np.linalg.norm(hi - lo))
    corners = corners[renderer.n_grid_corners:]  # (the ground grid's quads come first: see the next test)
    for obstacle in sim.obstacles:
        points, _, triangles = obstacle_mesh(obstacle, extent)
        pose = obstacle.pose_at(sim.time)
        count = triangles.size
        posed = pose.center + points[triangles.reshape(-1)] @ pose.rotation.T
        np.testing.assert_allclose(corners[:count], posed, atol=1e-5)
        corners = corners[count:]
    assert sim.obstacles[0].moving and sim.time > 0.1
    assert renderer.n_pinned == 2
    np.testing.assert_allclose(renderer.pinned.to_numpy()[:2], x[[0, 5]], atol=1e-6)


def test_ground_grid_lines_are_quads_a_pixel_wide_on_screen_above_the_plane():
    # the grid is thin quads in the triangle soup (a GGUI lines draw costs lavapipe a compute pass),
    # each facing the eye: projected, its two corners at either end lie a pixel apart
    import sandbox
    from sandbox.viewer.camera import OrbitCamera
    from sandbox.viewer.render import GRID_PX, SceneRenderer, scene_bounds

    sim = sandbox.Simulation({"dt": 2e-3, "bodies": [{"type": "cloth", "resolution": [6, 5]}],
                              "obstacles": [{"type": "plane", "point": [0.0, -1.5, 0.0], "normal": [0.0, 1.0, 0.0]}]})
    renderer = SceneRenderer(sim)
    camera = OrbitCamera.framing(*scene_bounds(sim))
    w, h = 320, 180
    renderer.update()
    renderer.place_grid(camera, h)
    quads = renderer.mesh_pos.to_numpy()[:renderer.n_grid_corners].reshape(-1, 6, 3)
    ends = renderer.grid.to_numpy()[:renderer.n_grid].reshape(-1, 2, 3)
    assert len(quads) == len(ends) > 10
    assert (quads[..., 1] >= ends[0, 0, 1] - 1e-6).all()  # nothing below the lifted lines: the plane hides none
    forward = camera.basis()[0]
    eye = camera.target - camera.distance * forward
    widths = []
    for quad, (a, b) in zip(quads, ends):
        for p, q, end in ((quad[0], quad[1], a), (quad[2], quad[5], b)):  # the corners at a, at b (two triangles)
            if (end - eye) @ forward < 0.1 * camera.distance:
                continue  # (cut off near the eye)
            np.testing.assert_allclose(((p + q) / 2)[[0, 2]], end[[0, 2]], atol=1e-4)  # centred on the line
            (u0, v0), (u1, v1) = camera.project(p, w, h), camera.project(q, w, h)
            if 0 <= u0 <= w and 0 <= v0 <= h:  # (in view: off it, the quad's width only grows by the angle)
                widths.append(np.hypot(u1 - u0, v1 - v0))
    assert len(widths) > 10
    assert 0.9 * GRID_PX < np.median(widths) < 1.1 * GRID_PX and max(widths) < 1.5 * GRID_PX, widths
    moved = renderer.mesh_pos.to_numpy()
    camera.orbit(0.4, 0.1)
    renderer.place_grid(camera, h)  # a new view, new quads
    assert not np.allclose(renderer.mesh_pos.to_numpy()[:renderer.n_grid_corners], moved[:renderer.n_grid_corners])


# -- where the output may go (issue 12) ---------------------------------------------------


def _fifo(tmp_path):
    path = tmp_path / "fifo.mp4"
    os.mkfifo(path)
    return path


def _link(tmp_path):
    target = tmp_path / "target.mp4"
    target.write_bytes(b"keep me")
    path = tmp_path / "link.mp4"
    path.symlink_to(target)
    return path


@pytest.mark.parametrize("make, kind", [
    (lambda tmp: "/dev/null", "a character device"),
    (lambda tmp: tmp, "a folder"),
    (_fifo, "a FIFO"),
    (_link, "a symbolic link"),
], ids=["device", "folder", "fifo", "symlink"])
def test_output_that_is_not_a_regular_file_is_refused_before_simulating(scene, tmp_path, no_simulation,
                                                                         capsys, make, kind):
    path = make(tmp_path)
    before = os.lstat(path)
    rc = main(["render", str(scene), "-o", str(path), "--quiet", "--size", "64x48"])
    assert rc == 4
    assert kind in capsys.readouterr().err
    after = os.lstat(path)
    assert (after.st_mode, after.st_ino, after.st_rdev) == (before.st_mode, before.st_ino, before.st_rdev)
    if kind == "a symbolic link":
        assert (tmp_path / "target.mp4").read_bytes() == b"keep me"
    assert not [p for p in tmp_path.iterdir() if "partial" in p.name]


def test_follow_symlinks_writes_the_target_and_keeps_the_link(scene, tmp_path):
    link = _link(tmp_path)
    rc = main(["render", str(scene), "-o", str(link), "--follow-symlinks", "--duration", "0.25", "--fps", "8",
               "--size", "64x48", "--quiet", "--no-caption"])
    assert rc == 0
    assert link.is_symlink() and os.readlink(link) == str(tmp_path / "target.mp4")
    assert _video_info(tmp_path / "target.mp4")[1] == 2


def test_stale_partials_of_dead_processes_are_removed(scene, tmp_path):
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = tmp_path / f".out.mp4.{dead.pid}.partial.mp4"
    live = tmp_path / f".out.mp4.{os.getppid()}.partial.mp4"  # the parent of this process is alive
    other = tmp_path / ".notes.partial.txt"
    for path in (stale, live, other):
        path.write_bytes(b"x")
    rc = main(["render", str(scene), "-o", str(tmp_path / "out.mp4"), "--duration", "0.25", "--fps", "8",
               "--size", "64x48", "--quiet", "--no-caption"])
    assert rc == 0
    assert not stale.exists() and live.exists() and other.exists()
    assert _video_info(tmp_path / "out.mp4")[1] == 2


def test_partial_names_are_never_shared(tmp_path):
    from sandbox.viewer.encode import partial_path

    target = tmp_path / "out.mp4"
    first, second = (partial_path(target, "mp4") for _ in range(2))
    assert first != second and first.exists() and second.exists()
    assert first.name == f".out.mp4.{os.getpid()}.partial.mp4"


def test_two_renders_to_one_path_leave_one_whole_video(scene, tmp_path):
    out = tmp_path / "out.mp4"
    runs = [subprocess.Popen([sys.executable, "-m", "sandbox", "render", str(scene), "-o", str(out),
                              "--duration", duration, "--fps", "8", "--size", "64x48", "--no-caption"],
                             env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for duration in ("0.5", "1")]
    results = [run.communicate(timeout=300) for run in runs]
    assert [run.returncode for run in runs] == [0, 0], results
    for stdout, stderr in results:
        assert "compiling kernels…" in stderr and "compiling" not in stdout
    assert _video_info(out)[1] in (4, 8)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([scene.name, out.name])


def test_frames_into_a_folder_with_files_needs_overwrite(scene, tmp_path, monkeypatch, capsys):
    folder = tmp_path / "frames"
    folder.mkdir()
    for k in range(5):  # an earlier, longer run
        (folder / f"frame_{k:05d}.png").write_bytes(b"old")
    (folder / "notes.txt").write_text("mine")
    args = ["render", str(scene), "--frames", str(folder), "--duration", "0.25", "--fps", "8",
            "--size", "64x48", "--quiet", "--no-caption"]
    with monkeypatch.context() as m:
        m.setattr(sandbox.cli, "_simulation", lambda *a: pytest.fail("simulated before checking the folder"))
        assert main(args) == 4
    err = capsys.readouterr().err
    assert "is not empty" in err and "--overwrite" in err
    assert len(list(folder.iterdir())) == 6
    assert main(args + ["--overwrite"]) == 0
    assert sorted(p.name for p in folder.iterdir()) == ["frame_00000.png", "frame_00001.png", "notes.txt"]
    assert iio.imread(folder / "frame_00001.png").shape == (48, 64, 3)


def test_interrupted_frames_render_says_what_it_kept(scene, tmp_path):
    folder = tmp_path / "frames"
    code, err = _interrupt_long_render(scene, ["--frames", str(folder)],
                                       lambda: len(list(folder.glob("frame_*.png"))) >= 3)
    assert code == 130
    kept = sorted(folder.iterdir())
    assert [p.name for p in kept] == [f"frame_{k:05d}.png" for k in range(len(kept))]  # no partial PNG
    assert f"interrupted; the {len(kept)} PNG frames written so far are kept in {folder}" in err


def _tmpfs(path, size_kb):
    path.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(path)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (needs root)")


@pytest.mark.parametrize("mode", ["video", "frames"])
def test_full_disk_is_a_clear_output_error(scene, tmp_path, mode):
    disk = tmp_path / "disk"
    _tmpfs(disk, 8)
    try:
        out = ["-o", disk / "out.mp4"] if mode == "video" else ["--frames", disk / "frames"]
        result = _cli("render", scene, *out, "--duration", "2", "--fps", "12", "--size", "160x120", "--quiet")
        assert result.returncode == 4, result.stderr
        assert "the disk is full" in result.stderr
        assert "Broken pipe" not in result.stderr and "Exception ignored" not in result.stderr
        assert "Traceback" not in result.stderr
        files = [p for p in disk.rglob("*") if p.is_file()]
        # no partial file, no empty PNG
        assert all(p.stat().st_size > 0 and p.name.startswith("frame_") for p in files)
    finally:
        subprocess.run(["umount", str(disk)], check=True)


def test_panel_text_is_wrapped_never_cut_and_the_status_block_keeps_its_rows():
    from sandbox.viewer.window import (STATUS_ROWS, controls_lines, message_columns, panel_columns,
                                       status_lines, wrap)

    advice = ("the simulation diverged at t = 0.5333 s (energy grew 10000-fold) with integrator "
              "'explicit_euler' and dt = 0.004 s; try a smaller dt (e.g. 0.001) or a stable integrator "
              "such as 'symplectic_euler' or 'verlet'")
    for width in (640, 900, 1280, 1920):
        columns = panel_columns(width)
        assert columns * 7 <= 0.3 * width - 16           # the font's 7 px a character fit the panel
        lines = controls_lines(columns)
        assert max(map(len, lines)) <= columns
        assert " ".join(" ".join(lines).split()).count("pause / resume") == 1   # nothing dropped
        for paused, behind in [(False, ""), (True, ""), (False, "behind: 0.52x real time")]:
            rows = status_lines(columns, paused, behind)
            assert len(rows) == STATUS_ROWS                  # the rows below never move
            assert [text for text, _ in rows] == ["paused" if paused else "", behind]
        lines = wrap(advice, message_columns(width))     # the message box
        assert max(map(len, lines)) <= message_columns(width) and " ".join(lines).split() == advice.split()


def test_camera_keys_move_at_a_speed_per_second_whatever_the_frame_rate(monkeypatch):
    import math

    import sandbox.viewer.window as window_module
    from sandbox.viewer.camera import OrbitCamera
    from sandbox.viewer.window import ORBIT_SPEED, ZOOM_SPEED, ViewerWindow

    class Keys:  # a window with "w" and the right arrow held
        def is_pressed(self, key):
            return key in ("w", window_module.ti.ui.RIGHT)

    clock = [0.0]
    monkeypatch.setattr(window_module.time, "perf_counter", lambda: clock[0])
    for fps in (60.0, 5.0):  # a fast and a slow display, one second of frames
        viewer = ViewerWindow()
        viewer.window, viewer.camera = Keys(), OrbitCamera(np.zeros(3), 4.0)
        for _ in range(round(fps) + 1):
            viewer._handle_held_keys()
            clock[0] += 1.0 / fps
        assert viewer.camera.distance == pytest.approx(4.0 * math.exp(-ZOOM_SPEED), rel=1e-6)
        assert viewer.camera.yaw == pytest.approx(-ORBIT_SPEED, rel=1e-6)
