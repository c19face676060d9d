"""What every ``cloth-sandbox`` command shares: exit codes, the default scene, argument types,
loading the scene with ``--set``/``--dt``/``--limit``, the frame-aligned dt, and :func:`run`, which
runs a parsed command and turns each kind of failure into its message and exit code.

:mod:`sandbox.cli` builds the parser and dispatches; the command modules (:mod:`sandbox.lectures.commands`,
:mod:`sandbox.plugin_commands`) and the batch runner (:mod:`sandbox.lectures.sweep`, which runs a
command per worker) import this module, never :mod:`sandbox.cli`, so imports run one way. Heavy
modules (Taichi, the simulation) are imported inside functions: ``cloth-sandbox --help`` and a
Ctrl-C during start-up must not wait for Taichi.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import traceback
from pathlib import Path

__all__ = ["EXIT_OK", "EXIT_INTERNAL", "EXIT_USAGE", "EXIT_DIVERGED", "EXIT_OUTPUT", "EXIT_PLUGIN",
           "EXIT_INTERRUPTED", "EXIT_TERMINATED", "EXIT_HANGUP", "EXIT_CODES", "default_scene", "size_arg",
           "positive_arg", "limit_arg", "limits_of", "load", "on_frames", "error", "plugin_exit", "run"]

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE, EXIT_DIVERGED, EXIT_OUTPUT, EXIT_PLUGIN = 0, 1, 2, 3, 4, 5
EXIT_INTERRUPTED, EXIT_TERMINATED, EXIT_HANGUP = 128 + signal.SIGINT, 128 + signal.SIGTERM, 128 + signal.SIGHUP
EXIT_CODES = ("0 ok, 1 internal error, 2 bad scene or usage, 3 the simulation diverged, 4 output/encoder/"
              "display/backend failure, 5 a plugin failed, 130 interrupted, 143 terminated, 129 hung up")


def default_scene() -> Path:
    """The built-in cape scene: ``scenes/cape.yaml`` in a source checkout, else the package's copy of it."""
    checkout = Path(__file__).resolve().parent.parent / "scenes" / "cape.yaml"
    return checkout if checkout.is_file() else Path(__file__).parent / "data" / "cape.yaml"


def size_arg(text: str) -> tuple[int, int]:
    try:
        w, h = (int(p) for p in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 1280x720, got '{text}'") from None
    if w < 16 or h < 16 or w > 8192 or h > 8192:
        raise argparse.ArgumentTypeError(f"the size must be between 16 and 8192 pixels per side, got {text}")
    return w, h


def positive_arg(kind, most: float = math.inf):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got '{text}'") from None
        if not (value > 0 and math.isfinite(value)):
            raise argparse.ArgumentTypeError(f"expected a positive number, got '{text}'")
        if value > most:
            raise argparse.ArgumentTypeError(f"expected at most {most:g}, got '{text}'")
        return value
    return parse


def limit_arg(text: str) -> str:
    from .limits import LIMITS

    try:
        LIMITS.with_text(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def limits_of(args):
    from .limits import LIMITS

    limits = LIMITS
    for text in getattr(args, "limits", []):
        limits = limits.with_text(text)
    return limits


def load(args):
    from .scene import load_scene

    overrides = list(args.overrides) + ([f"dt={args.dt!r}"] if args.dt is not None else [])
    if getattr(args, "trail", None):
        overrides.append(f"trail.particles=[{args.trail}]")
    return load_scene(args.scene or default_scene(), overrides, precision=args.precision, limits=limits_of(args))


def on_frames(args, scene):
    """The scene with a dt that puts frames at exactly k / fps, within the substeps limit.

    A dt that does not divide the frame would play the video (or the viewer) faster or slower than
    real time, so the step becomes the nearest that does (``round(1 / (fps dt))`` substeps per frame,
    or one step every ``round(fps dt)`` frames), and the change is said.
    """
    from .runner import frame_dt, substeps_per_frame
    from .scene import SceneError, SceneIssue

    fps, limits = args.fps, limits_of(args)
    dt = frame_dt(fps, scene.dt)
    substeps = substeps_per_frame(fps, dt)
    if substeps > limits.substeps_per_frame:
        raise SceneError([SceneIssue("dt", f"{scene.dt:g} s takes {substeps:,} substeps per frame at {fps:g} "
                                           f"fps, more than the limit of {limits.substeps_per_frame:,} (limit "
                                           "substeps_per_frame): use a larger dt (--dt) or raise the limit with "
                                           "--limit substeps_per_frame=N")])
    if not math.isclose(dt, scene.dt, rel_tol=1e-9):
        per = (f"{substeps} substeps per frame" if fps * dt < 1.5
               else f"one step every {round(fps * dt)} frames")
        print(f"cloth-sandbox: note: dt = {scene.dt:g} s is {1 / (fps * scene.dt):.3g} steps per frame at {fps:g} "
              f"fps; using dt = {dt:.6g} s ({per}) so that frames fall at exactly k / {fps:g} s and time runs at "
              f"its true speed (give a dt that divides 1/{fps:g} s to keep your own)", file=sys.stderr)
        scene = scene.model_copy(update={"dt": dt})
    return scene


def error(message: str) -> None:
    print(f"cloth-sandbox: error: {message}", file=sys.stderr)


def innermost(exc: BaseException) -> str:
    frames = list(traceback.walk_tb(exc.__traceback__))
    return f" ({frames[-1][0].f_code.co_filename}:{frames[-1][1]})" if frames else ""


def plugin_exit(exc) -> int:
    """5 for a plugin that was found and failed (or broke its contract), 2 for one not found."""
    from .plugin_checks import PluginFault

    return EXIT_PLUGIN if isinstance(exc, PluginFault) or exc.__cause__ is not None else EXIT_USAGE


def _plugin_note(integrator: str) -> str:
    """For a run that diverged: which plugin file was integrating, if not a built-in."""
    from .registry import INTEGRATORS

    origin = INTEGRATORS.origin(integrator)
    if origin.startswith("built-in"):
        return ""
    return (f" (the integrator is the plugin {origin}; 'cloth-sandbox check {integrator}' tests its order, "
            f"stability and finiteness)")


def run(args) -> int:
    from .plugin_checks import describe_failure
    from .plugins import PluginError
    from .runtime import BackendError
    from .scene import SceneError
    from .simulation import Diverged
    from .viewer.video import OutputError

    try:
        return args.func(args)
    except Exception as exc:  # a Signalled is a BaseException: it goes on to _main, after the clean-up
        if args.debug:
            traceback.print_exc()
        if isinstance(exc, SceneError):
            scene = getattr(args, "scene", None) or default_scene()
            error(f"the scene {scene} cannot be used:")
            for issue in exc.issues:
                print(f"  {issue}", file=sys.stderr)
            return EXIT_USAGE
        if isinstance(exc, PluginError):  # found but failing to load is the plugin's fault, not found is usage
            error(str(exc))
            return plugin_exit(exc)
        if isinstance(exc, Diverged):
            partial = args.kept() if hasattr(args, "kept") else "no video was written"
            error(f"{exc}{_plugin_note(exc.integrator)}. The render stopped; {partial}.")
            return EXIT_DIVERGED
        if isinstance(exc, (OutputError, BackendError)):
            error(str(exc))
            return EXIT_OUTPUT
        hint = "" if args.debug else "; run with --debug for the traceback"
        fault = describe_failure(exc, "a plugin failed")
        if fault is not None:
            error(f"{fault}{hint}")
            return EXIT_PLUGIN
        error(f"internal error: {type(exc).__name__}: {exc}{innermost(exc)}{hint}; please report it")
        return EXIT_INTERNAL
    except SystemExit as exc:  # sys.exit in a plugin's step ends only the plugin's part, with its place
        fault = describe_failure(exc, "a plugin failed")
        if fault is None:
            raise
        if args.debug:
            traceback.print_exc()
        error(str(fault))
        return EXIT_PLUGIN
