"""Headless rendering to an H.264 MP4 (or PNG frames) and the null backend.

Where output may go is checked when the backend is made, before anything is
simulated: a regular file (replaced) or a new name in an existing folder. A
device, a FIFO, a socket, a folder or a symbolic link (unless
``follow_symlinks``) is refused with :class:`OutputError`, so ``-o /dev/null``
never turns the device into a file. A frames folder must be empty unless
``overwrite``, which removes its old ``frame_*.png`` first.

The video is encoded into a temporary file beside the output,
``.NAME.PID.partial.mp4`` (created exclusively, so two renders to one path
never share one), and renamed onto the output when the last frame is in: an
interrupt or a crash never leaves a broken file at the output path, and of two
renders to one path the later one replaces the file whole. Partial files of
processes that are gone (a SIGKILL) are removed by the next render into that
folder. PNG frames likewise go to a hidden name first, so a full disk never
leaves a truncated or empty PNG.

Rendering never waits for the encoder: a Taichi kernel turns GGUI's float
read-back into 8-bit RGB in one pass, and a writer thread hands the frame to
ffmpeg (libx264, preset ``veryfast``; ffmpeg comes with imageio-ffmpeg, no
system ffmpeg is needed) or to a PNG file, through a small pool of buffers.
An error in the writer is raised in the render loop as :class:`OutputError`.
"""

from __future__ import annotations

import errno
import os
import queue
import re
import stat
import subprocess
import sys
import tempfile
import threading
from fractions import Fraction
from pathlib import Path

import numpy as np

from .camera import OrbitCamera
from .caption import Caption
from .render import BACKGROUND, DrawOptions, SceneRenderer, StageClock, image_into, scene_bounds

__all__ = ["ViewerVideo", "ViewerNull", "OutputError", "Progress", "image_from_buffer", "image_into",
           "check_output", "check_frames_dir", "remove_stale_partials", "H264_OPTIONS"]

#: libx264 at ``veryfast`` encodes a 1280x720 frame of the cape in about half the time of
#: ``medium``; at CRF 18 the file is smaller than ``medium`` at imageio's default CRF 15
#: and shows no visible loss (see benchmarks/README.md)
H264_OPTIONS = ("-c:v", "libx264", "-preset", "veryfast", "-crf", "18", "-pix_fmt", "yuv420p")
#: frames in flight between the render loop and the writer thread
BUFFERS = 3

FRAME_NAME = re.compile(r"^frame_\d{5,}\.png$")
#: ``.NAME.PID.partial.mp4`` (or ``.NAME.PID-K.partial.png``): a file being written by process PID
PARTIAL_NAME = re.compile(r"^\..+\.(?P<pid>\d+)(?:-\d+)?\.partial\.(?:mp4|png)$")


class OutputError(RuntimeError):
    """The output cannot be written or the encoder failed."""


def image_from_buffer(buffer: np.ndarray) -> np.ndarray:
    """GGUI's ``width x height x 4`` float image (row 0 at the bottom) as ``height x width x 3`` uint8."""
    rgb = np.transpose(buffer[:, :, :3], (1, 0, 2))[::-1]
    return np.ascontiguousarray((np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8))


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISLNK, "a symbolic link")):
        if test(mode):
            return name
    return "not a regular file"


def _resolve_link(path: Path, follow_symlinks: bool, what: str) -> Path:
    if not path.is_symlink():
        return path
    if not follow_symlinks:
        raise OutputError(f"{what} {path} is a symbolic link (to {os.readlink(path)}); it is not replaced: "
                          f"pass --follow-symlinks to write to its target, or name another path")
    return Path(os.path.realpath(path))


def _check_folder(folder: Path, what: str) -> None:
    if not folder.is_dir():
        raise OutputError(f"cannot write {what}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write {what}: the folder {folder} is not writable")


def check_output(path: str | Path, follow_symlinks: bool = False) -> Path:
    """The file a video for ``path`` is written to, or :class:`OutputError` saying why there is none.

    Allowed: an existing regular file (it is replaced) or a new name in an
    existing, writable folder; with ``follow_symlinks`` a symbolic link leads
    to its target, which must pass the same test.
    """
    target = _resolve_link(Path(path), follow_symlinks, "the output")
    try:
        mode = target.stat().st_mode
    except FileNotFoundError:
        mode = None
    except OSError as exc:
        raise OutputError(f"cannot write {target}: {exc.strerror}") from None
    if mode is not None and not stat.S_ISREG(mode):
        raise OutputError(f"cannot write {target}: it is {_kind(mode)}, not a regular file, "
                          "and is not replaced")
    _check_folder(target.parent, str(target))
    return target


def _pid_alive(pid: int) -> bool:
    if pid <= 0 or os.name != "posix":
        return True  # not a process id, or no signal 0 to ask with (on Windows it is CTRL_C_EVENT)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: someone else's live process
        return True
    return True


def _stale(name: str) -> bool:
    match = PARTIAL_NAME.match(name)
    return bool(match) and int(match["pid"]) != os.getpid() and not _pid_alive(int(match["pid"]))


def remove_stale_partials(folder: str | Path) -> int:
    """Remove the partial files in ``folder`` whose writing process is gone; returns how many."""
    removed = 0
    try:
        names = os.listdir(folder)
    except OSError:
        return 0
    for name in names:
        if _stale(name):
            try:
                os.unlink(os.path.join(folder, name))
                removed += 1
            except OSError:
                pass
    return removed


def check_frames_dir(folder: str | Path, overwrite: bool = False, follow_symlinks: bool = False) -> Path:
    """The folder PNG frames are written to, or :class:`OutputError` saying why not.

    Allowed: a new folder (made when the render starts) under an existing,
    writable one, or an empty folder; a folder with files in it only with
    ``overwrite`` (its ``frame_*.png`` are removed when the render starts, so
    no frame of an earlier run is mixed in; other files are left alone).
    """
    folder = _resolve_link(Path(folder), follow_symlinks, "the frames folder")
    if not folder.exists():
        ancestor = folder.parent
        while not ancestor.exists() and ancestor != ancestor.parent:
            ancestor = ancestor.parent
        _check_folder(ancestor, f"the frames folder {folder}")
        return folder
    if not folder.is_dir():
        raise OutputError(f"the frames folder {folder} is {_kind(folder.stat().st_mode)}, not a folder")
    _check_folder(folder, f"frames to {folder}")
    entries = [name for name in os.listdir(folder) if not _stale(name)]
    if entries and not overwrite:
        raise OutputError(f"the frames folder {folder} is not empty ({len(entries)} entries, "
                          f"e.g. {sorted(entries)[0]}); pass --overwrite to replace its frames, "
                          f"or name an empty or new folder")
    return folder


def _disk_problem(exc: BaseException | None, log: str) -> str | None:
    """'the disk is full' (or the like) if an OSError or ffmpeg's log says so, else None."""
    code = getattr(exc, "errno", None)
    if code == errno.ENOSPC or "No space left on device" in log:
        return "the disk is full (no space left on device)"
    if code == errno.EDQUOT or "Disk quota exceeded" in log:
        return "the disk quota is exceeded"
    if code == errno.EFBIG or "File too large" in log:
        return "the file grew larger than this file system (or a ulimit) allows"
    return None


class _FrameWriter:
    """A writer thread fed through a pool of ``BUFFERS`` frame buffers.

    The render loop takes a free buffer (:meth:`buffer`, which waits while
    all are in flight), fills it and :meth:`submit` s it; the thread hands each
    to ``sink(image, index)`` in order and returns the buffer to the pool. The
    sink's first error stops the writing and is raised by the next
    :meth:`buffer` or by :meth:`finish` as ``describe(error, index)``.
    """

    def __init__(self, shape, sink, describe):
        self._sink, self._describe = sink, describe
        self._free: queue.SimpleQueue = queue.SimpleQueue()
        self._full: queue.SimpleQueue = queue.SimpleQueue()
        for _ in range(BUFFERS):
            self._free.put(np.empty(shape, np.uint8))
        self.written = 0
        self.error: BaseException | None = None
        self._abort = False
        self._thread = threading.Thread(target=self._run, name="cloth-sandbox frame writer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while (image := self._full.get()) is not None:
            if self.error is None and not self._abort:
                try:
                    self._sink(image, self.written)
                    self.written += 1
                except BaseException as exc:  # raised in the render loop
                    self.error = exc
            self._free.put(image)

    def _raise(self) -> None:
        if self.error is not None:
            self._abort = True  # first: the thread writes nothing more
            error, self.error = self.error, None
            raise self._describe(error, self.written)

    def buffer(self) -> np.ndarray:
        image = self._free.get()
        self._raise()
        return image

    def submit(self, image: np.ndarray) -> None:
        self._full.put(image)

    def finish(self) -> None:
        """Write what is queued, stop the thread; raise the sink's error, if any."""
        self._full.put(None)
        self._thread.join()
        self._raise()

    def abort(self, timeout: float = 10.0) -> None:
        """Drop what is queued (the frame being written is finished) and stop the thread."""
        self._abort = True
        self._full.put(None)
        self._thread.join(timeout)


class _Encoder:
    """ffmpeg reading raw RGB frames on its stdin and writing an H.264 MP4 to ``path``."""

    def __init__(self, path: Path, size: tuple[int, int], fps: float):
        import imageio_ffmpeg

        w, h = size
        rate = Fraction(fps).limit_denominator(1001)
        self.command = [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-nostats", "-loglevel", "error",
                        "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", str(rate),
                        "-i", "pipe:0", "-an", *H264_OPTIONS, "-movflags", "+faststart", "-f", "mp4", "-y", str(path)]
        self.log = tempfile.TemporaryFile()
        # its own process group: a Ctrl-C in the terminal reaches the render, which stops ffmpeg itself
        group = {"process_group": 0} if os.name == "posix" else {}
        self.proc = subprocess.Popen(self.command, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                     stderr=self.log, **group)

    def write(self, image: np.ndarray, index: int) -> None:
        self.proc.stdin.write(image)  # a C-contiguous uint8 array; the GIL is released while it waits

    def log_text(self) -> str:
        self.log.seek(0)
        return self.log.read().decode(errors="replace")

    def finish(self, timeout: float | None = None) -> int:
        """Close the input and wait for ffmpeg to write the file (kill it after ``timeout`` s); its status."""
        try:
            self.proc.stdin.close()
        except OSError:  # the pipe is broken: ffmpeg has gone
            pass
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            return self.proc.returncode

    def kill(self) -> None:
        """Stop ffmpeg if it still runs and let go of its pipe and log."""
        if self.proc.poll() is None:
            self.proc.kill()
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        self.proc.wait()
        self.log.close()


class Progress:
    """The video's progress bar on stderr (rich: frames, speed, time left); silent when not a terminal.

    (rich comes with Taichi; it redraws one line and degrades to nothing on a pipe, which a hand-written
    bar did less well.)
    """

    def __init__(self, total: int, enabled: bool | None = None, stream=None):
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress as Bar, TextColumn, TimeRemainingColumn

        stream = stream or sys.stderr
        self.enabled = stream.isatty() if enabled is None else enabled
        self.total = max(total, 1)
        self._bar = Bar(BarColumn(), MofNCompleteColumn(), TextColumn("frames"),
                        TextColumn("{task.fields[rate]}"), TimeRemainingColumn(),
                        console=Console(file=stream, force_terminal=self.enabled or None),
                        disable=not self.enabled, transient=False, auto_refresh=False)
        self._task = self._bar.add_task("render", total=self.total, rate="")
        self._started = False

    def restart(self) -> None:
        """Count speed and time left from now (after the first frame's compilation)."""
        self._bar.reset(self._task, total=self.total, rate="")

    def update(self, done: int) -> None:
        if not self.enabled:
            return
        if not self._started:
            self._bar.start()
            self._started = True
        speed = self._bar.tasks[0].speed
        self._bar.update(self._task, completed=done, rate=f"{speed:5.1f} fps" if speed else "")
        self._bar.refresh()

    def finish(self) -> None:
        if self._started:
            self._bar.stop()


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
        self._writer: _FrameWriter | None = None
        self._encoder: _Encoder | None = None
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
        import taichi as ti

        if not self.quiet:
            print("compiling kernels…", file=sys.stderr, flush=True)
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
        self.progress.restart()  # the speed and time left are of the frames to come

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

    def open_output(self) -> None:
        """Start the encoder (or the frames folder) without a window; frames then come from :meth:`write`."""
        self._open_output()

    def write(self, image: np.ndarray) -> None:
        """Queue one ``height x width x 3`` uint8 frame of :attr:`size`; end with ``close(None, completed)``."""
        buffer = self._writer.buffer()  # raises the writer's error, if any
        np.copyto(buffer, image)
        self._writer.submit(buffer)
        self.frames_rendered += 1
        self.progress.update(self.frames_rendered)

    # -- drawing --------------------------------------------------------------------

    def render(self, runner, out: np.ndarray | None = None) -> np.ndarray:
        """The current frame as ``height x width x 3`` uint8, into ``out`` if given."""
        sim, clock = runner.simulation, self.clock
        self.renderer.update()
        followed = self.renderer.followed()
        if followed is not None:
            self.camera.track(*followed)
        self.camera.apply(self.ti_camera, self.size[0] / self.size[1])
        self.scene.set_camera(self.ti_camera)
        clock.lap("update")
        self.renderer.draw(self.scene, self.options, self.camera)
        self.canvas.set_background_color(BACKGROUND)
        self.canvas.scene(self.scene)
        clock.lap("draw")
        if out is None:
            out = np.empty((self.size[1], self.size[0], 3), np.uint8)
        buffer = self.window.get_image_buffer_as_numpy()  # GGUI renders here, then reads back
        clock.lap("render + readback")
        image_into(buffer, out)
        clock.lap("convert")
        if self.caption:  # drawn into the frame: GGUI's 13 px font is too small for a projector
            if not hasattr(self, "_caption"):
                self._caption = Caption(self.size)
            self._caption.draw(out, [f"{self.name}   {sim.integrator_name}   dt = {sim.dt:g} s",
                                     f"t = {sim.time:6.2f} s"])
            clock.lap("caption")
        return out

    # -- output ---------------------------------------------------------------------

    def _open_output(self):
        shape = (self.size[1], self.size[0], 3)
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
            self._writer = _FrameWriter(shape, self._write_png, self._png_failure)
            return
        self.target = target = check_output(self.output, self.follow_symlinks)
        remove_stale_partials(target.parent)
        self._temp = self._partial_path(target, "mp4")
        try:
            encoder = self._encoder = _Encoder(self._temp, self.size, self.fps)
        except OSError as exc:
            raise OutputError(f"cannot start the video encoder: {exc.strerror or exc}") from None
        self._writer = _FrameWriter(shape, encoder.write, lambda exc, k: self._encoder_failure(exc, encoder))

    @staticmethod
    def _partial_path(target: Path, extension: str) -> Path:
        """A new hidden file beside ``target``, created exclusively (never one another render uses)."""
        stem = f".{target.name}.{os.getpid()}"
        for k in range(1000):
            path = target.with_name(f"{stem}{'' if k == 0 else f'-{k}'}.partial.{extension}")
            try:
                os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
                return path
            except FileExistsError:
                continue
            except OSError as exc:
                raise OutputError(f"cannot write in {target.parent}: {exc.strerror}") from None
        raise OutputError(f"cannot write in {target.parent}: too many partial files of this process")

    def _replace_output(self) -> OutputError | None:
        try:  # what the output is may have changed during the render
            target = check_output(self.output, self.follow_symlinks)
            os.replace(self._temp, target)
        except OutputError as exc:
            return exc
        except OSError as exc:
            return OutputError(f"cannot write {self.output}: {exc.strerror}")
        return None

    def _encoder_failure(self, exc: BaseException | None, encoder: _Encoder) -> OutputError:
        """What went wrong, from the write error ``exc`` (None: ffmpeg failed at the end) and ffmpeg's log."""
        status = encoder.finish(timeout=30.0)
        log = encoder.log_text()
        problem = _disk_problem(exc, log)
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
        data = memoryview(iio.imwrite("<bytes>", image, extension=".png"))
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
        problem = _disk_problem(exc, "") or getattr(exc, "strerror", None) or str(exc)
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
