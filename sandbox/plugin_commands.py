"""The plugin author's commands: ``check PLUGIN``, ``new integrator|constraint NAME``, and the short
run of a scene's plugins that ``validate`` does (see docs/plugins.md)."""

import sys
from pathlib import Path

from .commandline import EXIT_OK, EXIT_PLUGIN, EXIT_USAGE

__all__ = ["add_commands", "try_plugins", "SMOKE_STEPS"]

#: steps ``validate`` runs each plugin a scene names
SMOKE_STEPS = 5


def add_commands(sub, debugging) -> None:
    """Add ``check`` and ``new`` to the command line's subparsers."""
    check = sub.add_parser(
        "check", parents=[debugging], help="test an integrator or constraint plugin",
        description="Run the plugin checks of sandbox.testing on an integrator (convergence order against the "
                    "declared one, free fall, momentum, pins, a small cloth, evaluations per step, energy, "
                    "stability limit; f64 and f32) or a constraint (residual falling with the passes, pins, "
                    "momentum, determinism) and print a table. Exit 0 if every check passes, 5 if one fails.")
    check.add_argument("plugin", metavar="PLUGIN",
                       help="an id, a file ('./mine.py' or './mine.py:Class'), 'module:Class' or an entry point")
    check.add_argument("--params", metavar="YAML", default=None,
                       help="the plugin's parameters as a YAML mapping, e.g. --params '{normal: [0.2, 1, 0]}'")
    check.add_argument("--internal", action="store_true",
                       help="a constraint between particles (distance-like): its momentum must be kept")
    check.add_argument("--precision", choices=("f64", "f32", "both"), default="both",
                       help="float precision of the checks (default both: f64, then f32)")
    check.set_defaults(func=_check_cmd)

    new = sub.add_parser(
        "new", parents=[debugging], help="write a plugin skeleton, a scene and a test",
        description="Write NAME.py (a commented plugin skeleton that passes 'check'), NAME.yaml (a scene "
                    "using it) and test_NAME.py (pytest on sandbox.testing) into the current folder "
                    "(or --folder); existing files are left alone (exit 2).")
    new.add_argument("kind", choices=("integrator", "constraint"))
    new.add_argument("name", metavar="NAME", help="the plugin's id: letters, digits and '_'")
    new.add_argument("--folder", type=Path, default=Path("."), help="where to write (default: here)")
    new.set_defaults(func=_new_cmd)


def try_plugins(scene, precision: str) -> list[str]:
    """Run each plugin ``scene`` names (not the built-ins) for :data:`SMOKE_STEPS` steps; problems found.

    An integrator runs on the small bench of :mod:`sandbox.testing` (pins, springs, a free
    pair); a constraint on the scene itself, since its parameters refer to the scene's bodies.
    A failure names the plugin's file and line.
    """
    from .plugin_checks import PluginFault, describe_failure
    from .registry import CONSTRAINTS, INTEGRATORS

    problems = []
    name = scene.integrator.name
    if not INTEGRATORS.origin(name).startswith("built-in") or not isinstance(name, str):
        problems += _try(f"integrator '{name}'", lambda: _run_integrator(scene, precision), describe_failure)
    plugins = [c for c in scene.constraints
               if c.type != "relaxation" and not CONSTRAINTS.origin(c.type).startswith("built-in")]
    if plugins:
        problems += _try("constraint " + ", ".join(f"'{c.type}'" for c in plugins),
                         lambda: _run_scene(scene, precision), describe_failure)
    return problems


def _try(what: str, run, describe) -> list[str]:
    from .simulation import Diverged

    try:
        run()
    except Diverged as exc:
        return [f"{what} produced a non-finite or runaway state within {SMOKE_STEPS} steps ({exc.reason}) on a "
                f"small system where every consistent method stays finite: see 'cloth-sandbox check'"]
    except (Exception, SystemExit) as exc:  # noqa: BLE001 -- the plugin's failure, reported
        fault = describe(exc, f"{what} failed in a {SMOKE_STEPS}-step run")
        if fault is None:
            raise
        return [str(fault)]
    return []


def _run_integrator(scene, precision: str) -> None:
    from .testing import bench

    sim = bench(scene.integrator.name, precision, dict(scene.integrator.params), gravity=(0.0, -9.81, 0.0))
    sim.dt = 1e-3
    sim.step(SMOKE_STEPS)
    sim.check_divergence()


def _run_scene(scene, precision: str) -> None:
    from .simulation import Simulation

    sim = Simulation(scene, precision=precision)
    sim.step(SMOKE_STEPS)
    sim.check_divergence()


def _check_cmd(args) -> int:
    from .testing import check, format_table

    params = None
    if args.params:
        from .yamlio import YamlError, load_yaml

        try:
            params = load_yaml("--params", text=args.params).data
        except YamlError as exc:
            print(f"cloth-sandbox: error: --params: {exc.message}", file=sys.stderr)
            return EXIT_USAGE
        if not isinstance(params, dict):
            print(f"cloth-sandbox: error: --params takes a YAML mapping such as '{{offset: 0.1}}', found "
                  f"{args.params!r}", file=sys.stderr)
            return EXIT_USAGE
    precisions = ("f64", "f32") if args.precision == "both" else (args.precision,)
    kind, cls, rows = check(args.plugin, params, args.internal, precisions)
    import inspect

    try:
        where = f"{inspect.getsourcefile(cls)}:{inspect.getsourcelines(cls)[1]}"
    except (OSError, TypeError):
        where = f"{cls.__module__}.{cls.__qualname__}"
    print(f"{kind} '{cls.name or cls.__name__}' ({where}): {cls.describe()}")
    print(format_table(rows))
    failed = [r.name for r in rows if r.passed is False]
    total = sum(r.seconds for r in rows)
    print(f"{len(rows) - len(failed)} of {len(rows)} checks passed or described, {len(failed)} failed "
          f"({total:.1f} s)" + (": " + ", ".join(failed) if failed else ""))
    return EXIT_PLUGIN if failed else EXIT_OK


def _new_cmd(args) -> int:
    """Write the plugin skeleton, its scene and its test from the templates in sandbox/data/scaffold."""
    import re


    name, kind = args.name, args.kind
    if not re.fullmatch(r"[a-z_][a-z0-9_]*", name):
        print(f"cloth-sandbox: error: '{name}' cannot be a plugin id and file name: use lower-case letters, "
              "digits and '_', starting with a letter (e.g. my_euler)", file=sys.stderr)
        return EXIT_USAGE
    folder = args.folder.expanduser().absolute()
    if not folder.is_dir():
        print(f"cloth-sandbox: error: --folder {folder} is not a folder", file=sys.stderr)
        return EXIT_USAGE
    cls = "".join(part.capitalize() for part in name.split("_") if part) or "Plugin"
    templates = Path(__file__).parent / "data" / "scaffold"
    files = {folder / f"{name}.py": f"{kind}.py.txt", folder / f"{name}.yaml": f"{kind}.yaml.txt",
             folder / f"test_{name}.py": f"test_{kind}.py.txt"}
    existing = [str(path) for path in files if path.exists()]
    if existing:
        print(f"cloth-sandbox: error: not overwriting {', '.join(existing)}", file=sys.stderr)
        return EXIT_USAGE
    for path, template in files.items():
        path.write_text((templates / template).read_text().format(name=name, cls=cls))
        print(f"wrote {path}")
    print(f"next: cloth-sandbox check {folder / (name + '.py')}; python -m pytest {folder / ('test_' + name + '.py')}; "
          f"cloth-sandbox view {folder / (name + '.yaml')}")
    return EXIT_OK
