"""The ``cloth-sandbox`` command line: view, render, validate, schema, plugins, and the lecture tools.

Exit codes (also in the README): 0 success, 1 an internal error (a bug),
2 a bad scene or usage (a limit exceeded included), 3 the simulation
diverged, 4 an output, encoder, display or backend failure, 5 a plugin
failed (raised while loading or running), 130 interrupted (SIGINT), 143
terminated (SIGTERM), 129 hung up (SIGHUP). A signal ends the run with the
same clean-up. No input and no signal gives a traceback unless ``--debug``.
"""

import argparse
import gc
import os
import signal
import sys
import traceback
import warnings
from pathlib import Path

from .commandline import (EXIT_CODES, EXIT_HANGUP, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_OK,  # noqa: F401
                          EXIT_OUTPUT, EXIT_PLUGIN, EXIT_TERMINATED, EXIT_USAGE, EXIT_DIVERGED, default_scene, error,
                          limit_arg, limits_of, load, on_frames, plugin_exit, positive_arg, run, size_arg)

__all__ = ["main", "build_parser", "default_scene", "EXIT_OK", "EXIT_INTERNAL", "EXIT_USAGE", "EXIT_DIVERGED",
           "EXIT_OUTPUT", "EXIT_PLUGIN", "EXIT_INTERRUPTED", "EXIT_TERMINATED", "EXIT_HANGUP"]


def build_parser() -> argparse.ArgumentParser:
    from .runtime import ARCHS, PRECISIONS

    parser = argparse.ArgumentParser(
        prog="cloth-sandbox",
        description="A Taichi mass-spring cloth sandbox with plugin integrators. One scene file drives "
                    "the interactive viewer and the headless video export.",
        epilog=f"Exit codes: {EXIT_CODES}.")
    parser.add_argument("--version", action="version", version="cloth-sandbox 0.1.0")
    parser.add_argument("--debug", action="store_true", help="print the traceback of any error")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    debugging = argparse.ArgumentParser(add_help=False)  # --debug after the command as well
    debugging.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                           help="print the traceback of any error")
    overrides = argparse.ArgumentParser(add_help=False, parents=[debugging])
    overrides.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                           help="override a scene value before validation, e.g. --set dt=0.0005 or "
                                "--set bodies.0.springs.structural.ks=800 (repeatable; values are YAML)")
    overrides.add_argument("--limit", dest="limits", action="append", default=[], type=limit_arg,
                           metavar="NAME=VALUE",
                           help="raise a resource limit: scene_bytes (16M), nesting (64), alias_values "
                                "(100000), memory (default: what is available), substeps_per_frame (10000)")
    running = argparse.ArgumentParser(add_help=False)
    running.add_argument("scene", nargs="?", type=Path,
                         help="scene file (YAML); default: the built-in cape scene")
    running.add_argument("--integrator", metavar="NAME",
                         help="integrator id, 'module:Class' or './file.py:Class' (see 'plugins')")
    running.add_argument("--dt", type=positive_arg(float), metavar="DT", help="time step [s] instead of the scene's")
    running.add_argument("--arch", choices=ARCHS, default="cpu",
                         help="Taichi backend for the simulation (default: cpu; gpu picks CUDA, Vulkan or "
                              "Metal and falls back to the CPU)")
    running.add_argument("--precision", choices=PRECISIONS, default="f32", help="float precision (default f32)")
    running.add_argument("--trail", metavar="P,...", help="draw the recent path of these particles (global "
                                                         "indices; the scene's trail: key, e.g. --trail 1)")

    view = sub.add_parser("view", parents=[running, overrides], help="open the interactive viewer",
                          description="Open the interactive GGUI viewer (needs a display and a Vulkan driver). "
                                      "Left drag grabs the cloth, right drag orbits, space pauses, r resets, "
                                      "i switches the integrator, p pins; the panel lists every control.")
    view.add_argument("--size", type=size_arg, default=(1280, 720), metavar="WxH", help="window size (1280x720)")
    view.add_argument("--fps", type=positive_arg(float, most=1000), default=None,
                      help="display frames per second, fixed, each of 1 / N s of simulated time (default: as many "
                           "as the display draws, up to 60, each advancing the wall-clock time since the last)")
    view.add_argument("--paused", action="store_true", help="start paused")
    view.add_argument("--state-dump", type=Path, metavar="FILE",
                      help="write the viewer's state as JSON here on exit and on SIGUSR1 (for scripts/tests)")
    view.add_argument("--screenshot", type=Path, metavar="FILE.png", help="save the last frame as PNG on exit")
    view.add_argument("--quit-after", type=positive_arg(float), metavar="SECONDS",
                      help="close once the simulated time reaches SECONDS")
    from .lectures.commands import integrator_list

    view.add_argument("--integrators", type=integrator_list, metavar="A,B,...",
                      help="one copy of the scene per integrator, side by side in one window with one pause, "
                           "step and reset (compare's tiles; needs Python's tkinter)")
    view.set_defaults(func=_view)

    render = sub.add_parser("render", parents=[running, overrides], help="render a video headless",
                            description="Render a scene headless to an H.264 MP4 (yuv420p, plays in browsers "
                                        "and presentation software). Without a scene: the built-in cape to "
                                        "cape.mp4.")
    render.add_argument("-o", "--output", type=Path, metavar="OUT.mp4",
                        help="output file (default: the scene file's name with .mp4, in the current folder)")
    render.add_argument("--duration", type=positive_arg(float), default=6.0, metavar="S",
                        help="simulated seconds to render (6)")
    render.add_argument("--fps", type=positive_arg(float, most=1000), default=30.0, metavar="N",
                        help="frames per second (30)")
    render.add_argument("--size", type=size_arg, default=(1280, 720), metavar="WxH",
                        help="video size, rounded down to even numbers (1280x720)")
    render.add_argument("--quiet", action="store_true", help="no progress bar")
    render.add_argument("--no-caption", dest="caption", action="store_false",
                        help="leave out the caption (scene, integrator, dt, time)")
    render.add_argument("--frames", type=Path, metavar="DIR", help="write PNG frames to DIR instead of a video")
    render.add_argument("--overwrite", action="store_true",
                        help="with --frames: use DIR even if it is not empty (its old frame_*.png are removed)")
    render.add_argument("--render-processes", type=positive_arg(int, most=16), metavar="N",
                        help="processes that draw the frames (default: 2 for frames of 640x360 or more on 4 or more "
                             "CPUs, else 1)")
    render.add_argument("--follow-symlinks", action="store_true",
                        help="write to the target of an output (or --frames DIR) that is a symbolic link")
    render.add_argument("more_scenes", nargs="*", type=Path, metavar="SCENE ...",
                        help="more scene files: one video each (a batch run, see --sweep)")
    from .lectures.commands import add_batch_options  # --sweep, --jobs, --ray: sandbox/lectures/sweep.py
    add_batch_options(render)
    render.set_defaults(func=_render)

    validate = sub.add_parser("validate", parents=[overrides], help="check scene files",
                              description="Check scene files and print every problem with its position; "
                                          "exit 2 if any scene has one.")
    validate.add_argument("scenes", nargs="+", type=Path, metavar="SCENE")
    validate.add_argument("--precision", choices=PRECISIONS, default="f32",
                          help="check that every value fits this float precision (default f32)")
    validate.set_defaults(func=_validate)

    schema = sub.add_parser("schema", parents=[debugging], help="print the scene file JSON Schema",
                            description="Print the JSON Schema (draft 2020-12) of scene files, for editor "
                                        "completion and checks; docs/scenes.md is the same schema as a table.")
    schema.set_defaults(func=_schema)

    plugins = sub.add_parser("plugins", parents=[debugging], help="list integrators and constraints",
                             description="List the available integrators and constraints, with a one-line "
                                         "description and where each comes from.")
    plugins.set_defaults(func=_plugins)

    from .lectures.commands import add_commands  # stability, energy, ...: sandbox/lectures/
    add_commands(sub, overrides, positive_arg)
    from . import plugin_commands  # check, new: sandbox/plugin_commands.py
    plugin_commands.add_commands(sub, debugging)
    return parser


# --------------------------------------------------------------------------- commands


def _simulation(args, scene):
    from .simulation import Simulation

    return Simulation(scene, arch=args.arch, precision=args.precision, integrator=args.integrator)


def _view(args) -> int:
    from .runner import Runner
    from .viewer.window import ViewerWindow, check_display

    adaptive = args.fps is None  # without --fps, frames follow the wall clock (see sandbox.runner)
    args.fps = 60.0 if adaptive else args.fps
    if args.integrators:  # tiles side by side: sandbox/lectures/compare_view.py
        from .lectures.commands import view_integrators

        args.fps = 30.0 if adaptive else args.fps  # four tiles drawn off-screen: 30 frames a second at most
        return view_integrators(args)
    scene = on_frames(args, load(args))
    for option, path in (("--state-dump", args.state_dump), ("--screenshot", args.screenshot)):
        folder = path.parent if path is not None else None
        if folder is not None and not (folder.is_dir() and os.access(folder, os.W_OK)):
            from .viewer.video import OutputError
            raise OutputError(f"{option} {path}: the folder {folder} does not exist or is not writable")
    check_display()  # before compiling anything
    sim = _simulation(args, scene)
    window = ViewerWindow(size=args.size, fps=args.fps, state_dump=args.state_dump, screenshot=args.screenshot,
                          quit_after=args.quit_after, paused=args.paused)
    Runner(sim, window, fps=args.fps, adaptive=adaptive).run()
    return EXIT_OK


def _render(args) -> int:
    from .lectures.commands import render_batch
    from .runner import Runner
    from .viewer.beside import beside
    from .viewer.video import ViewerVideo

    if args.more_scenes or args.sweep:  # several videos: sandbox/lectures/sweep.py
        return render_batch(args)
    scene = on_frames(args, load(args))
    output = args.output or Path(f"{args.scene.stem if args.scene else 'cape'}.mp4")  # the file's name, not the title
    frames = max(1, round(args.duration * args.fps))
    # checks the output before anything is built or simulated
    video = ViewerVideo(output, size=args.size, fps=args.fps, total_frames=frames, caption=args.caption,
                        quiet=args.quiet, frames_dir=args.frames, follow_symlinks=args.follow_symlinks,
                        overwrite=args.overwrite)
    args.kept = video.kept  # what an unfinished render leaves behind, for main's message
    # the picture in a process of its own, started first: it opens the window and the encoder while
    # this one builds and compiles the simulation (sandbox/viewer/beside.py)
    backend = beside(video, scene, args.precision, args.render_processes)
    try:
        sim = _simulation(args, scene)
    except BaseException:
        backend.close(None, False)
        raise
    Runner(sim, backend, fps=args.fps, frames=frames).run()
    w, h = video.size
    where = f"{video.frames_written} PNG frames to {args.frames}" if args.frames else f"{output}"
    print(f"wrote {where} ({video.frames_written} frames, {w}x{h}, {frames / args.fps:g} s at {args.fps:g} fps)")
    return EXIT_OK


def _validate(args) -> int:
    from .plugin_commands import try_plugins
    from .plugins import PluginError
    from .scene import SceneError, load_scene

    status, limits = EXIT_OK, limits_of(args)
    for path in args.scenes:  # every file is checked, whatever an earlier one did
        try:
            scene = load_scene(path, args.overrides, precision=args.precision, limits=limits)
            problems = try_plugins(scene, args.precision)  # each plugin it names runs a few steps
        except SceneError as exc:
            status = max(status, EXIT_USAGE)
            for issue in exc.issues:
                print(issue if issue.file else f"{path}: {issue}")
        except PluginError as exc:
            status = max(status, plugin_exit(exc))
            print(f"{path}: {exc}")
        else:
            for problem in problems:
                print(f"{path}: {problem}")
            status = max(status, EXIT_PLUGIN if problems else EXIT_OK)
            if not problems:
                print(f"{path}: ok")
    return status


def _schema(args) -> int:
    import json

    from .schema_docs import scene_schema

    print(json.dumps(scene_schema(), indent=2))
    return EXIT_OK


def _plugins(args) -> int:
    import sandbox

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        groups = [("integrators", sandbox.integrator_plugins()), ("constraints", sandbox.constraint_plugins())]
    for title, infos in groups:
        print(f"{title}:")
        if not infos:
            print("  (none)")
        width = max((len(i.name) for i in infos), default=0)
        for info in infos:
            print(f"  {info.name:<{width}}  {info.description}  [{info.origin}: {info.target}]")
    for warning in caught:
        print(f"warning: {warning.message}", file=sys.stderr)
    return EXIT_OK


# --------------------------------------------------------------------------- entry point


class Signalled(KeyboardInterrupt):
    """A SIGINT, SIGTERM or SIGHUP, raised where the program is so that every clean-up runs."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


_SIGNALS = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated", signal.SIGHUP: "hung up"}


def _raise_signal(signum, frame):
    raise Signalled(signum)


def _catch_signals() -> dict:
    """Make SIGINT, SIGTERM and SIGHUP raise :class:`Signalled`; returns the handlers to put back."""
    previous = {}
    for signum in _SIGNALS:
        try:
            if signal.getsignal(signum) is not signal.SIG_IGN:  # nohup, or a background job: keep ignoring
                previous[signum] = signal.signal(signum, _raise_signal)
        except (ValueError, OSError):  # not the main thread
            pass
    return previous


def entry() -> int:
    """The ``cloth-sandbox`` command (and ``python -m sandbox``): :func:`main` in a process that ends
    with it.

    What is made before and during start-up (the modules, Taichi's and pydantic's tables, about
    65,000 objects) lives until the process ends, so it is taken out of Python's cycle collector
    (``gc.freeze``): a full collection then walks only what came later instead of all of it (36-44
    ms a collection on the 2-core VM; a command makes a few, in its compiles), and the process's
    finalisation, which collects again as it clears the modules, ends sooner: 0.05 s against 0.28
    after ``cloth-sandbox render`` of the cape. Objects still die by their reference counts; only a
    reference cycle made before the freeze is never collected, and so it is done here, for a
    process that ends when :func:`main` returns, and not in :func:`main`, which the tests call
    again and again in one process. Taichi's program, which writes the offline cache of kernels as
    Python collects it, is among those cycles: it is ended first (:func:`sandbox.runtime.finish`).
    """
    gc.freeze()
    try:
        return main()
    finally:
        from . import runtime

        runtime.finish()
        gc.freeze()


def main(argv=None) -> int:
    """Run the command line; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    previous = _catch_signals()
    try:
        return _main(argv)
    except Signalled as exc:  # during start-up or a message; the command's own clean-up has run
        if "--debug" in argv:
            traceback.print_exc()
        error(_SIGNALS[exc.signum])
        return 128 + exc.signum
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _main(argv) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a usage error (argparse printed it)
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    try:
        return run(args)
    except Signalled as exc:
        if args.debug:
            traceback.print_exc()
        kept = args.kept() if hasattr(args, "kept") else "no video was written"
        error(_SIGNALS[exc.signum] + (f"; {kept}" if args.command == "render" else ""))
        return 128 + exc.signum


if __name__ == "__main__":
    sys.exit(main())
