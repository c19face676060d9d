"""The headless export's picture drawn in processes of their own, beside the simulation.

Taichi's kernels, its compiler and GGUI's render and read-back each hold Python's
lock while they run, so in one process the simulation, the compile of its step and
the picture take turns on one core while the other waits (``cloth-sandbox render``
of the cape on the 2-core VM: a frame is 57 ms of GGUI and 6 of simulation, one
after the other, and the step's 1.5 s compile comes before the first frame). With a
:class:`RenderProcess` child processes draw instead: forked before the parent starts
Taichi, each builds a picture of the same scene (its particles, springs and obstacles:
no integrator, constraints or forces), opens an off-screen window while the parent
builds and compiles its simulation, then draws the states the parent sends it
(positions, time, torn springs) into slots of memory they share, as 8-bit pixels in
GGUI's order. Each child sees every state and draws those the parent gives it, so what
goes on from frame to frame (a following camera, a trail) is the same in each. The
parent, idle while the children draw, turns each picture upright into a frame of the
:class:`~sandbox.viewer.video.ViewerVideo`'s writer, writes the caption on it and hands
the frames, in order, to the writer thread and encoder as ever.

Drawing sets the pace, so it may be spread: with two children each draws every other
frame, and one's Python work and read-back run while the other's renderer takes the
cores. Two bare GGUI loops on the 2-core VM draw 180 frames of the cape in 2.3 s, one
in 2.9; but there the parent and ffmpeg already take what one child leaves, and two
children made the whole command 1 % faster at best and 2 % slower when the VM was slow.
So :func:`render_processes` chooses two only where there are four CPUs or more (not
measured: no such machine was at hand), and ``--render-processes`` chooses. The
transpose is the parent's so that it leaves the children (a command whose child skipped it
took 4.09 s against 4.33; moved to the parent, with the positions' copies of
:meth:`~sandbox.system.ParticleSystem.read_positions`, 4.23 against 4.43). :data:`FRAMES`
slots a child are in flight (sent, being drawn, or drawn and waiting for the frames before
them), besides the writer's frames.

What the video guarantees holds: its output was checked when it was made, before
anything is simulated; an interrupted or failed render leaves no file (the children
remove the partial file themselves if the parent is killed); errors keep their type,
raised by the next frame or by ``close``. The children ignore the terminal's signals:
the parent, which gets them, tells them to stop, and each stops by itself when the
parent is gone. Used where ``fork`` is available and Taichi is not yet started in
the process (the command line); otherwise :func:`beside` returns the video itself.
"""

from __future__ import annotations

import gc
import mmap
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import time
import traceback
import warnings

import numpy as np

from .video import _IMGUI_INI, _remove_imgui_ini, bytes_into, upright_into

__all__ = ["RenderProcess", "beside", "render_processes", "FRAMES"]

#: pictures in flight between the simulation and each child that draws them
FRAMES = 4
#: seconds the parent waits for the children's last frames and their exit
CLOSE_TIMEOUT = 60.0
#: children :func:`render_processes` chooses where drawing is spread, and when: frames of at least
#: this many pixels (and :data:`FRAMES` frames a child), where drawing takes longer than a child's
#: start (about 0.3 s of CPU), with at least this many CPUs (on two, the parent and ffmpeg take what
#: one child leaves: see the module's docstring)
SPREAD_PROCESSES, SPREAD_PIXELS, SPREAD_CPUS = 2, 640 * 360, 4


def render_processes(size: tuple[int, int], frames: int) -> int:
    """How many children draw ``frames`` frames of ``size`` (width, height): one, or
    :data:`SPREAD_PROCESSES` for large, many frames on a machine with the CPUs for them."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    spread = (size[0] * size[1] >= SPREAD_PIXELS and frames >= FRAMES * SPREAD_PROCESSES
              and cpus >= SPREAD_CPUS)
    return SPREAD_PROCESSES if spread else 1


def beside(video, scene, precision: str = "f32", processes: int | None = None):
    """``video`` drawn by a :class:`RenderProcess` (``processes`` children, else
    :func:`render_processes`) where one can start; else ``video`` itself."""
    from .. import runtime

    if runtime.current() is not None or "fork" not in multiprocessing.get_all_start_methods():
        return video
    return RenderProcess(video, scene, precision, processes)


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


def _serve(connection, parents_ends, video, scene, precision, slots) -> None:
    """A child: a picture of the scene, the window, and one drawing for each state that comes."""
    for end in parents_ends:  # (inherited): a pipe ends, and its child stops, when the parent is gone
        end.close()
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
        send("ready")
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
            _, number, slot, x, t, alive = message  # ("frame", ...): slot -1, another child draws it
            system.write_positions(x)
            system.time = t
            if alive is not None:
                system.spring_alive.from_numpy(alive)
            if slot < 0:
                video.follow(mirror)
                continue
            bytes_into(video.draw(mirror), slots[slot])
            send("drawn", number, slot)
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
        try:  # the kernels this process compiled, into Taichi's offline cache: it leaves by os._exit
            from .. import runtime

            runtime.finish()
        except Exception:
            pass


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


def _as_batch():
    """Make the calling thread (and the threads it starts) a ``SCHED_BATCH`` one where it is an ordinary
    one (Linux); its policy and parameters before, or None.

    The parent wakes for each picture a child has drawn and each message, and an ordinary thread that
    wakes may preempt the one running on that core, which is often the child that set the pace and has
    just sent the message; a batch thread waits for the core instead (see ``sched(7)``). The encoder,
    started after, inherits it (with its niceness). Measured in
    alternations of ``cloth-sandbox render`` of the cape on the 2-core VM, 180 frames: 8.75 against
    8.97 s median over six (faster in five), 8.71 against 8.94 over another six (faster in all).
    """
    if not hasattr(os, "sched_setscheduler"):
        return None
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        if before[0] != os.SCHED_OTHER:  # (real-time or idle already: as it is)
            return None
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
    except OSError:
        return None
    return before


def _restore_scheduling(before) -> None:
    if before is not None:
        try:
            os.sched_setscheduler(0, *before)
        except OSError:
            pass


class _Child:
    """A render process and the parent's end of its pipe."""

    def __init__(self, connection, process):
        self.connection, self.process = connection, process
        #: it has opened its window; it has said it is closed (or has gone)
        self.ready = self.done = False
        #: frames sent to it and not yet drawn
        self.in_flight = 0


class RenderProcess:
    """A :class:`~sandbox.viewer.video.ViewerVideo` whose frames child processes draw.

    Make it before the parent's simulation is built (that is the time it saves); then use
    it as the runner's backend. ``size``, ``frames_written`` and ``kept()`` are the video's.

    Args:
        video: the (unopened) video; its output has been checked.
        scene: the scene the parent simulates.
        precision: the parent's simulation's.
        processes: how many children draw (default :func:`render_processes` of the video's size
            and frames).
    """

    def __init__(self, video, scene, precision: str = "f32", processes: int | None = None):
        self.video = video
        w, h = video.size
        n = processes if processes is not None else render_processes(video.size, video.progress.total)
        if n < 1:
            raise ValueError(f"at least one render process, not {n}")
        size = h * w * 4
        # shared with the children (an anonymous shared mapping survives the fork): the pictures they
        # draw, in GGUI's order (see sandbox.viewer.video.frame_into)
        self._memory = mmap.mmap(-1, n * FRAMES * size)
        self._slots = [np.frombuffer(self._memory, np.uint8, size, k * size).reshape(w, h, 4)
                       for k in range(n * FRAMES)]
        self._free = list(range(n * FRAMES))[::-1]
        context = multiprocessing.get_context("fork")
        for stream in (sys.stdout, sys.stderr):  # (or a child would write out a copy of what is pending)
            stream.flush()
        # what exists now (the modules: the command has only parsed its scene) stays out of the cycle
        # collector, as the gc module's documentation advises before a fork: a child's collections then
        # neither walk those objects nor write to them, so their pages stay shared (see cli.entry)
        gc.freeze()
        self._children: list[_Child] = []
        for k in range(n):
            ours, theirs = context.Pipe()
            ends = [child.connection for child in self._children] + [ours]
            process = context.Process(target=_serve, name=f"cloth-sandbox render {k + 1}", daemon=True,
                                      args=(theirs, ends, video, scene, precision, self._slots))
            process.start()
            theirs.close()
            self._children.append(_Child(ours, process))
        #: this thread's scheduling before :func:`_as_batch` (put back by :meth:`close`), or None
        self._scheduling = _as_batch()
        #: frames sent and not yet handed to the writer, by number: (slot, caption)
        self._sent: dict[int, tuple] = {}
        #: the slots of frames drawn before some frame sent earlier, by number
        self._drawn: dict[int, int] = {}
        self._next = self._due = 0  # the number of the next frame to send, and to hand to the writer
        self._opened = self._closed = False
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
            for child in self._children:
                self._send(child, "output", str(video._temp), video._encoder.proc.pid)

    def is_open(self) -> bool:
        return True

    def show(self, runner) -> None:
        slot = self._free_slot()
        child = self._pick()
        sim = runner.simulation
        system = sim.system
        if self._positions is None:
            self._positions = np.empty((system.n, 3), system.numpy_dtype)
        alive = system.spring_alive.to_numpy() if getattr(system, "tearing", False) else None
        number, self._next = self._next, self._next + 1
        self._sent[number] = (slot, self.video.caption_lines(sim))  # (first: a signal may come at any line)
        child.in_flight += 1
        x, t = system.read_positions(self._positions), float(system.time)
        for other in self._children:  # every child sees every state (see ViewerVideo.follow); one draws it
            if not other.done:
                self._send(other, "frame", number, slot if other is child else -1, x, t, alive)

    def diverged(self, runner, error) -> bool:
        return False

    def close(self, runner, completed: bool) -> None:
        """Finish (``completed``) or abandon the video; raise its error if it was to be finished."""
        if self._closed:
            return
        self._closed = True
        try:
            while completed and self._sent and self._error is None:  # the last frames
                if not self._take_in(CLOSE_TIMEOUT):
                    self._error = RuntimeError(f"the render processes drew nothing for {CLOSE_TIMEOUT:g} s")
                    break
        except BaseException as exc:
            self._error = self._error or exc
        self._sent.clear()  # (abandoned: what the children still draw is dropped)
        self._drawn.clear()
        for child in self._children:
            self._send(child, "close")
        while any(not child.done for child in self._children) and self._take_in(CLOSE_TIMEOUT):
            pass
        for child in self._children:
            child.process.join(CLOSE_TIMEOUT if child.done else 1.0)
            if child.process.is_alive():
                child.process.kill()
                child.process.join()
            child.connection.close()
        failed, self._error = self._error, None
        _restore_scheduling(self._scheduling)
        self._scheduling = None
        if self._opened:
            self.video.close(runner, completed and failed is None)  # raises the encoder's error
        if completed and failed is not None:
            raise failed

    # -- frames and messages ----------------------------------------------------------

    def _free_slot(self) -> int:
        """A slot for a child to draw into, taking in the pictures drawn meanwhile."""
        while True:
            while self._take_in(0.0):
                pass
            self._raise()
            if self._free:
                return self._free.pop()
            if not self._take_in(None):  # every slot is taken: wait for the next picture
                raise RuntimeError("the render processes have stopped")

    def _pick(self) -> _Child:
        """The child the next frame goes to: of those with their window open, the one with the fewest
        frames to draw (the first at a tie); the first child while none has."""
        ready = [child for child in self._children if child.ready and not child.done]
        return min(ready, key=lambda child: child.in_flight) if ready else self._children[0]

    def _send(self, child: _Child, *message) -> None:
        try:
            child.connection.send(message)
        except (BrokenPipeError, OSError):  # the child has gone: what it said is in the pipe
            if self._error is None and not self._closed:
                while not child.done and child.connection.poll(CLOSE_TIMEOUT):
                    self._receive(child)
                self._error = self._error or RuntimeError("a render process stopped unexpectedly")
                self._raise()

    def _take_in(self, timeout: float | None) -> bool:
        """Take the messages the children have sent, waiting up to ``timeout`` s (None: until one comes)
        for the first; whether there was any."""
        open_ = [child.connection for child in self._children if not child.done]
        if not open_:
            return False
        waiting = multiprocessing.connection.wait(open_, timeout)
        for child in self._children:
            if child.connection in waiting:
                self._receive(child)
        return bool(waiting)

    def _receive(self, child: _Child) -> None:
        """Take one message from ``child`` (waiting for it)."""
        try:
            message = child.connection.recv()
        except (EOFError, OSError):
            child.done = True
            if self._error is None:
                self._error = RuntimeError(f"a render process stopped unexpectedly "
                                           f"(exit status {child.process.exitcode})")
            self._sent.clear()
            self._drawn.clear()
            return
        kind = message[0]
        if kind == "drawn":
            child.in_flight -= 1
            number, slot = message[1], message[2]
            if number not in self._sent:  # a frame abandoned by close()
                return
            assert self._sent[number][0] == slot, "a picture comes back in the slot it was sent with"
            self._drawn[number] = slot
            self._hand_on()
        elif kind == "ready":
            child.ready = True
        elif kind == "error":
            if self._error is None:
                self._error = message[1]
                self._error.__notes__ = [f"in a render process:\n{message[2]}"]
            self._sent.clear()
            self._drawn.clear()
        elif kind == "closed":
            child.done = True

    def _hand_on(self) -> None:
        """The drawn frames that are due, upright and captioned, to the writer, in order."""
        while self._due in self._drawn:
            slot = self._drawn.pop(self._due)
            _, lines = self._sent.pop(self._due)
            self._due += 1
            try:
                frame = self.video.buffer()  # (waits while the writer's frames are all in flight)
                upright_into(self._slots[slot], frame)
            finally:
                self._free.append(slot)
            self.video.caption_into(frame, lines)
            self.video.submit(frame)

    def _raise(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise error
