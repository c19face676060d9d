"""Headless rendering to an H.264 MP4 (or PNG frames) and the null backend.

The video is written to a temporary file beside the output and renamed when
the last frame is in, so an interrupt or a crash never leaves a broken file at
the output path. ffmpeg comes with imageio-ffmpeg; no system ffmpeg is needed.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

from .camera import OrbitCamera
from .render import BACKGROUND, DrawOptions, SceneRenderer, scene_bounds

__all__ = ["ViewerVideo", "ViewerNull", "OutputError", "Progress", "image_from_buffer"]


class OutputError(RuntimeError):
    """The output cannot be written or the encoder failed."""


def image_from_buffer(buffer: np.ndarray) -> np.ndarray:
    """GGUI's ``width x height x 4`` float image (row 0 at the bottom) as ``height x width x 3`` uint8."""
    rgb = np.transpose(buffer[:, :, :3], (1, 0, 2))[::-1]
    return np.ascontiguousarray((np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8))


class Progress:
    """A one-line progress bar on stderr: frames, speed, ETA; silent when not a terminal."""

    def __init__(self, total: int, enabled: bool | None = None, stream=None):
        self.stream = stream or sys.stderr
        self.total = max(total, 1)
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.start = time.perf_counter()
        self._last = 0.0

    def update(self, done: int) -> None:
        now = time.perf_counter()
        if not self.enabled or (now - self._last < 0.1 and done < self.total):
            return
        self._last = now
        speed = done / max(now - self.start, 1e-9)
        eta = (self.total - done) / speed if speed > 0 else 0.0
        width = 28
        filled = int(width * done / self.total)
        bar = "#" * filled + "-" * (width - filled)
        self.stream.write(f"\r[{bar}] {done}/{self.total} frames  {speed:5.1f} fps  "
                          f"ETA {int(eta) // 60}:{int(eta) % 60:02d} ")
        self.stream.flush()

    def finish(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


_IMGUI_INI = Path("imgui.ini")


def _remove_imgui_ini(existed_before: bool) -> None:
    # Dear ImGui (inside GGUI) saves panel positions to ./imgui.ini, and Taichi offers no
    # way to turn that off: don't leave one behind in the user's folder
    if not existed_before and _IMGUI_INI.is_file():
        _IMGUI_INI.unlink(missing_ok=True)


def _window(title: str, size: tuple[int, int], show: bool, fps: float | None = None):
    """A GGUI window; a missing Vulkan driver becomes a :class:`~sandbox.BackendError` that says so."""
    import atexit

    import taichi as ti

    from ..runtime import BackendError

    atexit.register(_remove_imgui_ini, _IMGUI_INI.exists())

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

    Args:
        output: the ``.mp4`` path (ignored with ``frames_dir``).
        size: ``(width, height)`` in pixels; odd sizes are rounded down to even
            (H.264 ``yuv420p`` needs even sizes).
        fps: frames per second of the video.
        total_frames: for the progress bar.
        caption: draw the scene name, integrator, dt and time in a corner.
        quiet: no progress bar.
        frames_dir: write ``frame_00000.png``... there instead of a video.
        options: what to draw.
    """

    def __init__(self, output: str | Path, size=(1280, 720), fps: float = 30.0, total_frames: int = 0,
                 caption: bool = True, quiet: bool = False, frames_dir: str | Path | None = None,
                 options: DrawOptions | None = None):
        w, h = int(size[0]), int(size[1])
        if w < 2 or h < 2:
            raise OutputError(f"the video size must be at least 2x2 pixels, got {w}x{h}")
        self.size = (w - w % 2, h - h % 2)
        self.output = Path(output)
        self.fps = fps
        self.caption = caption
        self.frames_dir = Path(frames_dir) if frames_dir is not None else None
        self.options = options or DrawOptions()
        self.progress = Progress(total_frames, enabled=False if quiet else None)
        self.frames_written = 0
        self._writer = None
        self._temp: Path | None = None

    # -- backend protocol ---------------------------------------------------------

    def open(self, runner) -> None:
        import taichi as ti

        self._open_output()
        sim = runner.simulation
        self.window = _window("cloth-sandbox", self.size, show=False)
        self.canvas = self.window.get_canvas()
        self.scene = self.window.get_scene()
        self.ti_camera = ti.ui.Camera()
        self.camera = OrbitCamera.framing(*scene_bounds(sim), sim.scene.camera)
        self.renderer = SceneRenderer(sim)
        self.name = sim.scene.name or "scene"
        self.render(runner)  # imgui lays a new window out one frame late: draw a frame to throw away

    def is_open(self) -> bool:
        return True

    def show(self, runner) -> None:
        image = self.render(runner)
        if self.frames_dir is not None:
            import imageio.v3 as iio

            try:
                iio.imwrite(self.frames_dir / f"frame_{self.frames_written:05d}.png", image)
            except OSError as exc:
                raise OutputError(f"cannot write a frame to {self.frames_dir}: {exc.strerror or exc}") from None
        else:
            try:
                self._writer.send(image)
            except (OSError, RuntimeError, StopIteration) as exc:
                raise OutputError(f"the video encoder failed: {exc}") from None
        self.frames_written += 1
        self.progress.update(self.frames_written)

    def diverged(self, runner, error) -> bool:
        return False

    def close(self, runner, completed: bool) -> None:
        self.progress.finish()
        writer, self._writer = self._writer, None
        failure = None
        if writer is not None:
            try:
                writer.close()
            except Exception as exc:  # ffmpeg reports a failure when it is closed
                failure = OutputError(f"the video encoder failed: {exc}")
        if self._temp is not None:
            if completed and failure is None:
                try:
                    os.replace(self._temp, self.output)
                except OSError as exc:
                    failure = OutputError(f"cannot write {self.output}: {exc.strerror}")
            if self._temp.exists():
                self._temp.unlink()
        if hasattr(self, "window"):
            self.window.destroy()
        if failure is not None and completed:
            raise failure

    # -- drawing --------------------------------------------------------------------

    def render(self, runner) -> np.ndarray:
        """The current frame as ``height x width x 3`` uint8."""
        sim = runner.simulation
        self.camera.apply(self.ti_camera)
        self.scene.set_camera(self.ti_camera)
        self.renderer.update()
        self.renderer.draw(self.scene, self.options, self.camera.eye())
        self.canvas.set_background_color(BACKGROUND)
        self.canvas.scene(self.scene)
        if self.caption:
            gui = self.window.get_gui()
            w, h = self.size
            box_w, box_h = min(0.98, 290 / w), min(0.5, 66 / h)
            with gui.sub_window(self.name, 0.01, 0.99 - box_h, box_w, box_h) as panel:
                panel.text(f"{sim.integrator_name}   dt = {sim.dt:g} s")
                panel.text(f"t = {sim.time:6.2f} s")
        return image_from_buffer(self.window.get_image_buffer_as_numpy())

    # -- output ---------------------------------------------------------------------

    def _open_output(self):
        if self.frames_dir is not None:
            try:
                self.frames_dir.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise OutputError(f"cannot create the frames folder {self.frames_dir}: {exc.strerror}") from None
            return
        import imageio_ffmpeg

        folder = self.output.parent
        if not folder.is_dir():
            raise OutputError(f"cannot write {self.output}: the folder {folder} does not exist")
        self._temp = folder / f".{self.output.name}.{os.getpid()}.partial.mp4"
        try:
            self._temp.touch()
        except OSError as exc:
            self._temp = None
            raise OutputError(f"cannot write in {folder}: {exc.strerror}") from None
        try:
            self._writer = imageio_ffmpeg.write_frames(
                str(self._temp), self.size, fps=self.fps, codec="libx264", pix_fmt_in="rgb24",
                pix_fmt_out="yuv420p", macro_block_size=2, quality=7,
                output_params=["-movflags", "+faststart"], ffmpeg_log_level="error")
            self._writer.send(None)  # starts ffmpeg
        except Exception as exc:
            raise OutputError(f"cannot start the video encoder: {exc}") from None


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
