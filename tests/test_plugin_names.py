"""Plugin names: a built-in's or another plugin's name is taken only with replace=True, and said."""

import textwrap

import pytest

import sandbox
from sandbox.cli import main

EULER = '''
import sandbox

@sandbox.register_integrator("{name}"{replace})
class Mine(sandbox.ExplicitRK):
    """A plugin's Euler."""
    order, evaluations = 1, 1
    tableau = sandbox.ButcherTableau.of(a=[[0]], b=[1], c=[0])
'''


def plugin(folder, file, name, replace=False):
    path = folder / file
    path.write_text(EULER.format(name=name, replace=", replace=True" if replace else ""))
    return path


def test_a_plugin_taking_a_builtin_name_is_refused_naming_both(tmp_path, capsys):
    path = plugin(tmp_path, "mine.py", "rk4")
    with pytest.raises(sandbox.PluginError) as info:
        sandbox.integrator_class(str(path))
    message = str(info.value)
    assert "'rk4' is taken: built-in (integrators.rk:RK4)" in message
    assert f"file {path}" in message and f"{path}:4" in message and "replace=True" in message
    assert sandbox.integrator_class("rk4").__module__ == "integrators.rk"   # the built-in is untouched
    assert main(["validate", str(_scene(tmp_path, "./mine.py"))]) == 5   # found, but breaks the rule
    assert "'rk4' is taken" in capsys.readouterr().out


def test_two_plugins_with_one_name_are_refused_and_a_reload_is_not_a_clash(tmp_path):
    first = plugin(tmp_path, "first.py", "euler_mine")
    second = plugin(tmp_path, "second.py", "euler_mine")
    cls = sandbox.integrator_class(str(first))
    with pytest.raises(sandbox.PluginError, match=rf"'euler_mine' is taken: file {first} .*file {second}"):
        sandbox.integrator_class(str(second))
    assert sandbox.integrator_class("euler_mine") is cls


def test_replace_true_takes_the_name_and_plugins_says_so(tmp_path, capsys):
    path = plugin(tmp_path, "mine.py", "rk4", replace=True)
    cls = sandbox.integrator_class(str(path))
    assert sandbox.integrator_class("rk4") is cls
    assert sandbox.Simulation(_scene(tmp_path, "rk4")).integrator_name == "rk4"
    import integrators.rk  # the built-in module imported afterwards does not take the name back
    assert sandbox.integrator_class("rk4") is cls and integrators.rk.RK4 is not cls
    assert main(["plugins"]) == 0
    (line,) = [x for x in capsys.readouterr().out.splitlines() if x.strip().startswith("rk4 ")]
    assert f"file {path}, replacing built-in integrators.rk:RK4" in line


def _scene(folder, integrator):
    scene = folder / "scene.yaml"
    scene.write_text(textwrap.dedent(f"""\
        dt: 0.001
        integrator: {integrator}
        bodies: [{{type: particles, particles: [{{position: [0, 0, 0]}}]}}]
        """))
    return scene
