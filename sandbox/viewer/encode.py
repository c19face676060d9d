"""The encoding half of the headless render: where output may go, the writer thread, ffmpeg, progress.

Where output may go is checked before anything is simulated: a regular file
(replaced) or a new name in an existing folder. A device, a FIFO, a socket, a
folder or a symbolic link (unless ``follow_symlinks``) is refused with
:class:`OutputError`, so ``-o /dev/null`` never turns the device into a file.
A frames folder must be empty unless ``overwrite``. Files are written under a
hidden partial name first (:func:`partial_path`, created exclusively), and
partial files of processes that are gone are removed by the next render into
that folder (:func:`remove_stale_partials`).

Rendering never waits for the encoder: a writer thread (:class:`FrameWriter`)
hands each frame to ffmpeg (:class:`Encoder`: libx264, preset ``ultrafast``,
CRF 23, one thread, niceness 10; ffmpeg comes with imageio-ffmpeg, no system
ffmpeg is needed) or to a PNG file, through a small pool of buffers.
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

__all__ = ["OutputError", "Progress", "FrameWriter", "Encoder", "check_output", "check_frames_dir",
           "remove_stale_partials", "partial_path", "disk_problem", "H264_OPTIONS", "BUFFERS",
           "FRAME_NAME"]

#: libx264 at ``ultrafast`` with one thread: on the 2-core VM a 1280x720 frame of the cape costs
#: ffmpeg 7-8 ms of CPU against 22-27 at ``veryfast`` (and 3 of them are swscale's RGB -> YUV);
#: at CRF 23 it is 47 dB PSNR to the frames it is given (``veryfast`` CRF 18: 46 dB) in a
#: file 1.6x the size (benchmarks/README.md). One thread: on 2 cores ffmpeg competes with
#: the renderer for the CPU, and x264's frame threads only add overhead (7.3 against 8-10 ms)
H264_OPTIONS = ("-c:v", "libx264", "-preset", "ultrafast", "-crf", "23", "-threads", "1")
#: ffmpeg's niceness: under load, the render loop gets the CPU first, and ffmpeg, a frame or
#: two behind through the writer's buffers, what is left (the cape at 1280x720 on the 2-core VM
#: at load 3-4: 52 against 55 ms a frame; the simulation's lap 6.5 against 13.6 ms, ffmpeg
#: having encoded the frame before on the same core at once)
ENCODER_NICE = 10
#: frames in flight between the render loop and the writer thread
BUFFERS = 3

FRAME_NAME = re.compile(r"^frame_\d{5,}\.png$")
#: ``.NAME.PID.partial.mp4`` (or ``.NAME.PID-K.partial.png``): a file being written by process PID
PARTIAL_NAME = re.compile(r"^\..+\.(?P<pid>\d+)(?:-\d+)?\.partial\.(?:mp4|png)$")


class OutputError(RuntimeError):
    """The output cannot be written or the encoder failed."""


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


def partial_path(target: Path, extension: str) -> Path:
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


def disk_problem(exc: BaseException | None, log: str) -> str | None:
    """'the disk is full' (or the like) if an OSError or ffmpeg's log says so, else None."""
    code = getattr(exc, "errno", None)
    if code == errno.ENOSPC or "No space left on device" in log:
        return "the disk is full (no space left on device)"
    if code == errno.EDQUOT or "Disk quota exceeded" in log:
        return "the disk quota is exceeded"
    if code == errno.EFBIG or "File too large" in log:
        return "the file grew larger than this file system (or a ulimit) allows"
    return None


class FrameWriter:
    """A writer thread fed through a pool of ``BUFFERS`` frame buffers.

    The render loop takes a free buffer (:meth:`buffer`, which waits while
    all are in flight; the pool is ``buffers`` if given, else ``BUFFERS`` new
    ones), fills it and :meth:`submit` s it; the thread hands each
    to ``sink(image, index)`` in order and returns the buffer to the pool. The
    sink's first error stops the writing and is raised by the next
    :meth:`buffer` or by :meth:`finish` as ``describe(error, index)``.
    """

    def __init__(self, shape, sink, describe, buffers=None):
        self._sink, self._describe = sink, describe
        self._free: queue.SimpleQueue = queue.SimpleQueue()
        self._full: queue.SimpleQueue = queue.SimpleQueue()
        for image in buffers if buffers is not None else (np.empty(shape, np.uint8) for _ in range(BUFFERS)):
            self._free.put(image)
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

    def buffer(self, block: bool = True) -> np.ndarray | None:
        """A free buffer (waiting for one, or None at once without ``block``); raises the sink's error."""
        try:
            image = self._free.get(block)
        except queue.Empty:
            image = None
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


class Encoder:
    """ffmpeg reading raw frames of ``pix_fmt`` (``rgb24``; ``rgb0``: RGB and a padding byte) on its stdin
    and writing an H.264 ``yuv420p`` MP4 to ``path``."""

    def __init__(self, path: Path, size: tuple[int, int], fps: float, pix_fmt: str = "rgb24"):
        import imageio_ffmpeg

        w, h = size
        rate = Fraction(fps).limit_denominator(1001)
        self.command = [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-nostats", "-loglevel", "error",
                        "-f", "rawvideo", "-pix_fmt", pix_fmt, "-s", f"{w}x{h}", "-r", str(rate),
                        "-i", "pipe:0", "-an", *H264_OPTIONS, "-pix_fmt", "yuv420p",
                        "-movflags", "+faststart", "-f", "mp4", "-y", str(path)]
        self.log = tempfile.TemporaryFile()
        # its own process group: a Ctrl-C in the terminal reaches the render, which stops ffmpeg itself
        group = {"process_group": 0} if os.name == "posix" else {}
        self.proc = subprocess.Popen(self.command, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                     stderr=self.log, **group)
        if ENCODER_NICE and hasattr(os, "setpriority"):
            try:
                os.setpriority(os.PRIO_PROCESS, self.proc.pid, ENCODER_NICE)
            except OSError:  # gone already: its failure is reported by the first write
                pass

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


