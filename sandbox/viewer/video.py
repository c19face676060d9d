"""Headless rendering to an H.264 MP4 (or PNG frames) and the null backend.

Each frame: the simulation's state goes into the draw fields (one kernel), GGUI
renders off-screen and reads the picture back as floats, numpy turns that into
8-bit RGB in a buffer of the writer's pool (:func:`frame_into`), the caption is
drawn into it, and the writer thread hands it to ffmpeg or a PNG file
(:mod:`sandbox.viewer.encode`: output checks, the writer thread, the encoder and
the progress bar). ``cloth-sandbox render`` splits this between two processes
(:mod:`sandbox.viewer.beside`): one draws (:meth:`ViewerVideo.open_window`,
:meth:`ViewerVideo.draw`, :func:`bytes_into`), the other simulates, turns each
picture upright (:func:`upright_into`), writes the caption and encodes
(:meth:`ViewerVideo.open_output`, :meth:`ViewerVideo.caption_into`,
:meth:`ViewerVideo.submit`). The output is checked when the backend is made, before
anything is simulated. The video is encoded into a hidden partial file beside
the output and renamed onto it when the last frame is in: an interrupt or a
crash never leaves a broken file at the output path. PNG frames likewise go to
a hidden name first. An error in the writer is raised in the render loop as
:class:`OutputError`.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from .camera import OrbitCamera
from .caption import Caption
from .encode import (FRAME_NAME, Encoder, FrameWriter, OutputError, Progress, check_frames_dir, check_output,
                     disk_problem, partial_path, remove_stale_partials)
from .render import BACKGROUND, DrawOptions, SceneRenderer, StageClock, image_into, scene_bounds  # noqa: F401

# (OutputError, Progress and the output checks are imported from here by the CLI, the lectures and the tests)
__all__ = ["ViewerVideo", "ViewerNull", "OutputError", "Progress", "image_from_buffer", "image_into", "frame_into",
           "bytes_into", "upright_into", "zero_vertex_buffers", "check_output", "check_frames_dir",
           "remove_stale_partials"]


def image_from_buffer(buffer: np.ndarray) -> np.ndarray:
    """GGUI's ``width x height x 4`` float image (row 0 at the bottom) as ``height x width x 3`` uint8."""
    rgb = np.transpose(buffer[:, :, :3], (1, 0, 2))[::-1]
    return np.ascontiguousarray((np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8))


def frame_into(buffer: np.ndarray, scratch: np.ndarray, out: np.ndarray) -> np.ndarray:
    """GGUI's float read-back as the ``height x width x 4`` uint8 frame ``out`` (RGB and a padding byte).

    GGUI's values are 8-bit steps k / 255 (it divides its 8-bit pixels by 255), for which
    floor(255.99 v) is k exactly. So: one multiply into 8 bits in GGUI's own order (column-major,
    bottom-up; into ``scratch``, ``width x height x 4``: :func:`bytes_into`), then the transpose and
    flip as whole 32-bit pixels (:func:`upright_into`). Both are vectorised numpy loops: 1.7 ms a
    1280x720 frame on the 2-core VM under load, against 12-20 ms for a Taichi kernel converting and
    transposing channel by channel.
    """
    return upright_into(bytes_into(buffer, scratch), out)


def bytes_into(buffer: np.ndarray, out: np.ndarray) -> np.ndarray:
    """GGUI's float read-back (``width x height x 4``) as 8-bit pixels in ``out``, still in GGUI's order."""
    np.multiply(buffer, 255.99, out=out, casting="unsafe")
    return out


def upright_into(pixels: np.ndarray, out: np.ndarray) -> np.ndarray:
    """8-bit pixels in GGUI's order (:func:`bytes_into`) as the ``height x width x 4`` frame ``out``."""
    np.copyto(out.view(np.uint32)[..., 0], pixels.view(np.uint32)[..., 0].T[::-1])
    return out


_IMGUI_INI = Path("imgui.ini")


def _remove_imgui_ini(existed_before: bool) -> None:
    # Dear ImGui (inside GGUI) saves panel positions to ./imgui.ini, and Taichi offers no
    # way to turn that off: don't leave one behind in the user's folder
    if not existed_before and _IMGUI_INI.is_file():
        _IMGUI_INI.unlink(missing_ok=True)


def zero_vertex_buffers() -> bool:
    """Make GGUI's scene calls fill vertex buffers that start as zeros (Taichi 1.7); whether it did.

    ``Scene.mesh``, ``particles`` and ``lines`` copy their fields into a new numpy vertex buffer
    of 12 floats a vertex (``taichi.ui.staging_buffer.get_vbo_field_v2``), made with
    ``np.ndarray``: uninitialised memory. The copy writes the position, normal and colour and
    leaves the texture coordinates (and a particle's unused normal) as whatever the heap held.
    Where the texture coordinates were NaN (memory an earlier simulation in the process had used:
    ``cloth_heap``'s, then an in-process render of ``cloth_on_ground``, in about two runs of
    three), lavapipe drew the background alone from the second frame on; zeroing just those two
    columns was enough, and why NaN there blanks that scene and not the cape was not found. A
    zeroed buffer costs 7 us more than Taichi's for the cape's 8,300 vertices (2-core VM).
    """
    import taichi.ui  # noqa: F401  (imports taichi.ui.scene, which the name ti.ui.scene hides)

    scene = sys.modules.get("taichi.ui.scene")
    made = getattr(scene, "get_vbo_field_v2", None)
    if made is None or getattr(made, "_zeroed", False):
        return made is not None

    def get_vbo_field_v2(vertices):
        return np.zeros((vertices.shape[0], _VBO_STRIDE), dtype=np.float32)

    get_vbo_field_v2._zeroed = True
    scene.get_vbo_field_v2 = get_vbo_field_v2
    return True


#: floats a vertex in GGUI's vertex buffer: position, normal, texture coordinates, colour (RGBA)
_VBO_STRIDE = 3 + 3 + 2 + 4


def _window(title: str, size: tuple[int, int], show: bool, fps: float | None = None):
    """A GGUI window; a missing Vulkan driver becomes a :class:`~sandbox.BackendError` that says so."""
    import atexit

    import taichi as ti

    from ..runtime import BackendError

    atexit.register(_remove_imgui_ini, _IMGUI_INI.exists())
    zero_vertex_buffers()

    try:
        kwargs = {"fps_limit": round(fps)} if fps else {}
        return ti.ui.Window(title, size, vsync=False, show_window=show, pos=(0, 0), **kwargs)
    except RuntimeError as exc:
        if "vulkan" in str(exc).lower():
            raise BackendError(
                "no Vulkan driver was found, and the Taichi GGUI renderer needs one (also without a GPU). "
                "Install Mesa's drivers (Debian/Ubuntu: apt-get install mesa-vulkan-drivers libvulkan1)"
            ) from None
        raise


class ViewerVideo:
    """Renders every frame off-screen into an MP4 file, or PNG files with ``frames_dir``.

    The output is checked here, before anything is simulated (see the module
    docstring); :class:`OutputError` says what is wrong with it.

    Args:
        output: the ``.mp4`` path (ignored with ``frames_dir``).
        size: ``(width, height)`` in pixels; odd sizes are rounded down to even
            (H.264 ``yuv420p`` needs even sizes).
        fps: frames per second of the video.
        total_frames: for the progress bar.
        caption: draw the scene name, integrator, dt and time in a corner.
        quiet: no progress bar and no "compiling kernels…" line.
        frames_dir: write ``frame_00000.png``... there instead of a video.
        options: what to draw.
        follow_symlinks: write to the target of an output (or frames folder)
            that is a symbolic link, instead of refusing it.
        overwrite: replace the frames in a ``frames_dir`` that is not empty.
    """

    def __init__(self, output: str | Path, size=(1280, 720), fps: float = 30.0, total_frames: int = 0,
                 caption: bool = True, quiet: bool = False, frames_dir: str | Path | None = None,
                 options: DrawOptions | None = None, follow_symlinks: bool = False, overwrite: bool = False):
        w, h = int(size[0]), int(size[1])
        if w < 2 or h < 2:
            raise OutputError(f"the video size must be at least 2x2 pixels, got {w}x{h}")
        self.size = (w - w % 2, h - h % 2)
        self.output = Path(output)
        self.fps = fps
        self.caption = caption
        self.quiet = quiet
        self.follow_symlinks, self.overwrite = follow_symlinks, overwrite
        self.frames_dir = Path(frames_dir) if frames_dir is not None else None
        if self.frames_dir is not None:
            self.frames_dir = check_frames_dir(self.frames_dir, overwrite, follow_symlinks)
        else:
            self.target = check_output(self.output, follow_symlinks)
        self.options = options or DrawOptions()
        self.progress = Progress(total_frames, enabled=False if quiet else None)
        self.frames_rendered = 0
        #: time of each stage of a frame (update, draw, readback, convert, queue) [s]
        self.clock = StageClock()
        self._written = 0
        self._writer: FrameWriter | None = None
        self._encoder: Encoder | None = None
        self._temp: Path | None = None

    @property
    def frames_written(self) -> int:
        """Frames handed to ffmpeg, or PNG files in place."""
        return self._writer.written if self._writer is not None else self._written

    def kept(self) -> str:
        """What an unfinished render leaves behind, in words (for its error message)."""
        if self.frames_dir is None:
            return "no video was written"
        n = self.frames_written
        if not n:
            return "no frames were written"
        frames = f"{n} PNG frames written so far are" if n != 1 else "1 PNG frame written so far is"
        return f"the {frames} kept in {self.frames_dir}"

    # -- backend protocol ---------------------------------------------------------

    def open(self, runner) -> None:
        if not self.quiet:
            print("compiling kernels…", file=sys.stderr, flush=True)
        self._open_output()
        self.open_window(runner)
        self.progress.restart()  # the speed and time left are of the frames to come

    def open_window(self, runner) -> None:
        """The off-screen window and what draws ``runner.simulation`` into it (no output: see :meth:`draw`)."""
        import taichi as ti

        sim = runner.simulation
        self.window = _window("cloth-sandbox", self.size, show=False)
        self.canvas = self.window.get_canvas()
        self.scene = self.window.get_scene()
        self.ti_camera = ti.ui.Camera()
        self.camera = OrbitCamera.framing(*scene_bounds(sim), sim.scene.camera)
        self.renderer = SceneRenderer(sim)
        self._scratch = np.empty((self.size[0], self.size[1], 4), np.uint8)  # GGUI's order, see frame_into
        # no frame to throw away first: the video draws no imgui panel (which GGUI lays out a frame
        # late), and the cape's and the tear's videos come out the same, bit for bit, without one

    def is_open(self) -> bool:
        return True

    def show(self, runner) -> None:
        self.clock.start()
        image = self._writer.buffer()  # waits while BUFFERS frames are in flight; raises the writer's error
        self.clock.lap("queue")
        self.render(runner, out=image)
        self._writer.submit(image)
        self.frames_rendered += 1
        self.progress.update(self.frames_rendered)

    def diverged(self, runner, error) -> bool:
        return False

    def close(self, runner, completed: bool) -> None:
        self.progress.finish()
        writer, encoder = self._writer, self._encoder
        failure = None
        if writer is not None:
            if completed:
                try:
                    writer.finish()
                except OutputError as exc:
                    failure = exc
            else:
                if encoder is not None:
                    encoder.kill()  # a write blocked on a full pipe fails at once
                writer.abort()
            self._written = writer.written
            self._writer = None
        if encoder is not None:
            if completed and failure is None:
                status = encoder.finish()
                if status != 0:
                    failure = self._encoder_failure(None, encoder)
            encoder.kill()
            self._encoder = None
        if self._temp is not None:
            if completed and failure is None:
                failure = self._replace_output()
            self._temp.unlink(missing_ok=True)
            self._temp = None
        if hasattr(self, "window"):
            self.window.destroy()
            del self.window
        if failure is not None and completed:
            raise failure

    # -- frames drawn by the caller (sandbox.lectures.compare: a grid of simulations) ------

    def open_output(self, buffers=None) -> None:
        """Start the encoder (or the frames folder) without a window; frames then come from :meth:`write`
        (or :meth:`submit`), through ``buffers`` (``height x width x 4`` uint8 frames) if given."""
        self._open_output(buffers)
        self.progress.restart()

    def write(self, image: np.ndarray) -> None:
        """Queue one ``height x width x 3`` uint8 frame of :attr:`size`; end with ``close(None, completed)``."""
        buffer = self._writer.buffer()  # raises the writer's error, if any
        np.copyto(buffer[..., :3], image)
        self.submit(buffer)

    def buffer(self, block: bool = True) -> np.ndarray | None:
        """A free ``height x width x 4`` frame of the writer (None at once without ``block`` if all are in
        flight); raises the writer's error."""
        return self._writer.buffer(block)

    def submit(self, frame: np.ndarray) -> None:
        """Queue a frame from :meth:`buffer`, filled (RGB and a padding byte)."""
        self._writer.submit(frame)
        self.frames_rendered += 1
        self.progress.update(self.frames_rendered)

    def caption_into(self, frame: np.ndarray, lines: list[str]) -> None:
        """Draw ``lines`` (:meth:`caption_lines`) into ``frame`` (none if the video has no caption)."""
        if lines:
            if not hasattr(self, "_caption"):
                self._caption = Caption(self.size)
            self._caption.draw(frame[..., :3], lines)

    def caption_lines(self, simulation) -> list[str]:
        """The caption of ``simulation``'s current state (none without :attr:`caption`)."""
        if not self.caption:
            return []
        name = simulation.scene.name or "scene"
        return [f"{name}   {simulation.integrator_name}   dt = {simulation.dt:g} s", f"t = {simulation.time:6.2f} s"]

    # -- drawing --------------------------------------------------------------------

    def render(self, runner, out: np.ndarray | None = None) -> np.ndarray:
        """The current frame as ``height x width x 3`` uint8 (a view of a ``height x width x 4`` frame,
        ``out`` if given, whose last byte is padding)."""
        buffer = self.draw(runner)
        if out is None:
            out = np.empty((self.size[1], self.size[0], 4), np.uint8)
        frame_into(buffer, self._scratch, out)
        self.clock.lap("convert")
        # drawn into the frame: GGUI's 13 px font is too small for a projector
        self.caption_into(out, self.caption_lines(runner.simulation))
        if self.caption:
            self.clock.lap("caption")
        return out[..., :3]

    def follow(self, runner) -> None:
        """Take in the current state without drawing it: the draw fields, the trail and a following
        camera, each of which goes on from the state before (a render process that draws every other
        frame sees every one: sandbox/viewer/beside.py)."""
        self.renderer.update()
        followed = self.renderer.followed()
        if followed is not None:
            self.camera.track(*followed)

    def draw(self, runner) -> np.ndarray:
        """Draw the current state (after :meth:`follow`), without the caption; GGUI's float read-back
        (``width x height x 4``, a new array: see :func:`frame_into`)."""
        clock = self.clock
        self.follow(runner)
        self.camera.apply(self.ti_camera, self.size[0] / self.size[1])
        self.scene.set_camera(self.ti_camera)
        clock.lap("update")
        self.renderer.draw(self.scene, self.options, self.camera, height_px=self.size[1])
        self.canvas.set_background_color(BACKGROUND)
        self.canvas.scene(self.scene)
        clock.lap("draw")
        buffer = self.window.get_image_buffer_as_numpy()  # GGUI renders here, then reads back
        clock.lap("render + readback")
        return buffer

    # -- output ---------------------------------------------------------------------

    def _open_output(self, buffers=None):
        shape = (self.size[1], self.size[0], 4)  # RGB and a padding byte: see frame_into
        if self.frames_dir is not None:
            folder = check_frames_dir(self.frames_dir, self.overwrite, self.follow_symlinks)
            try:
                folder.mkdir(parents=True, exist_ok=True)
                remove_stale_partials(folder)
                if self.overwrite:
                    for name in os.listdir(folder):
                        if FRAME_NAME.match(name):
                            (folder / name).unlink()
            except OSError as exc:
                raise OutputError(f"cannot use the frames folder {folder}: {exc.strerror}") from None
            self._writer = FrameWriter(shape, self._write_png, self._png_failure, buffers)
            return
        self.target = target = check_output(self.output, self.follow_symlinks)
        remove_stale_partials(target.parent)
        self._temp = partial_path(target, "mp4")
        try:
            encoder = self._encoder = Encoder(self._temp, self.size, self.fps, pix_fmt="rgb0")
        except OSError as exc:
            raise OutputError(f"cannot start the video encoder: {exc.strerror or exc}") from None
        self._writer = FrameWriter(shape, encoder.write, lambda exc, k: self._encoder_failure(exc, encoder), buffers)

    def _replace_output(self) -> OutputError | None:
        try:  # what the output is may have changed during the render
            target = check_output(self.output, self.follow_symlinks)
            os.replace(self._temp, target)
        except OutputError as exc:
            return exc
        except OSError as exc:
            return OutputError(f"cannot write {self.output}: {exc.strerror}")
        return None

    def _encoder_failure(self, exc: BaseException | None, encoder: Encoder) -> OutputError:
        """What went wrong, from the write error ``exc`` (None: ffmpeg failed at the end) and ffmpeg's log."""
        status = encoder.finish(timeout=30.0)
        log = encoder.log_text()
        problem = disk_problem(exc, log)
        if problem is None:
            try:
                if os.statvfs(self.target.parent).f_bavail == 0:
                    problem = "the disk is full (no space left on device)"
            except OSError:
                pass
        if problem is not None:
            return OutputError(f"cannot write {self.output}: {problem}; no video was written")
        lines = [line.strip() for line in log.splitlines() if line.strip()]
        detail = lines[-1] if lines else f"ffmpeg stopped with exit status {status}"
        return OutputError(f"the video encoder failed: {detail}")

    def _write_png(self, image: np.ndarray, index: int) -> None:
        import imageio.v3 as iio

        final = self.frames_dir / f"frame_{index:05d}.png"
        temp = self.frames_dir / f".{final.name}.{os.getpid()}.partial.png"
        data = memoryview(iio.imwrite("<bytes>", np.ascontiguousarray(image[..., :3]), extension=".png"))
        # plain writes: a file object would retry its flush when collected, and warn about a full disk again
        fd = os.open(temp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            while data:
                data = data[os.write(fd, data):]
            os.close(fd)
            fd = -1
            os.replace(temp, final)
        finally:
            if fd >= 0:
                os.close(fd)
            temp.unlink(missing_ok=True)

    def _png_failure(self, exc: BaseException, index: int) -> OutputError:
        name = self.frames_dir / f"frame_{index:05d}.png"
        problem = disk_problem(exc, "") or getattr(exc, "strerror", None) or str(exc)
        kept = (f"the {index} frame{'s' if index != 1 else ''} before it {'are' if index != 1 else 'is'} kept"
                if index else "no frames were written")
        return OutputError(f"cannot write {name}: {problem}; {kept}")


class ViewerNull:
    """Shows nothing; for runs that only need the simulation (benchmarks, tests)."""

    def open(self, runner) -> None:
        pass

    def is_open(self) -> bool:
        return True

    def show(self, runner) -> None:
        pass

    def diverged(self, runner, error) -> bool:
        return False

    def close(self, runner, completed: bool) -> None:
        pass
