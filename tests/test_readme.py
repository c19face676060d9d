"""The README's examples are real: its scene snippets validate and its plugin example works."""

import re
from pathlib import Path

import pytest

import sandbox
from sandbox.testing import measure_order

README = (Path(__file__).resolve().parent.parent / "README.md").read_text()
MINIMAL = "dt: 0.001\nbodies: [{type: cloth, resolution: [4, 4]}]\n"


def blocks(language):
    return re.findall(rf"```{language}\n(.*?)```", README, flags=re.DOTALL)


@pytest.mark.parametrize("index", range(len(blocks("yaml"))))
def test_yaml_examples_validate(tmp_path, index):
    text = blocks("yaml")[index]
    if not re.search(r"^dt:", text, flags=re.MULTILINE):   # a fragment of extra keys: add the required ones
        text = MINIMAL + text
    path = tmp_path / "example.yaml"
    path.write_text(text)
    sandbox.load_scene(path)


def test_the_integrator_plugin_example_works(tmp_path):
    (example,) = [b for b in blocks("python") if b.startswith("# ralston.py")]
    (tmp_path / "ralston.py").write_text(example)
    scene = tmp_path / "scene.yaml"
    scene.write_text(MINIMAL + "integrator: ./ralston.py\n")
    assert sandbox.load_scene(scene).integrator.name == str(tmp_path / "ralston.py")  # next to the scene
    assert sandbox.integrator_class(str(tmp_path / "ralston.py")).tableau.b == (0.25, 0.75)
    assert measure_order("ralston") == pytest.approx(2.0, abs=0.2)


def test_the_plan_integrator_example_compiles_into_the_step_at_second_order(tmp_path):
    (example,) = [b for b in blocks("python") if '"leapfrog_kdk"' in b]
    (tmp_path / "kdk.py").write_text(example)
    cls = sandbox.integrator_class(str(tmp_path / "kdk.py"))
    assert measure_order(cls, dt=0.02) == pytest.approx(2.0, abs=0.2)
    sim = sandbox.Simulation({"dt": 0.001, "bodies": [{"type": "cloth", "resolution": [4, 4]}]}, integrator=cls)
    sim.step(3)
    assert sim.runs_fused


def test_the_viewer_controls_table_lists_every_control():
    from sandbox.viewer.window import CONTROLS

    start = README.index("| control | what it does |")
    table = README[start:README.index("\n\n", start)]
    keys = {cell.strip("`, ") for row in table.splitlines()[2:] for cell in row.split("|")[1].split()}
    missing = [k for k, _ in CONTROLS if not set(k.replace("/", " ").split()) <= keys | {"drag"}]
    assert not missing, f"README's controls table lacks {missing}"
