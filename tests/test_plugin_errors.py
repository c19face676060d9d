"""Errors that point at the plugin: its file and line, what the contract expects, a documented exit code."""

import textwrap

import pytest

from sandbox.cli import main

HEAD = "import taichi as ti\nimport sandbox\n\n"
KICK = HEAD + textwrap.dedent('''\
    @sandbox.register_integrator("{name}")
    @ti.data_oriented
    class Kick(sandbox.Integrator):
        """Symplectic Euler with a flaw."""
        def plan(self):
            s = self.system
            return [sandbox.Evaluate(s.x, s.v, s.a), sandbox.Update(self._kick)]

        @ti.func
        def _kick(self, p, dt):
            self.system.v[p] += dt * self.system.a[p]
            self.system.x[p] += dt * {velocity}
    ''')
PLUGINS = {
    # name: (source, exit code, the line the message must point at, words it must contain)
    "syntax": (HEAD + "def broken(:\n    pass\n", 5, 4, "SyntaxError"),
    "raises": (HEAD + "import math\nvalue = math.sqrt(-1)\n", 5, 5, "ValueError: math domain error"),
    "ti_init": (HEAD + "ti.init(arch=ti.cpu)\n", 5, 4, "calls ti.init()"),
    "exits": (HEAD + "import sys\nsys.exit(0)\n", 5, 5, "called sys.exit(0)"),
    "no_step": (HEAD + '@sandbox.register_integrator("no_step")\nclass NoStep(sandbox.Integrator):\n'
                '    """Forgot its step."""\n', 5, 4, "defines neither plan() nor step()"),
    "compile": (KICK.format(name="compile_error", velocity="undefined_name[p]"), 5, 15,
                "Name \"undefined_name\" is not defined"),
    # (the square root of a negative number: Taichi's algebraic simplification folds v / 0 * 0 to 0)
    "nan": (KICK.format(name="makes_nan", velocity="ti.sqrt(-1.0 - self.system.v[p].norm_sqr())"), 5, None,
            "produced a non-finite or runaway state"),
    "step_raises": (HEAD + textwrap.dedent('''\
        @sandbox.register_integrator("step_raises")
        class StepRaises(sandbox.Integrator):
            """A Python-level step that fails."""
            def step(self, system, dt):
                raise RuntimeError("the plugin's own bug")
        '''), 5, 8, "RuntimeError: the plugin's own bug"),
    "step_exits": (HEAD + textwrap.dedent('''\
        import sys

        @sandbox.register_integrator("step_exits")
        class StepExits(sandbox.Integrator):
            """A Python-level step that ends the process."""
            def step(self, system, dt):
                sys.exit(3)
        '''), 5, 10, "called sys.exit(3)"),
}


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    folder = tmp_path_factory.mktemp("errors")
    path = folder / "scene.yaml"
    path.write_text("dt: 0.001\nbodies: [{type: cloth, resolution: [3, 3], pins: [top_left]}]\n")
    return path


@pytest.mark.parametrize("case", list(PLUGINS))
def test_validate_names_the_plugins_file_line_and_fault(case, scene, capsys):
    source, code, line, words = PLUGINS[case]
    plugin = scene.parent / f"{case}.py"
    plugin.write_text(source)
    assert main(["validate", str(scene), "--set", f"integrator={plugin}"]) == code
    out = capsys.readouterr().out
    assert words in out and str(plugin) in out
    if line is not None:
        assert f"{plugin}:{line}" in out
    assert "Traceback" not in out


def test_validate_goes_on_after_a_plugin_that_exits(scene, tmp_path, capsys):
    exits = tmp_path / "exits.py"
    exits.write_text(PLUGINS["exits"][0])
    bad = tmp_path / "bad.yaml"
    bad.write_text(scene.read_text() + f"integrator: {exits}\n")
    assert main(["validate", str(bad), str(scene)]) == 5
    out = capsys.readouterr().out
    assert f"{exits}:5" in out and f"{scene}: ok" in out


@pytest.mark.parametrize("case", ["compile", "step_exits"])
def test_a_plugin_that_fails_in_render_is_exit_5_with_its_line(case, scene, tmp_path, capsys):
    source, _, line, words = PLUGINS[case]
    plugin = tmp_path / f"{case}.py"
    plugin.write_text(source)
    assert main(["render", str(scene), "--integrator", str(plugin), "--duration", "0.05", "--size", "32x32",
                 "-o", str(tmp_path / "x.mp4"), "--quiet"]) == 5
    err = capsys.readouterr().err
    assert f"{plugin}:{line}" in err and words in err and "internal error" not in err


@pytest.mark.parametrize("target,words", [
    ("/etc/hostname", "is not a Python file"),
    ("{tmp}", "is a folder, not a .py file"),
    ("{tmp}/missing.py", "plugin file not found: {tmp}/missing.py"),
    ("./missing.py", "plugin file not found: {cwd}/missing.py ('./missing.py' is resolved against the working folder"),
])
def test_paths_that_are_not_plugin_files_are_usage_errors_with_the_absolute_path(target, words, tmp_path, capsys,
                                                                              monkeypatch):
    monkeypatch.chdir(tmp_path)
    target, words = (t.format(tmp=tmp_path, cwd=tmp_path) for t in (target, words))
    assert main(["render", "--integrator", target, "-o", str(tmp_path / "x.mp4")]) == 2
    assert words in capsys.readouterr().err


def test_a_scene_resolves_plugin_files_against_its_folder_and_says_where_it_looked(tmp_path, capsys):
    scene = tmp_path / "sub" / "scene.yaml"
    scene.parent.mkdir()
    scene.write_text("dt: 0.001\nintegrator: ./ralston.py\nbodies: [{type: cloth, resolution: [3, 3]}]\n")
    assert main(["validate", str(scene)]) == 2
    assert f"plugin file not found: {tmp_path}/sub/ralston.py" in capsys.readouterr().out


def test_a_missing_scene_file_gives_its_absolute_path(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["validate", "nothere.yaml"]) == 2
    assert f"cannot read scene file {tmp_path}/nothere.yaml" in capsys.readouterr().out
