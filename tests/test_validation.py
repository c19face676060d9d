"""Scene validation as a contract: a catalogue of broken scenes and the message each must produce.

Every case runs through the command line (``cloth-sandbox validate FILE``), as a lecturer would:
exit code 2, no traceback, the file and line of the mistake, and a message that says what was
found and what was expected. Also: the JSON Schema command and the generated key reference.
"""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from sandbox.schema_docs import SCHEMA_DIALECT, scene_reference

ROOT = Path(__file__).resolve().parent.parent

CLOTH = """
dt: 0.001
bodies:
  - type: cloth
    resolution: [4, 4]
"""

PAIR = """
dt: 0.001
bodies:
  - type: particles
    particles:
      - {position: [0, 0, 0], pinned: true}
      - {position: [1, 0, 0]}
    springs:
      - {i: 0, j: 1, ks: 50}
"""

# (id, scene text, line of the mistake, text the message must contain)
CASES = [
    ("unknown-top-key", "dt: 0.001\ngravty: [0, -9.81, 0]\nbodies: [{type: cloth}]\n", 2,
     "gravty: unknown key 'gravty'; did you mean 'gravity'?"),
    ("negative-dt", CLOTH.replace("dt: 0.001", "dt: -0.001"), 2, "dt: expected a number > 0.0, found -0.001"),
    ("nan-dt", CLOTH.replace("dt: 0.001", "dt: .nan"), 2,
     "dt: expected a finite number (no .nan or .inf), found .nan"),
    ("inf-gravity", CLOTH + "gravity: [0, -.inf, 0]\n", 6,
     "gravity[1]: expected a finite number (no .nan or .inf), found -.inf"),
    ("quoted-number", CLOTH.replace("dt: 0.001", 'dt: "0.001"'), 2, "dt: expected a number, found '0.001'"),
    ("bool-as-number", CLOTH + "    mass: true\n", 6, "bodies[0].mass: expected a number, found true"),
    ("zero-mass", PAIR.replace("{position: [1, 0, 0]}", "{position: [1, 0, 0], mass: 0}"), 7,
     "bodies[0].particles[1].mass: expected a number > 0.0, found 0"),
    ("negative-ks", PAIR.replace("ks: 50", "ks: -5"), 9, "bodies[0].springs[0].ks: expected a number > 0.0, found -5"),
    ("negative-kd", PAIR.replace("ks: 50", "ks: 50, kd: -0.1"), 9,
     "bodies[0].springs[0].kd: expected a number >= 0.0, found -0.1"),
    ("negative-drag", CLOTH + "drag: -1\n", 6, "drag: expected a number >= 0.0, found -1"),
    ("zero-rest-length", PAIR.replace("ks: 50", "ks: 50, rest_length: 0"), 9,
     "bodies[0].springs[0].rest_length: expected a number > 0.0, found 0"),
    ("short-vector", PAIR.replace("{position: [1, 0, 0]}", "{position: [1, 0]}"), 7,
     "bodies[0].particles[1].position: expected a list of 3 numbers, found 2: [1, 0]"),
    ("long-vector", CLOTH + "gravity: [0, -9.81, 0, 1]\n", 6,
     "gravity: expected a list of 3 numbers, found 4: [0, -9.81, 0, 1]"),
    ("vector-not-a-list", CLOTH + "    position: 5\n", 6, "bodies[0].position: expected a list of 3 numbers, found 5"),
    ("spring-index-out-of-range", PAIR.replace("j: 1", "j: 5"), 9,
     "bodies[0].springs[0].j: particle index 5 out of range (body has 2)"),
    ("spring-same-ends", PAIR.replace("j: 1", "j: 0"), 9,
     "bodies[0].springs[0].j: a spring needs two distinct particles"),
    ("cloth-resolution-1", CLOTH.replace("[4, 4]", "[1, 4]"), 5,
     "bodies[0].resolution[0]: expected a number >= 2, found 1"),
    ("pin-index-out-of-range", CLOTH + "    pins: [0, 99]\n", 6,
     "bodies[0].pins[1]: particle index 99 out of range (cloth has 16)"),
    ("pin-name-typo", CLOTH + "    pins: [top_lft]\n", 6, "found 'top_lft'; did you mean 'top_left'?"),
    ("pin-wrong-form", CLOTH + "    pins: [1.5]\n", 6,
     "bodies[0].pins[0]: expected a corner/edge name, an index or a mapping with 'at', found 1.5"),
    ("pin-group-at-wrong-form", CLOTH + "    pins: [{at: 1.5}]\n", 6,
     "bodies[0].pins[0].at: expected a corner/edge name or an index, or a list of them, found 1.5"),
    ("pin-group-index-out-of-range", CLOTH + "    pins:\n      - at: [0, 16]\n", 7,
     "bodies[0].pins[0].at[1]: particle index 16 out of range (cloth has 16)"),
    ("pin-group-unknown-key", CLOTH + "    pins:\n      - at: top_edge\n        motoin: {type: orbit, period: 2}\n", 8,
     "bodies[0].pins[0].motoin: unknown key 'motoin'; did you mean 'motion'?"),
    ("body-type-typo", "dt: 0.001\nbodies:\n  - type: clot\n", 3,
     "bodies[0]: unknown type 'clot'; expected one of 'particles', 'cloth'; did you mean 'cloth'?"),
    ("body-type-missing", "dt: 0.001\nbodies:\n  - resolution: [4, 4]\n", 3,
     "bodies[0]: missing 'type'; expected one of 'particles', 'cloth'"),
    ("missing-dt", "bodies:\n  - type: cloth\n", 1, "dt: required key is missing"),
    ("no-bodies", "dt: 0.001\nbodies: []\n", 2, "bodies: expected at least 1 item(s), found []"),
    ("unknown-integrator", CLOTH + "integrator: rk5\n", 6,
     "integrator: unknown integrator 'rk5'; did you mean 'rk4'? Available: "),
    ("unknown-integrator-in-mapping", CLOTH + "integrator: {name: verlett}\n", 6,
     "integrator.name: unknown integrator 'verlett'; did you mean 'verlet'?"),
    ("integrator-not-text", CLOTH + "integrator: 4\n", 6,
     "integrator: expected an integrator id such as 'rk4' or a mapping with 'name', found 4"),
    ("integrator-unknown-parameter", CLOTH + "integrator:\n  name: rk4\n  order: 5\n", 8,
     "integrator.order: integrator 'rk4' has no parameter 'order' (it takes none)"),
    ("unknown-constraint", CLOTH + "constraints:\n  - type: distanse\n", 7,
     "constraints[0].type: unknown constraint 'distanse'; did you mean 'distance'? Available: distance"),
    ("control-character", CLOTH + 'name: "cape\x07"\n', 6,
     "the file contains a control character YAML does not allow (code 7); remove it"),
    ("distance-pair-out-of-range", CLOTH + "constraints:\n  - {type: distance, pairs: [[0, 99]]}\n", 7,
     "constraints[0].pairs[0][1]: particle index 99 out of range (the scene has 16)"),
    ("distance-unknown-body", CLOTH + "constraints:\n  - {type: distance, body: cape}\n", 7,
     "constraints[0].body: no body named 'cape'"),
    ("collision-listed-by-hand", CLOTH + "constraints:\n  - type: collision\n", 7,
     "constraints[0].type: 'collision' is not a constraint any more: obstacles collide by themselves (remove this "
     "entry and list them under the scene's obstacles: key; cloth against itself is 'self_collision'). Available: "
     "distance"),
    ("relaxation-unknown-key", CLOTH + "relaxation: {iteratons: 20}\n", 6,
     "relaxation.iteratons: unknown key 'iteratons'; did you mean 'iterations'?"),
    ("obstacle-unknown-key", CLOTH + "obstacles:\n  - {type: sphere, radius: 0.2, centre: [0, 0, 0]}\n", 7,
     "obstacles[0].centre: unknown key 'centre'; did you mean 'center'?"),
    ("obstacle-type-typo", CLOTH + "obstacles:\n  - {type: sphre, radius: 0.2}\n", 7,
     "obstacles[0]: unknown type 'sphre'; expected one of 'sphere', 'plane', 'box', 'capsule'; did you mean 'sphere'?"),
    ("camera-unknown-key", CLOTH + "camera:\n  positon: [0, 1, 3]\n", 7,
     "camera.positon: unknown key 'positon'; did you mean 'position'?"),
    ("wind-unknown-key", CLOTH + "wind:\n  sped: 3\n", 7, "wind.sped: unknown key 'sped'; did you mean 'speed'?"),
    ("motion-unknown-key", PAIR.replace("pinned: true}", "pinned: true,\n         motion: {type: orbit, perod: 2}}"), 7,
     "bodies[0].particles[0].motion.perod: unknown key 'perod'; did you mean 'period'?"),
    ("motion-zero-axis", PAIR.replace("pinned: true}", "pinned: true,\n         motion: {type: orbit, period: 2, axis: [0, 0, 0]}}"),
     7, "bodies[0].particles[0].motion.axis: the orbit axis must not be the zero vector, found [0, 0, 0]"),
    ("motion-on-free-particle", PAIR.replace("{position: [1, 0, 0]}", "{position: [1, 0, 0], motion: {type: oscillate, "
                                             "amplitude: [0, 1, 0], period: 1}}"), 7,
     "bodies[0].particles[1].motion: a motion moves pinned particles only: add 'pinned: true'"),
    ("spring-family-unknown-key", CLOTH + "    springs:\n      structural: {ks: 800, kdd: 1}\n", 7,
     "bodies[0].springs.structural.kdd: unknown key 'kdd'; did you mean 'kd'?"),
    ("orientation-typo", CLOTH + "    orientation: horizontl\n", 6,
     "found 'horizontl'; did you mean 'horizontal'?"),
    ("duplicate-key", "dt: 0.001\ndt: 0.002\nbodies: [{type: cloth}]\n", 2, "dt: duplicate key 'dt' (first defined on line 1)"),
    ("tab-indentation", "dt: 0.001\nbodies:\n\t- type: cloth\n", 3, "indent with spaces, YAML does not allow tabs"),
    ("bad-indentation", "dt: 0.001\nbodies:\n  - type: cloth\n     size: [1, 1]\n", 4,
     "; check the indentation of this line, or quote a value that contains ': '"),
    ("unclosed-bracket", "dt: 0.001\ngravity: [0, -9.81, 0\nbodies: [{type: cloth}]\n", 3,
     "(while parsing a flow sequence that starts on line 2: is a ']' missing?)"),
    ("unclosed-quote", 'dt: 0.001\nname: "cape\nbodies: [{type: cloth}]\n', 4,
     "(while scanning a quoted scalar that starts on line 2: is a closing quote missing?)"),
    ("empty-file", "", 1, "the file is empty; a scene is a mapping with at least 'dt' and 'bodies'"),
    ("comments-only", "# a scene\n", 1, "the file is empty"),
    ("not-a-mapping", "- dt: 0.001\n- bodies: []\n", 1,
     "a scene must be a mapping of keys such as 'dt:' and 'bodies:', found a list"),
]


def validate(*files, cwd=ROOT):
    result = subprocess.run([sys.executable, "-m", "sandbox", "validate", *map(str, files)], cwd=cwd,
                            capture_output=True, text=True, timeout=120)
    return result.returncode, result.stdout + result.stderr


@pytest.mark.parametrize("text, line, message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_broken_scene_is_reported(tmp_path, text, line, message):
    scene = tmp_path / "broken.yaml"
    scene.write_text(text)
    code, out = validate(scene)
    assert code == 2, out
    assert "Traceback" not in out
    lines = [s for s in out.splitlines() if s.startswith(f"{scene}:{line}:")]
    assert any(message in s for s in lines), f"expected on line {line}: {message!r}\ngot:\n{out}"


def test_a_file_that_is_not_utf8_is_reported_with_its_line(tmp_path):
    scene = tmp_path / "latin1.yaml"
    scene.write_bytes(CLOTH.encode() + "name: caf\u00e9\n".encode("latin-1"))
    code, out = validate(scene)
    assert code == 2 and "Traceback" not in out
    assert f"{scene}:6: the file is not UTF-8 text (byte 0xe9); save it as UTF-8" in out


def test_catalogue_is_large_and_distinct():
    assert len(CASES) >= 20
    assert len({c[0] for c in CASES}) == len(CASES)
    assert len({c[1] for c in CASES}) == len(CASES)  # every case is a different file


def test_every_error_of_a_file_at_once(tmp_path):
    # a type error in body 0 must not hide the out-of-range spring of body 1, the unknown integrator
    # or the unknown constraint; the problems come sorted by line
    scene = tmp_path / "many.yaml"
    scene.write_text(textwrap.dedent("""\
        dt: 0.001
        gravty: [0, -9.81, 0]
        bodies:
          - type: cloth
            resolution: [4, 4]
            mass: -1
          - type: particles
            particles:
              - {position: [0, 0, 0]}
              - {position: [1, 0, 0]}
            springs:
              - {i: 0, j: 2, ks: 10}
        integrator: rk5
        constraints:
          - type: distanse
        """))
    code, out = validate(scene)
    assert code == 2
    found = [s for s in out.splitlines() if s.startswith(f"{scene}:")]
    assert [s.split(":")[1] for s in found] == ["2", "6", "12", "13", "15"], out
    assert "gravty: unknown key 'gravty'; did you mean 'gravity'?" in found[0]
    assert "bodies[0].mass: expected a number > 0.0, found -1" in found[1]
    assert "bodies[1].springs[0].j: particle index 2 out of range (body has 2)" in found[2]
    assert "integrator: unknown integrator 'rk5'" in found[3]
    assert "constraints[0].type: unknown constraint 'distanse'" in found[4]


def test_each_file_reports_its_own_problems(tmp_path):
    good, bad = tmp_path / "good.yaml", tmp_path / "bad.yaml"
    good.write_text(CLOTH)
    bad.write_text(CLOTH.replace("[4, 4]", "[4, 1]"))
    code, out = validate(good, bad)
    assert code == 2
    assert f"{good}: ok" in out
    assert f"{bad}:5:" in out and "bodies[0].resolution[1]: expected a number >= 2, found 1" in out


RALSTON = '''
import sandbox

class Ralston(sandbox.ExplicitRK):
    """Ralston's second-order method."""
    order, evaluations = 2, 2
    tableau = sandbox.ButcherTableau.of(a=[[0, 0], ["2/3", 0]], b=["1/4", "3/4"], c=[0, "2/3"])
'''


def test_integrator_file_is_relative_to_the_scene_file(tmp_path):
    folder = tmp_path / "lecture"
    folder.mkdir()
    (folder / "ralston.py").write_text(RALSTON)
    scene = folder / "scene.yaml"
    scene.write_text(CLOTH + "integrator: ./ralston.py\n")
    code, out = validate(scene, cwd=tmp_path)  # the current folder has no ralston.py
    assert (code, out.strip().splitlines()[-1]) == (0, f"{scene}: ok"), out
    scene.write_text(CLOTH + "integrator: ./ralston.py:Heun\n")
    code, out = validate(scene, cwd=tmp_path)
    assert code == 2 and f"{scene}:6:" in out and f"{folder / 'ralston.py'} has no class 'Heun'" in out, out
    scene.write_text(CLOTH + "integrator: ./missing.py\n")
    code, out = validate(scene, cwd=folder.parent)
    assert code == 2 and f"integrator plugin file not found: {folder / 'missing.py'}" in out, out


def test_a_scene_loaded_from_python_resolves_the_file_the_same_way(tmp_path, monkeypatch):
    import sandbox

    (tmp_path / "ralston.py").write_text(RALSTON)
    scene_file = tmp_path / "scene.yaml"
    scene_file.write_text(CLOTH + "integrator: {name: ./ralston.py:Ralston}\n")
    monkeypatch.chdir(ROOT)
    scene = sandbox.load_scene(scene_file)
    assert scene.integrator.name == f"{tmp_path / 'ralston.py'}:Ralston"
    assert sandbox.integrator_class(scene.integrator.name).__name__ == "Ralston"


def test_dict_scenes_report_key_paths_without_positions():
    import sandbox

    with pytest.raises(sandbox.SceneError) as info:
        sandbox.load_scene({"dt": 0.01, "bodies": [{"type": "cloth", "pins": [{"at": ["top_lft", {}]}]}]})
    assert [str(i) for i in info.value.issues] == [
        "bodies[0].pins[0].at[0]: expected one of 'top_left', 'top_right', 'bottom_left', 'bottom_right', "
        "'top_edge', 'bottom_edge', 'left_edge' or 'right_edge', found 'top_lft'; did you mean 'top_left'?",
        "bodies[0].pins[0].at[1]: expected a corner/edge name or an index, found {}",
    ]


# --------------------------------------------------------------------------- schema and reference


def test_schema_command_prints_json_schema():
    result = subprocess.run([sys.executable, "-m", "sandbox", "schema"], cwd=ROOT, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    schema = json.loads(result.stdout)  # nothing else on stdout
    assert schema["$schema"] == SCHEMA_DIALECT == "https://json-schema.org/draft/2020-12/schema"
    assert schema["title"] == "cloth-sandbox scene"
    assert set(schema["properties"]) == {"name", "dt", "gravity", "drag", "integrator", "bodies", "camera", "wind",
                                         "obstacles", "constraints", "relaxation", "trail"}
    assert schema["required"] == ["dt", "bodies"] and schema["additionalProperties"] is False
    dt = schema["properties"]["dt"]
    assert (dt["type"], dt["exclusiveMinimum"], dt["description"]) == ("number", 0, "time step [s]")
    assert "title" not in dt  # pydantic's "Dt" would hide the description in editors
    assert schema["properties"]["gravity"]["default"] == [0.0, -9.81, 0.0]
    cloth = schema["$defs"]["ClothBody"]
    assert cloth["properties"]["resolution"]["prefixItems"] == [{"minimum": 2, "type": "integer"}] * 2
    assert cloth["properties"]["type"]["const"] == "cloth"
    assert schema["$defs"]["RelaxationSpec"]["properties"]["iterations"]["maximum"] == 10_000


def test_reference_lists_every_key_with_unit_default_and_range():
    text = scene_reference()
    assert "| `dt` | number | s | required | > 0 | time step [s] |" in text
    assert "| `drag` | number | N s/m | `0` | >= 0 |" in text
    assert "| `ks` | number | N/m or N | required | > 0 |" in text
    assert "| `resolution` | [integer, integer] | – | `[32, 32]` | each >= 2 |" in text
    assert "| `fov` | number | deg | `45` | > 0 and < 180 |" in text
    assert "| `gravity` | [number, number, number] | m/s^2 | `[0, -9.81, 0]` |" in text
    assert "| `substeps_per_frame` | 10 000 | steps of dt in one frame of the video or the viewer |" in text
    assert "| `memory` | available memory |" in text and "`--limit NAME=VALUE`" in text
    from sandbox.scene import RelaxationSpec, Scene

    for model in [Scene, RelaxationSpec, *Scene.model_json_schema()["$defs"]]:
        name = model if isinstance(model, str) else model.__name__
        assert f"\n## {name}" in text.replace("## Scene (the top level)", "## Scene")


def test_docs_scenes_md_is_up_to_date():
    path = ROOT / "docs" / "scenes.md"
    assert path.read_text(encoding="utf-8") == scene_reference(), (
        "docs/scenes.md is stale: regenerate it with  python -m sandbox.schema_docs > docs/scenes.md")
