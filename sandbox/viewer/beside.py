"""The headless export's picture drawn in a process of its own, beside the simulation.

Taichi's kernels, its compiler and GGUI's render and read-back each hold Python's
lock while they run, so in one process the simulation, the compile of its step and
the picture take turns on one core while the other waits (``cloth-sandbox render``
of the cape on the 2-core VM: a frame is 57 ms of GGUI and 6 of simulation, one
after the other, and the step's 1.5 s compile comes before the first frame). With a
:class:`RenderProcess` a child process draws instead: forked before the parent starts
Taichi, it builds a picture of the same scene (its particles, springs and obstacles:
no integrator, constraints or forces), opens the off-screen window while the parent
builds and compiles its simulation, then draws each state the parent sends
(positions, time, torn springs) into a slot of memory the two share, as 8-bit pixels in
GGUI's order. The parent, idle while the child draws, turns each picture upright into a
frame of the :class:`~sandbox.viewer.video.ViewerVideo`'s writer, writes the caption on
it and hands it to the writer thread and encoder as ever. The transpose is the parent's
so that it leaves the child, whose drawing sets the pace (the cape at 1280x720 on the
2-core VM: the whole command 4.09 s against 4.33 with the child turning frames
upright). :data:`FRAMES` slots are in flight (sent, being drawn, or drawn and not yet
taken in), besides the writer's frames.

What the video guarantees holds: its output was checked when it was made, before
anything is simulated; an interrupted or failed render leaves no file (the child
removes the partial file itself if the parent is killed); errors keep their type,
raised by the next frame or by ``close``. The child ignores the terminal's signals:
the parent, which gets them, tells it to stop, and it stops by itself when the
parent is gone. Used where ``fork`` is available and Taichi is not yet started in
the process (the command line); otherwise :func:`beside` returns the video itself.
"""

from __future__ import annotations

import collections
import mmap
import multiprocessing
import os
import signal
import sys
import time
import traceback
import warnings

import numpy as np

from .video import _IMGUI_INI, _remove_imgui_ini, bytes_into, upright_into

__all__ = ["RenderProcess", "beside", "FRAMES"]

#: pictures in flight between the simulation and the child that draws them
FRAMES = 4
#: seconds the parent waits for the child's last frames and its exit
CLOSE_TIMEOUT = 60.0


def beside(video, scene, precision: str = "f32"):
    """``video`` drawn by a :class:`RenderProcess` where one can start; else ``video`` itself."""
    from .. import runtime

    if runtime.current() is not None or "fork" not in multiprocessing.get_all_start_methods():
        return video
    return RenderProcess(video, scene, precision)


class _Picture:
    """What the video draws of a simulation, in the child: the scene, its particles and springs
    (a :class:`~sandbox.system.ParticleSystem`, whose positions and time the parent sends) and
    its obstacles; no integrator, constraints or forces, which only the parent's simulation runs."""

    def __init__(self, scene, precision: str):
        from .. import runtime
        from ..build import build_arrays
        from ..obstacles import obstacles_from_scene
        from ..system import ParticleSystem

        runtime.init("cpu", precision)
        self.scene = scene
        with runtime.batch():  # (one SNode tree, as a Simulation's)
            self.system = ParticleSystem(build_arrays(scene), scene.gravity, scene.drag)
        self.obstacles = obstacles_from_scene(scene)

    @property
    def time(self) -> float:
        return self.system.time


class _Mirror:
    """What the video reads of a runner: its simulation (here the child's picture of it)."""

    def __init__(self, simulation):
        self.simulation = simulation


def _serve(connection, parents_end, video, scene, precision, slots) -> None:
    """The child: a picture of the scene, the window, and one drawing for each state that comes."""
    parents_end.close()  # (inherited): the pipe ends, and the child stops, when the parent is gone
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, signal.SIG_IGN)  # the parent gets these and says what to do
    warnings.simplefilter("ignore")  # the parent's simulation says what there is to say about the scene

    def send(*message) -> None:
        try:
            connection.send(message)
        except (BrokenPipeError, OSError):  # the parent has gone: nobody to tell
            pass

    partial = encoder = None  # the parent's partial file and ffmpeg's pid: if the parent is killed
    had_ini = _IMGUI_INI.exists()  # (the window's atexit clean-up does not run in a child: done below)
    try:
        picture = _Picture(scene, precision)
        system, mirror = picture.system, _Mirror(picture)
        video.open_window(mirror)
        while True:
            try:
                message = connection.recv()
            except (EOFError, OSError):  # the parent is gone (killed): its encoder's input ends too
                if partial is not None:
                    _wait_gone(encoder, 10.0)  # (ffmpeg finishing its file could make it anew)
                    try:
                        os.unlink(partial)
                    except OSError:
                        pass
                break
            if message[0] == "close":
                break
            if message[0] == "output":
                _, partial, encoder = message
                continue
            _, slot, x, t, alive = message
            system.write_positions(x)
            system.time = t
            if alive is not None:
                system.spring_alive.from_numpy(alive)
            bytes_into(video.draw(mirror), slots[slot])
            send("drawn", slot)
    except BaseException as exc:
        try:
            send("error", exc, traceback.format_exc())
        except Exception:  # an exception that cannot be pickled travels as its text
            send("error", RuntimeError(f"{type(exc).__name__}: {exc}"), traceback.format_exc())
    finally:
        if hasattr(video, "window"):
            video.window.destroy()
        _remove_imgui_ini(had_ini)
        send("closed")


def _wait_gone(pid: int | None, timeout: float) -> None:
    """Wait up to ``timeout`` s for process ``pid`` (not a child of this one) to end."""
    deadline = time.monotonic() + timeout
    while pid is not None and time.monotonic() < deadline:
        try:
            with open(f"/proc/{pid}/stat") as stat:
                if stat.read().rsplit(")", 1)[1].split()[0] in "ZX":
                    return
        except OSError:  # gone (or no /proc: then it has had the time)
            return
        time.sleep(0.05)


class RenderProcess:
    """A :class:`~sandbox.viewer.video.ViewerVideo` whose frames a child process draws.

    Make it before the parent's simulation is built (that is the time it saves); then use
    it as the runner's backend. ``size``, ``frames_written`` and ``kept()`` are the video's.

    Args:
        video: the (unopened) video; its output has been checked.
        scene: the scene the parent simulates.
        precision: the parent's simulation's.
    """

    def __init__(self, video, scene, precision: str = "f32"):
        self.video = video
        w, h = video.size
        size = h * w * 4
        # shared with the child (an anonymous shared mapping survives the fork): the pictures it draws,
        # in GGUI's order (see sandbox.viewer.video.frame_into)
        self._memory = mmap.mmap(-1, FRAMES * size)
        self._slots = [np.frombuffer(self._memory, np.uint8, size, k * size).reshape(w, h, 4)
                       for k in range(FRAMES)]
        self._free = list(range(FRAMES))
        context = multiprocessing.get_context("fork")
        for stream in (sys.stdout, sys.stderr):  # (or the child would write out a copy of what is pending)
            stream.flush()
        self._connection, theirs = context.Pipe()
        self._process = context.Process(target=_serve, name="cloth-sandbox render", daemon=True,
                                        args=(theirs, self._connection, video, scene, precision, self._slots))
        self._process.start()
        theirs.close()
        #: slots sent to the child, with their frame's caption, in order
        self._drawing: collections.deque = collections.deque()
        self._opened = self._closed = self._child_done = False
        #: the positions sent with each frame (the message is a copy: one array serves every frame)
        self._positions: np.ndarray | None = None
        self._error: BaseException | None = None

    @property
    def size(self):
        return self.video.size

    @property
    def frames_written(self) -> int:
        return self.video.frames_written

    def kept(self) -> str:
        return self.video.kept()

    # -- backend protocol -----------------------------------------------------------

    def open(self, runner) -> None:
        video = self.video
        if not video.quiet:
            print("compiling kernels…", file=sys.stderr, flush=True)
        video.open_output()  # the encoder is this process's (started after the fork)
        self._opened = True
        if video._temp is not None:
            self._send("output", str(video._temp), video._encoder.proc.pid)

    def is_open(self) -> bool:
        return True

    def show(self, runner) -> None:
        slot = self._free_slot()
        sim = runner.simulation
        system = sim.system
        if self._positions is None:
            self._positions = np.empty((system.n, 3), system.numpy_dtype)
        alive = system.spring_alive.to_numpy() if getattr(system, "tearing", False) else None
        self._drawing.append((slot, self.video.caption_lines(sim)))  # (first: a signal may come at any line)
        self._send("frame", slot, system.read_positions(self._positions), float(system.time), alive)

    def diverged(self, runner, error) -> bool:
        return False

    def close(self, runner, completed: bool) -> None:
        """Finish (``completed``) or abandon the video; raise its error if it was to be finished."""
        if self._closed:
            return
        self._closed = True
        try:
            while completed and self._drawing and self._error is None:  # the last frames
                if not self._connection.poll(CLOSE_TIMEOUT):
                    self._error = RuntimeError(f"the render process drew nothing for {CLOSE_TIMEOUT:g} s")
                    break
                self._receive()
        except BaseException as exc:
            self._error = self._error or exc
        self._drawing.clear()  # (abandoned: what the child still draws is dropped)
        self._send("close")
        while not self._child_done and self._connection.poll(CLOSE_TIMEOUT):
            self._receive()
        self._process.join(CLOSE_TIMEOUT if self._child_done else 1.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()
        self._connection.close()
        failed, self._error = self._error, None
        if self._opened:
            self.video.close(runner, completed and failed is None)  # raises the encoder's error
        if completed and failed is not None:
            raise failed

    # -- frames and messages ----------------------------------------------------------

    def _free_slot(self) -> int:
        """A slot for the child to draw into, taking in the pictures it has drawn meanwhile."""
        while True:
            while self._drawing and self._connection.poll():
                self._receive()
            self._raise()
            if self._free:
                return self._free.pop()
            self._receive()  # every slot is with the child: wait for its next picture

    def _send(self, *message) -> None:
        try:
            self._connection.send(message)
        except (BrokenPipeError, OSError):  # the child has gone: what it said is in the pipe
            if self._error is None and not self._closed:
                while not self._child_done and self._connection.poll(CLOSE_TIMEOUT):
                    self._receive()
                self._error = self._error or RuntimeError("the render process stopped unexpectedly")
                self._raise()

    def _receive(self) -> None:
        """Take one message from the child (waiting for it)."""
        try:
            message = self._connection.recv()
        except (EOFError, OSError):
            self._child_done = True
            if self._error is None:
                self._error = RuntimeError(f"the render process stopped unexpectedly "
                                           f"(exit status {self._process.exitcode})")
            self._drawing.clear()
            return
        kind = message[0]
        if kind == "drawn":
            if not self._drawing:  # a frame abandoned by close()
                return
            slot, lines = self._drawing.popleft()
            assert slot == message[1], "pictures come back in order"
            try:
                frame = self.video.buffer()  # (waits while the writer's frames are all in flight)
                upright_into(self._slots[slot], frame)
            finally:
                self._free.append(slot)
            self.video.caption_into(frame, lines)
            self.video.submit(frame)
        elif kind == "error":
            if self._error is None:
                self._error = message[1]
                self._error.__notes__ = [f"in the render process:\n{message[2]}"]
            self._drawing.clear()
        elif kind == "closed":
            self._child_done = True

    def _raise(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise error
