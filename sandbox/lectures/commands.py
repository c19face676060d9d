"""The lecture commands of ``cloth-sandbox``: ``stability``, ``energy``, ``compare``, ``residual``,
``export``, and
the batch runs (several scenes, ``--sweep``, ``--jobs``, ``--ray``) of those and of ``render``.
(Over 400 lines: each command's arguments and its runner, side by side; the work is in the
modules beside this one.)

:func:`add_commands` adds them to the main parser; each returns an exit code of
:mod:`sandbox.commandline` and raises what :func:`sandbox.commandline.run` turns into the documented codes.
"""

import argparse
import sys
from pathlib import Path

from ..commandline import EXIT_OK, default_scene, limits_of, load, on_frames, size_arg

__all__ = ["add_commands", "add_batch_options", "integrator_list", "run_batch", "render_batch", "view_integrators"]


def integrator_list(text: str) -> str:
    # syntax only: the registry (and Taichi) is not imported while parsing; names resolve at run time
    names = [part.strip() for part in text.split(",")]
    if any(not name for name in names):
        raise argparse.ArgumentTypeError(f"expected comma-separated integrator ids such as "
                                         f"explicit_euler,symplectic_euler,rk4; got '{text}'")
    return text


def add_batch_options(parser) -> None:
    """``--sweep``, ``--jobs``, ``--ray``: for the lecture commands and ``render``."""
    batch = parser.add_argument_group("sweeps and batch runs")
    batch.add_argument("--sweep", action="append", default=[], metavar="KEY=V1,V2,...",
                       help="run once per value (YAML values, as --set), e.g. --sweep dt=1e-3,2e-3 or "
                            "--sweep bodies.0.springs.structural.ks=500,1000; several multiply; the "
                            "outputs get the value in their names")
    batch.add_argument("--jobs", type=int, default=None, metavar="N",
                       help="worker processes for several runs (default: the cores; 1: one after another)")
    batch.add_argument("--ray", metavar="auto|ADDRESS",
                       help="send the runs to a Ray cluster instead (pip install 'cloth-sandbox[ray]')")


def add_commands(sub, overrides, positive) -> None:
    """Add the lecture commands to ``sub`` (the main parser's subparsers).

    Args:
        overrides: the parent parser with ``--set``, ``--limit`` and ``--debug``.
        positive: :func:`sandbox.cli._positive`, the positive-number argument type.
    """
    from ..runtime import ARCHS, PRECISIONS

    lecture = argparse.ArgumentParser(add_help=False)
    lecture.add_argument("scenes", nargs="*", type=Path, metavar="SCENE",
                         help="scene files (YAML); default: the built-in cape scene")
    lecture.add_argument("--integrators", type=integrator_list, metavar="A,B,...",
                         help="comma-separated integrator ids (default: every registered integrator)")
    lecture.add_argument("--dt", type=positive(float), metavar="DT", help="time step [s] instead of the scene's")
    lecture.add_argument("--arch", choices=ARCHS, default="cpu", help="Taichi backend (default: cpu)")
    lecture.add_argument("--trail", metavar="P,...", help="compare: draw the recent path of these particles "
                                                          "(the scene's trail: key, e.g. --trail 1)")
    add_batch_options(lecture)
    single = argparse.ArgumentParser(add_help=False)  # one scene, one integrator
    single.add_argument("scene", nargs="?", type=Path, help="scene file (YAML); default: the built-in cape")
    single.add_argument("--integrator", metavar="NAME", help="integrator id instead of the scene's")
    single.add_argument("--dt", type=positive(float), metavar="DT", help="time step [s] instead of the scene's")
    single.add_argument("--arch", choices=ARCHS, default="cpu", help="Taichi backend (default: cpu)")

    stability = sub.add_parser(
        "stability", parents=[lecture, overrides], help="the largest stable dt of each integrator",
        description="Find the largest stable time step of each integrator by bisection: the state stays "
                    "finite and the energy bounded over the duration. An integrator whose largest "
                    "surviving step shrinks as the run gets longer is reported unstable at every dt, "
                    "with its energy growth per step at the scene's dt.")
    stability.add_argument("--duration", type=positive(float), default=20.0, metavar="S",
                           help="simulated seconds a stable step must survive (20)")
    stability.add_argument("--precision", choices=PRECISIONS, default="f64",
                           help="float precision (default f64: growth factors near 1 need it)")
    stability.add_argument("--rel-tol", type=positive(float, most=0.5), default=1e-3, metavar="R",
                           help="relative width of the final bracket (1e-3)")
    stability.add_argument("--csv", type=Path, metavar="FILE.csv", help="also write the table as CSV")
    stability.set_defaults(func=_stability)

    energy = sub.add_parser(
        "energy", parents=[lecture, overrides], help="energy over time per integrator (plot, CSV)",
        description="Run the scene once per integrator (same dt, same start) and plot kinetic, "
                    "gravitational, spring and total energy over time, with the energy dampers and drag "
                    "removed, accumulated: total + dissipated stays constant to the integrator's accuracy. "
                    "The plot needs matplotlib: pip install 'cloth-sandbox[plots]'.")
    _plot_outputs(energy, "energy.png", "one row per sample: integrator, dt, time and every term")
    energy.add_argument("--duration", type=positive(float), default=6.0, metavar="S",
                        help="simulated seconds (6)")
    energy.add_argument("--samples", type=positive(int), default=400, metavar="N",
                        help="samples per integrator (400)")
    energy.add_argument("--precision", choices=PRECISIONS, default="f64", help="float precision (default f64)")
    _add_substeps_and_iterations(energy, positive, "relaxation passes per step instead of the scene's (with "
                                 "--substeps: N substeps x M iterations against 1 x N M at the same passes)")
    energy.set_defaults(func=_energy)


    compare = sub.add_parser(
        "compare", parents=[lecture, overrides], help="integrators side by side in one video",
        description="Run the scene once per integrator (same dt, same start) and render them as a labelled "
                    "grid in one MP4, one camera for all, each tile with a live strip of its total energy. "
                    "A copy that diverges freezes in its tile with 'diverged at t = ... s' while the others "
                    "go on.")
    compare.add_argument("-o", "--output", type=Path, metavar="OUT.mp4",
                         help="output file (default: the scene file's name with _compare.mp4)")
    compare.add_argument("--duration", type=positive(float), default=6.0, metavar="S",
                         help="simulated seconds (6)")
    compare.add_argument("--fps", type=positive(float, most=1000), default=30.0, metavar="N",
                         help="frames per second (30)")
    compare.add_argument("--size", type=size_arg, default=(1280, 720), metavar="WxH",
                         help="video size; the tiles are the largest even ones that fit (1280x720)")
    compare.add_argument("--precision", choices=PRECISIONS, default="f32", help="float precision (default f32)")
    compare.add_argument("--quiet", action="store_true", help="no progress bar")
    compare.add_argument("--follow-symlinks", action="store_true",
                         help="write to the target of an output that is a symbolic link")
    compare.set_defaults(func=_compare)

    residual = sub.add_parser(
        "residual", parents=[single, overrides], help="relaxation residual: Gauss-Seidel vs Jacobi",
        description="Plot the constraint residual (the largest violation) against the relaxation passes of "
                    "one step, from the scene's state at --at, and over time for the scene's pass count; "
                    "Gauss-Seidel and Jacobi side by side. Needs matplotlib for the plot: "
                    "pip install 'cloth-sandbox[plots]'.")
    _plot_outputs(residual, "residual.png", "the numbers: method, kind, x, residual")
    residual.add_argument("--at", type=positive(float), default=1.0, metavar="T",
                          help="the state of the passes curve: the scene after T seconds (1)")
    residual.add_argument("--max-iterations", type=positive(int), default=40, metavar="K",
                          help="passes of the passes curve: 0..K (40)")
    residual.add_argument("--duration", type=positive(float), default=3.0, metavar="S",
                          help="simulated seconds of the curve over time (3)")
    residual.add_argument("--precision", choices=PRECISIONS, default="f32", help="float precision (default f32)")
    _add_substeps_and_iterations(residual, positive, "relaxation passes per step of the curve over time "
                                 "instead of the scene's")
    residual.set_defaults(func=_residual)

    export = sub.add_parser(
        "export", parents=[single, overrides], help="write the simulated mesh per frame (OBJ, USD)",
        description="Simulate a scene and write its meshes for a renderer elsewhere: --format obj writes "
                    "one OBJ per frame into a folder (normals, UVs for the checker, springs of particle "
                    "bodies as lines), --format usd one USD file with a time sample per frame (needs "
                    "usd-core: pip install 'cloth-sandbox[usd]').")
    export.add_argument("-o", "--output", type=Path, metavar="DIR|FILE.usd",
                        help="obj: a new or empty folder (default: the scene's name); usd: the file "
                             "(default: the scene's name with .usd)")
    export.add_argument("--format", choices=("obj", "usd"), default="obj", help="obj (default) or usd")
    export.add_argument("--duration", type=positive(float), default=6.0, metavar="S", help="simulated seconds (6)")
    export.add_argument("--fps", type=positive(float, most=1000), default=30.0, metavar="N",
                        help="frames per second (30)")
    export.add_argument("--precision", choices=PRECISIONS, default="f32", help="float precision (default f32)")
    export.add_argument("--overwrite", action="store_true",
                        help="obj: use a folder that is not empty (its frame_*.obj are replaced)")
    export.set_defaults(func=_export)


def _plot_outputs(parser, default: str, csv_help: str) -> None:
    parser.add_argument("-o", "--output", type=Path, metavar="OUT.png",
                        help=f"the plot (default: {default}, or none when only --csv is given)")
    parser.add_argument("--csv", type=Path, metavar="FILE.csv", help=csv_help)


def _plot_target(args, default: str, what: str) -> Path | None:
    """The plot's path (``default`` unless only ``--csv`` is given), matplotlib and both outputs checked."""
    from ..viewer.video import check_output
    from .common import require

    output = args.output if args.output is not None or args.csv is not None else Path(default)
    if output is not None:
        require("matplotlib", "plots", what)  # before anything runs
    for target in (output, args.csv):
        if target is not None:
            check_output(target)
    return output


def _scenes(args):
    """``(path, scene)`` for each scene argument (the cape without one), with ``--set`` and ``--dt``."""

    for path in args.scenes or [default_scene()]:
        args.scene = path  # the scene commandline.run names in a SceneError
        yield path, load(args)


def _stability(args) -> int:
    from ..simulation import Simulation
    from ..viewer.video import check_output
    from .common import integrator_names
    from .stability import find_stable_dt, table

    if _is_batch(args):
        return run_batch(args, {"csv": lambda v: args.csv})
    names = integrator_names(args.integrators)
    csv_path = check_output(args.csv) if args.csv else None
    rows = []
    for path, scene in _scenes(args):
        results = []
        for name in names:
            if sys.stderr.isatty():
                print(f"stability: {scene.name}, {name} ...", file=sys.stderr, flush=True)
            sim = Simulation(scene, arch=args.arch, precision=args.precision, integrator=name)
            results.append(find_stable_dt(sim, args.duration, rel_tol=args.rel_tol))
        print(table(results, f"{scene.name} ({path}): over {args.duration:g} s, scene dt = {scene.dt:g} s, "
                             f"{args.precision}"))
        rows += [(str(path), r) for r in results]
    if csv_path is not None:
        _write_stability_csv(csv_path, rows)
        print(f"wrote {csv_path}")
    return EXIT_OK


def _write_stability_csv(path: Path, rows) -> None:
    import csv

    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["scene", "integrator", "largest_stable_dt_s", "unstable_at_every_dt", "scene_dt_s",
                      "energy_growth_per_step", "duration_s", "trials", "bounded"])
        for scene, r in rows:
            out.writerow([scene, r.integrator, "" if r.dt is None else repr(r.dt), int(r.dt is None),
                          repr(r.scene_dt), repr(r.growth), repr(r.duration), r.trials, int(r.bounded)])


def _energy(args) -> int:
    from ..simulation import Simulation
    from .common import DEFAULT_COMPARISON, integrator_names
    from .energy import plot, record_energy, write_csv

    output = _plot_target(args, "energy.png", "the energy plot")
    if _is_batch(args):
        return run_batch(args, {"output": lambda v: output, "csv": lambda v: args.csv})
    names = integrator_names(args.integrators, DEFAULT_COMPARISON)
    for path, scene in _scenes(args):
        series = []
        for name in names:
            sim = Simulation(scene, arch=args.arch, precision=args.precision, integrator=name)
            _substeps_and_iterations(sim, args)
            series.append(record_energy(sim, args.duration, args.samples))
            s = series[-1]
            end = f"diverged at t = {s.diverged:.4g} s" if s.diverged is not None else f"{args.duration:g} s"
            print(f"{scene.name}: {name:<18} {end:<24} total + dissipated drifted by {s.budget_drift():.3g} J")
        plot_path, csv_path = (_per_scene(t, path, args) for t in (output, args.csv))
        if plot_path is not None:
            passes = f", {sim.solver.iterations} iterations" if sim.solver else ""
            plot(plot_path, series, f"{scene.name}: energy, dt = {sim.dt:g} s{passes}")
            print(f"wrote {plot_path}")
        if csv_path is not None:
            write_csv(csv_path, series)
            print(f"wrote {csv_path}")
    return EXIT_OK


def _add_substeps_and_iterations(parser, positive, iterations_help: str) -> None:
    parser.add_argument("--substeps", type=positive(int), default=1, metavar="N",
                        help="split every step of dt into N steps of dt / N ('small steps'; default 1)")
    parser.add_argument("--iterations", type=positive(int), metavar="M", help=iterations_help)


def _substeps_and_iterations(sim, args) -> None:
    """``--substeps N``: steps of dt / N; ``--iterations M``: relaxation passes a step."""
    sim.dt = sim.dt / args.substeps
    if args.iterations is not None:
        sim.solver.iterations = args.iterations


def _per_scene(target, path, args):
    """The output for this scene: ``target`` itself for one scene, else ``target`` with the scene's stem."""
    if target is None or len(args.scenes) <= 1:
        return target
    return target.with_name(f"{target.stem}_{Path(path).stem}{target.suffix}")


def _export(args) -> int:
    from ..runner import substeps_per_frame
    from ..simulation import Simulation
    from ..viewer.video import check_frames_dir, check_output
    from .export_mesh import FORMATS, mesh_parts

    writer_class = FORMATS[args.format]
    stem = (args.scene or default_scene()).stem
    if args.format == "obj":
        target = check_frames_dir(args.output or Path(stem), overwrite=args.overwrite)
    else:
        from .common import require

        require("pxr", "usd", "USD export")  # before anything is simulated
        target = check_output(args.output or Path(stem + writer_class.suffix))
    scene = on_frames(args, load(args))
    sim = Simulation(scene, arch=args.arch, precision=args.precision, integrator=args.integrator)
    writer = writer_class(target, mesh_parts(sim.system), args.fps, overwrite=args.overwrite)
    args.kept = lambda: f"{writer.written} frames were written ({args.format})"  # for a divergence
    frames = max(1, round(args.duration * args.fps))
    for k in range(frames):
        writer.frame(k, sim.time, sim.positions())
        if k + 1 < frames:
            sim.step(substeps_per_frame(args.fps, sim.dt, k + 1))
            sim.check_divergence()
    print(f"wrote {writer.close()} ({frames} frames, {frames / args.fps:g} s at {args.fps:g} fps)")
    return EXIT_OK


def _compare(args) -> int:
    from ..runner import substeps_per_frame
    from ..simulation import Simulation
    from ..viewer.video import ViewerVideo
    from .common import DEFAULT_COMPARISON, integrator_names
    from .compare import CompareGrid, grid_layout

    if _is_batch(args):
        return run_batch(args, {"output": lambda v: args.output or Path(f"{v.scene.stem}_compare.mp4")})
    names = integrator_names(args.integrators, DEFAULT_COMPARISON)
    columns, rows, tile = grid_layout(len(names), args.size)
    frames = max(1, round(args.duration * args.fps))
    for path, scene in _scenes(args):
        output = _per_scene(args.output, path, args) or Path(f"{Path(path).stem}_compare.mp4")
        # checks the output before anything is built or simulated
        video = ViewerVideo(output, size=(columns * tile[0], rows * tile[1]), fps=args.fps, total_frames=frames,
                            caption=False, quiet=args.quiet, follow_symlinks=args.follow_symlinks)
        args.kept = video.kept
        scene = on_frames(args, scene)
        sims = [Simulation(scene, arch=args.arch, precision=args.precision, integrator=name) for name in names]
        grid = CompareGrid(sims, args.size, frames / args.fps)
        completed = False
        try:
            grid.open()
            video.open_output()
            for k in range(frames):
                video.write(grid.render())
                if k + 1 < frames:
                    grid.advance(substeps_per_frame(args.fps, scene.dt, k + 1))
            completed = True
        finally:
            video.close(None, completed)
            grid.close()
        w, h = video.size
        print(f"wrote {output} ({video.frames_written} frames, {w}x{h}, {columns}x{rows} tiles: "
              f"{', '.join(names)})")
        for name, time in grid.diverged:
            print(f"  {name} diverged at t = {time:.4g} s (frozen in its tile)")
    return EXIT_OK


# --------------------------------------------------------------------------- batch runs


def _is_batch(args) -> bool:
    scenes = list(getattr(args, "scenes", [])) + list(getattr(args, "more_scenes", []))
    return bool(args.sweep) or len(scenes) > 1


def run_batch(args, outputs: dict) -> int:
    """Run ``args``' command once per variant (scenes x sweeps), in parallel; print what each gave.

    Args:
        outputs: attribute of ``args`` → a function of the variant giving the base path of that
            output (None: not written); several variants put their label into the name.
    """
    from ..scene import SceneError, SceneIssue
    from ..viewer.video import check_output
    from .sweep import output_for, run_variants, variants

    if args.jobs is not None and args.jobs < 1:
        raise SceneError([SceneIssue("", f"--jobs {args.jobs}: expected a whole number of worker processes >= 1")])
    if args.dt is not None and any(text.partition("=")[0].strip() == "dt" for text in args.sweep):
        raise SceneError([SceneIssue("dt", "--dt and --sweep dt=...: give the steps in the sweep only")])
    scenes = [p for p in (list(getattr(args, "scenes", [])) or [getattr(args, "scene", None)]) if p is not None]
    scenes += list(getattr(args, "more_scenes", []))
    scenes = scenes or [default_scene()]
    for path in scenes:
        if not Path(path).is_file():
            raise SceneError([SceneIssue("", f"{path}: no such scene file")])
    args.scene = scenes[0]
    found = variants(scenes, list(args.overrides), args.sweep, precision=args.precision, limits=limits_of(args))
    targets = []
    for v in found:
        paths = {}
        for attribute, base in outputs.items():
            path = base(v)
            if path is not None:
                paths[attribute] = check_output(output_for(Path(path), v, len(found)))
        targets.append(paths)
    failed = []
    for (v, result), paths in zip(run_variants(args, found, targets, args.jobs, args.ray,
                                               quiet=getattr(args, "quiet", False)), targets):
        print(f"== {v.describe()}")
        for attribute, path in paths.items():  # before the run's "wrote ..." is shown
            if attribute in result.files:
                path.write_bytes(result.files[attribute])
        if result.stdout.strip():
            print(result.stdout.rstrip())
        if result.stderr.strip():  # notes and errors, each naming its variant's scene
            print(result.stderr.rstrip(), file=sys.stderr)
        if result.code != EXIT_OK:
            failed.append((v, result))
            print(f"failed (exit {result.code}): {v.describe()}")
    print(f"{len(found)} runs: {len(found) - len(failed)} succeeded, {len(failed)} failed")
    for v, result in failed:
        print(f"  failed: {v.describe()} (exit {result.code})", file=sys.stderr)
    return failed[0][1].code if failed else EXIT_OK


def render_batch(args) -> int:
    """``render`` of several scenes or a sweep: one video per variant."""
    from ..scene import SceneError, SceneIssue

    if args.frames is not None:
        raise SceneError([SceneIssue("", "--frames DIR writes one render's frames: not with several scenes or "
                                         "--sweep (each run writes its own video)")])
    return run_batch(args, {"output": lambda v: args.output or Path(f"{v.scene.stem}.mp4")})


def _residual(args) -> int:
    from ..scene import SceneError, SceneIssue
    from ..simulation import Simulation
    from .residual import METHODS, plot, study, write_csv

    output = _plot_target(args, "residual.png", "the residual plot")
    base = list(args.overrides)
    studies, offered = [], METHODS
    for method in METHODS:
        if method not in offered:  # e.g. xpbd: Gauss-Seidel only
            print(f"{scene.name}: {method} skipped: the scene's constraints offer only {' and '.join(offered)}")
            continue
        args.overrides = base + [f"relaxation.method={method}"]
        scene = load(args)
        sim = Simulation(scene, arch=args.arch, precision=args.precision, integrator=args.integrator)
        if not sim.solver:
            raise SceneError([SceneIssue("constraints", "the scene has no position constraints to relax (add "
                                                        "a distance constraint or an obstacle)")])
        offered = [m for m in METHODS if all(m in type(c).methods for c in sim.solver.constraints)]
        _substeps_and_iterations(sim, args)
        studies.append(study(sim, args.at, args.max_iterations, args.duration))
    args.overrides = base
    for s in studies:
        k = s.iterations
        print(f"{scene.name}: {s.method:<12} residual after 1 / {k} / {args.max_iterations} passes: "
              f"{s.by_iterations[min(1, len(s.by_iterations) - 1)]:.3g} / {s.by_iterations[min(k, args.max_iterations)]:.3g} / "
              f"{s.by_iterations[-1]:.3g} m; over time with {k}: max {max(s.over_time):.3g} m")
    if output is not None:
        plot(output, studies, f"{scene.name}: constraint residual, dt = {sim.dt:g} s")
        print(f"wrote {output}")
    if args.csv is not None:
        write_csv(args.csv, studies)
        print(f"wrote {args.csv}")
    return EXIT_OK


def view_integrators(args) -> int:
    """``view SCENE --integrators A,B,...``: compare's tiles in one window (see :mod:`.compare_view`)."""
    from ..simulation import Simulation
    from ..viewer.window import check_display
    from .common import integrator_names
    from .compare import CompareGrid
    from .compare_view import CompareView

    names = integrator_names(args.integrators)
    scene = on_frames(args, load(args))
    check_display()  # before compiling anything
    CompareView.toolkit()
    sims = [Simulation(scene, arch=args.arch, precision=args.precision, integrator=name) for name in names]
    grid = CompareGrid(sims, args.size, args.quit_after or 10.0)
    CompareView(grid, args.fps, paused=args.paused, quit_after=args.quit_after, screenshot=args.screenshot).run()
    return EXIT_OK
