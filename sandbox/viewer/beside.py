"""The headless export's picture in a process of its own, beside the simulation.

Taichi's kernels, its compiler and GGUI's render and read-back each hold Python's
lock while they run, so in one process the simulation, the compile of its step and
the picture take turns on one core while the other waits (``cloth-sandbox render``
of the cape on the 2-core VM: a frame is 57 ms of GGUI and 6 of simulation, one
after the other, and the step's 1.5 s compile comes before the first frame). A
:class:`RenderProcess` runs the :class:`~sandbox.viewer.video.ViewerVideo` in a
child process instead: forked before the parent starts Taichi, it builds a mirror
:class:`~sandbox.Simulation` of the same scene (never stepped), opens the window and
the encoder while the parent builds and compiles its own, then draws each state the
parent sends (positions, time, torn springs) as the video always did. The parent
runs up to :data:`AHEAD` frames ahead.

Everything the video guarantees holds, because the child runs the video itself:
the output is checked before anything is simulated (by the parent, when it makes
the :class:`ViewerVideo`), an interrupted or failed render leaves no file, and the
video's errors reach the parent as the same exceptions, raised by the next frame or
by ``close``. The child ignores the terminal's signals: the parent, which gets them,
tells it to stop (or it stops by itself when the parent is gone). Used where ``fork``
is available and Taichi is not yet started in the process (the command line);
otherwise :func:`beside` returns the video itself.
"""

from __future__ import annotations

import multiprocessing
import signal
import traceback
import warnings

__all__ = ["RenderProcess", "beside", "AHEAD"]

#: frames the simulation may run ahead of the picture (each a copy of the positions in the pipe)
AHEAD = 4
#: seconds the parent waits for the child to finish its file after the last frame
CLOSE_TIMEOUT = 600.0


def beside(video, scene, precision: str = "f32"):
    """``video`` run by a :class:`RenderProcess` where one can start; else ``video`` itself."""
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
        self.integrator_name, self.dt = "", scene.dt  # the parent's, with each frame

    @property
    def time(self) -> float:
        return self.system.time


class _Mirror:
    """What the video reads of a runner: its simulation (here the child's picture of it)."""

    def __init__(self, simulation):
        self.simulation = simulation


def _serve(connection, parents_end, video, scene, precision) -> None:
    """The child: a picture of the scene, the video, and one frame for each state that comes."""
    parents_end.close()  # (inherited): the pipe ends, and the child stops, when the parent is gone
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, signal.SIG_IGN)  # the parent gets these and says what to do
    warnings.simplefilter("ignore")  # the parent's simulation says what there is to say about the scene

    def send(*message) -> None:
        try:
            connection.send(message)
        except (BrokenPipeError, OSError):  # the parent has gone: nobody to tell
            pass

    def failed(exc: BaseException) -> None:
        try:
            send("error", exc, traceback.format_exc())
        except Exception:  # an exception that cannot be pickled travels as its text
            send("error", RuntimeError(f"{type(exc).__name__}: {exc}"), traceback.format_exc())

    completed, mirror = False, None
    try:
        picture = _Picture(scene, precision)
        system, mirror = picture.system, _Mirror(picture)
        video.open(mirror)
        while True:
            try:
                message = connection.recv()
            except EOFError:  # the parent is gone: leave nothing behind
                break
            if message[0] == "close":
                completed = message[1]
                break
            _, x, time, alive, picture.integrator_name, picture.dt = message
            system.x.from_numpy(x)
            system.time = time
            if alive is not None:
                system.spring_alive.from_numpy(alive)
            video.show(mirror)
            send("shown", video.frames_written)
    except BaseException as exc:
        completed = False
        failed(exc)
    finally:
        if mirror is not None:
            try:
                video.close(mirror, completed)
            except BaseException as exc:
                failed(exc)
        send("closed", video.frames_written)


class RenderProcess:
    """A :class:`~sandbox.viewer.video.ViewerVideo` in a child process, fed the simulation's state.

    Start it before the parent's simulation is built (that is the time it saves); then use
    it as the runner's backend. ``frames_written`` and ``kept()`` are the video's, as the
    child reports them.

    Args:
        video: the (unopened) video; its output has been checked.
        scene: the scene the parent simulates (the mirror's).
        precision: the parent's simulation's.
    """

    def __init__(self, video, scene, precision: str = "f32"):
        self.video = video
        context = multiprocessing.get_context("fork")
        self._connection, theirs = context.Pipe()
        self._process = context.Process(target=_serve, args=(theirs, self._connection, video, scene, precision),
                                        name="cloth-sandbox render", daemon=True)
        self._process.start()
        theirs.close()
        self._ahead = 0
        self._closed = False
        self._error: BaseException | None = None

    # -- what the command line reads --------------------------------------------------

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
        pass  # the child opened the window and the encoder while the parent built the simulation

    def is_open(self) -> bool:
        return True

    def show(self, runner) -> None:
        self._raise()
        while self._connection.poll() or self._ahead >= AHEAD:
            self._receive()
            self._raise()
        sim = runner.simulation
        system = sim.system
        alive = system.spring_alive.to_numpy() if getattr(system, "tearing", False) else None
        try:
            self._connection.send(("frame", system.x.to_numpy(), float(system.time), alive,
                                   sim.integrator_name, float(sim.dt)))
        except (BrokenPipeError, OSError):
            self._receive_all()
            self._raise()
            raise RuntimeError("the render process stopped unexpectedly") from None
        self._ahead += 1

    def diverged(self, runner, error) -> bool:
        return False

    def close(self, runner, completed: bool) -> None:
        """Finish (``completed``) or abandon the video; raise its error if it was to be finished."""
        if self._closed:
            return
        self._closed = True
        try:
            self._connection.send(("close", bool(completed)))
        except (BrokenPipeError, OSError):
            pass
        self._receive_all()
        self._process.join(5.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()
        self._connection.close()
        if completed:
            self._raise()

    # -- messages ---------------------------------------------------------------------

    def _receive(self) -> bool:
        """Take one message from the child (waiting for it); False once the child is gone."""
        try:
            message = self._connection.recv()
        except (EOFError, OSError):
            if self._error is None and not self._closed:
                self._error = RuntimeError(f"the render process stopped unexpectedly "
                                           f"(exit status {self._process.exitcode})")
            return False
        kind = message[0]
        if kind in ("shown", "closed"):
            self.video._written = message[1]  # what frames_written and kept() report
            self._ahead = max(0, self._ahead - 1) if kind == "shown" else 0
        elif kind == "error" and self._error is None:
            self._error = message[1]
            self._error.__notes__ = [f"in the render process:\n{message[2]}"]
        return kind != "closed"

    def _receive_all(self) -> None:
        """Take the child's messages up to its last ("closed") or its end."""
        while self._connection.poll(CLOSE_TIMEOUT) and self._receive():
            pass

    def _raise(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise error
