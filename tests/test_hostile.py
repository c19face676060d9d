"""Hostile input: every limit holds before memory is taken, every failure is a documented exit code.

The scenes here are tiny and validated in-process; one test renders (a signal's clean-up can only be seen
while a video is being written).
"""

import copy
import math
import os
import random
import signal
import subprocess
import sys
import time
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest

import sandbox
from sandbox import cli
from sandbox.limits import LIMITS, Limits, memory_needed, scene_counts
from sandbox.scene.overrides import parse_override
from sandbox.scene import SceneError, load_scene

ROOT = Path(__file__).resolve().parent.parent

PAIR = """\
dt: 0.01
bodies:
  - type: particles
    particles:
      - {position: [0, 0, 0], pinned: true}
      - {position: [0.5, 0, 0]}
    springs:
      - {i: 0, j: 1, ks: 50}
"""


def scene_file(tmp_path, text, name="scene.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def issues(source, **kw):
    with pytest.raises(SceneError) as info:
        load_scene(source, **kw)
    return [str(i) for i in info.value.issues]


# --------------------------------------------------------------------------- YAML


def test_nested_aliases_stop_at_the_limit_before_expanding(tmp_path):
    # nine levels of ten aliases each: 10^9 values if written out, in under 500 bytes
    names = "abcdefghi"
    lines = ["a: &a [1,1,1,1,1,1,1,1,1,1]"]
    lines += [f"{n}: &{n} [{','.join([f'*{p}'] * 10)}]" for p, n in zip(names, names[1:])]
    text = "\n".join(lines) + "\ndt: 0.01\nbodies: *i\n"
    assert len(text.encode()) < 500
    path = scene_file(tmp_path, text)
    start = time.perf_counter()
    found = issues(path)
    assert time.perf_counter() - start < 2.0
    assert len(found) == 1 and found[0].startswith(f"{path}:5:29: e[7]: ")  # 10^5 values in, on the 5th line
    assert "aliases expand to more than 100000 values" in found[0] and "--limit alias_values=N" in found[0]


def test_aliases_within_the_limit_are_copies_with_the_anchor_positions(tmp_path):
    text = PAIR.replace("{i: 0, j: 1, ks: 50}", "&spring {i: 0, j: 1, ks: -50}") + "      - *spring\n"
    found = issues(scene_file(tmp_path, text))
    # both springs are wrong; the copy is reported at the anchor's line
    assert [f.split(": ", 1)[0].rsplit(":", 2)[1] for f in found] == ["8", "8"]
    assert "bodies[0].springs[1].ks: expected a number > 0.0, found -50" in found[1]


@pytest.mark.parametrize("text, message", [
    ("a: *nothing\n", "unknown alias '*nothing'"),
    ("a: &x [1, *x]\n", "the alias '*x' is inside the list or mapping it names"),
    ("a: &x 1\nb: &x 2\n", "the anchor '&x' is defined twice (first on line 1)"),
    ("a: !!python/object:os.system 1\n", "the tag 'tag:yaml.org,2002:python/object:os.system' is not supported"),
    ("a: !!set {1, 2}\n", "is not supported in scene files"),
    ("a: 1\n---\nb: 2\n", "a second YAML document"),
    ("a: " + "9" * 5000 + "\n", "cannot read the value"),
    ("<<: {dt: 1}\n", "merge keys ('<<') are not supported"),
    ("[1, 2]: 3\n", "mapping keys must be plain scalars"),
])
def test_yaml_that_cannot_be_a_scene_is_a_positioned_error(tmp_path, text, message):
    path = scene_file(tmp_path, text)
    found = issues(path)
    assert any(message in f and f.startswith(f"{path}:") for f in found), found


def test_ten_thousand_deep_nesting_stops_at_the_limit(tmp_path):
    path = scene_file(tmp_path, "dt: 0.01\ngravity: " + "[" * 10_000 + "]" * 10_000 + "\nbodies: [{type: cloth}]\n")
    found = issues(path)
    assert len(found) == 1 and found[0].startswith(f"{path}:2:")
    assert found[0].endswith("lists and mappings nest more than 64 levels deep here "
                             "(limit nesting; raise it with --limit nesting=N)")
    block = "dt: 0.01\nbodies:\n" + "".join("  " * k + "- \n" for k in range(1, 200))
    assert "nest more than 64 levels" in issues(scene_file(tmp_path, block, "block.yaml"))[0]


def test_deep_input_from_python_and_the_command_line_is_refused():
    deep = 0.0
    for _ in range(340):
        deep = [deep]
    assert issues({"dt": 0.01, "gravity": deep, "bodies": [{"type": "cloth"}]}) == [
        "gravity[0][0][0][0][0]...: lists and mappings nest more than 64 levels deep (limit nesting)"]
    # with the limit raised, the error formatter copes with the depth (it once crashed at 340 levels)
    found = issues({"dt": 0.01, "gravity": deep, "bodies": [{"type": "cloth"}]}, limits=Limits(nesting=1000))
    assert found[0].startswith("gravity[0]: expected a number, found [[[[") and len(found[0]) < 120
    cycle = {"dt": 0.01}
    cycle["again"] = cycle
    assert "nest more than 64 levels" in issues(cycle)[0]
    with pytest.raises(SceneError, match="nest more than 64 levels"):
        parse_override("gravity=" + "[" * 10_000 + "]" * 10_000)
    with pytest.raises(SceneError, match="more than 64 parts"):
        parse_override("a" + ".a" * 100 + "=1")


def test_file_size_is_limited_before_reading_it_whole(tmp_path):
    path = scene_file(tmp_path, PAIR + "# padding\n" * 200)
    assert issues(path, limits=Limits(scene_bytes=1024)) == [
        f"{path}: the file is larger than 1 KiB (limit scene_bytes; raise it with --limit scene_bytes=N)"]
    assert load_scene(path).dt == 0.01
    start = time.perf_counter()
    assert "larger than 16 MiB" in issues("/dev/zero")[0]  # endless: read only up to the limit
    assert time.perf_counter() - start < 5.0


def test_a_long_particle_list_validates_in_seconds(tmp_path):
    n = 20_000
    rows = "".join(f"      - {{position: [{k * 1e-3:.3f}, 0.5, 0.25]}}\n" for k in range(n))
    springs = "".join(f"      - {{i: {k}, j: {k + 1}, ks: 100}}\n" for k in range(n - 1))
    path = scene_file(tmp_path, "dt: 0.001\nbodies:\n  - type: particles\n    particles:\n" + rows
                      + "    springs:\n" + springs)
    start = time.perf_counter()
    scene = load_scene(path, precision="f32")
    elapsed = time.perf_counter() - start
    assert len(scene.bodies[0].particles) == n
    assert elapsed < 8.0, f"{n} particles took {elapsed:.1f} s to validate"  # about 1 s here; 10 s before


# --------------------------------------------------------------------------- memory and f32


def test_a_cloth_too_big_for_the_memory_is_refused_at_its_resolution(tmp_path):
    path = scene_file(tmp_path, "dt: 0.001\nbodies:\n  - type: cloth\n    resolution: [10000, 10000]\n")
    found = issues(path, limits=Limits(memory=8 * 2**30))
    assert found == [f"{path}:4:5: bodies[0].resolution: the scene has 100,000,000 particles and 599,900,002 "
                     "springs, which need about 218 GiB of memory in f32; the limit is 8 GiB available (limit "
                     "memory; raise it with --limit memory=SIZE, e.g. 239GiB, if the estimate is too cautious)"]
    assert "this machine has" in issues(path)[0]  # against what is available by default
    assert load_scene(path, limits=Limits(memory=240 * 2**30)).bodies[0].count == 10**8


def test_the_memory_estimate_counts_what_the_build_makes():
    from sandbox.build import build_arrays

    scene = load_scene({"dt": 0.01, "bodies": [{"type": "cloth", "resolution": [7, 5]}]})
    arrays = build_arrays(scene)
    assert scene_counts(scene.bodies[0]) == (len(arrays.positions), len(arrays.springs))
    # measured: a 1024 x 1024 cloth peaks at 1.3 GB (f32) and 1.5 GB (f64, RK4) on the CPU
    assert 1.3e9 < memory_needed(*scene_counts(load_scene(
        {"dt": 0.01, "bodies": [{"type": "cloth", "resolution": [1024, 1024]}]}).bodies[0])) < 3e9


def test_values_f32_cannot_hold_are_errors_in_f32_only(tmp_path):
    text = PAIR.replace("ks: 50", "ks: 1e300").replace("[0.5, 0, 0]", "[0.5, 1e-40, 0]")
    path = scene_file(tmp_path, text)
    assert issues(path, precision="f32") == [
        f"{path}:6:26: bodies[0].particles[1].position[1]: 1e-40 is below the smallest normal f32 (1.18e-38) "
        "and would lose its precision or become 0; use --precision f64 (precision='f64')",
        f"{path}:8:22: bodies[0].springs[0].ks: 1e+300 is beyond the range of f32 (largest 3.4e+38); use "
        "--precision f64 (precision='f64') or a smaller value"]
    assert load_scene(path, precision="f64").bodies[0].springs[0].ks == 1e300
    assert load_scene(path).bodies[0].springs[0].ks == 1e300  # no precision: no range check
    scene = load_scene({"dt": 0.01, "bodies": [{"type": "cloth", "position": [0, 1e308, 0]}]})
    assert "bodies[0].position[1]: 1e+308 is beyond the range of f32" in issues(scene, precision="f32")[0]
    assert cli.main(["validate", str(path)]) == 2  # the command line checks for f32 unless told f64
    assert cli.main(["validate", str(path), "--precision", "f64"]) == 0


def test_numpy_numbers_from_python_are_numbers():
    scene = load_scene({"dt": np.float32(0.01), "bodies": [
        {"type": "cloth", "resolution": [np.int64(4), np.int32(3)], "position": np.array([0.0, 1.0, 2.0]),
         "pins": [np.int64(0)]}]})
    assert scene.bodies[0].resolution == (4, 3) and type(scene.bodies[0].resolution[0]) is int
    assert scene.bodies[0].position == (0.0, 1.0, 2.0) and scene.bodies[0].pins == [0]
    assert math.isclose(scene.dt, 0.01, rel_tol=1e-7)


# --------------------------------------------------------------------------- the command line


def test_substeps_per_frame_are_limited_before_anything_is_built(tmp_path, capsys):
    path = scene_file(tmp_path, PAIR)
    out = tmp_path / "x.mp4"
    start = time.perf_counter()
    assert cli.main(["render", str(path), "--set", "dt=1e-12", "-o", str(out), "--quiet"]) == 2
    assert time.perf_counter() - start < 5.0
    err = capsys.readouterr().err
    assert ("dt: 1e-12 s takes 33,333,333,333 substeps per frame at 30 fps, more than the limit of 10,000 "
            "(limit substeps_per_frame)") in err
    assert "--limit substeps_per_frame=N" in err and "Traceback" not in err
    assert not out.exists() and list(tmp_path.iterdir()) == [path]
    args = Namespace(fps=30.0, limits=["substeps_per_frame=40000"])
    assert cli.on_frames(args, load_scene(path, ["dt=1e-6"])).dt == pytest.approx(1e-6, rel=1e-4)


def test_limit_option_is_checked(tmp_path, capsys):
    path = scene_file(tmp_path, PAIR)
    assert cli.main(["validate", str(path), "--limit", "nesting=3"]) == 2
    assert "nest more than 3 levels" in capsys.readouterr().out
    assert cli.main(["validate", str(path), "--limit", "memory=1G", "--limit", "scene_bytes=2M"]) == 0
    assert cli.main(["validate", str(path), "--limit", "speed=3"]) == 2
    assert "NAME one of scene_bytes, nesting, alias_values, memory, substeps_per_frame" in capsys.readouterr().err
    assert cli.main(["validate", str(path), "--limit", "nesting=1G"]) == 2
    assert LIMITS.with_text("memory=1.5G").memory == int(1.5 * 2**30)


def test_a_dt_that_does_not_divide_the_frame_is_said_and_replaced(tmp_path, capsys):
    args = Namespace(fps=30.0, limits=[])
    scene = load_scene(scene_file(tmp_path, PAIR.replace("dt: 0.01", "dt: 0.02")))
    assert cli.on_frames(args, scene).dt == 1 / 60  # 1.67 steps per frame: 2 of 1/60 s
    err = capsys.readouterr().err
    assert "note: dt = 0.02 s is 1.67 steps per frame at 30 fps; using dt = 0.0166667 s (2 substeps per frame)" in err
    exact = scene.model_copy(update={"dt": 1 / 300})
    assert cli.on_frames(args, exact) is exact and capsys.readouterr().err == ""


def test_a_plugin_that_fails_is_exit_5_and_an_internal_error_exit_1(tmp_path, capsys, monkeypatch):
    scene = scene_file(tmp_path, PAIR.replace("dt: 0.01", "dt: 0.005"))
    plugin = tmp_path / "broken.py"
    plugin.write_text("import sandbox\n\n\nclass Broken(sandbox.ExplicitRK):\n    \"\"\"Fails to bind.\"\"\"\n"
                      "    order, evaluations = 1, 1\n"
                      "    tableau = sandbox.ButcherTableau.of(a=[[0]], b=[1], c=[0])\n\n"
                      "    def bind(self, system):\n        raise ZeroDivisionError('a bug in the plugin')\n")
    out = tmp_path / "x.mp4"
    assert cli.main(["render", str(scene), "--integrator", str(plugin), "-o", str(out), "--quiet"]) == 5
    err = capsys.readouterr().err
    assert f"a plugin failed: {plugin}:10: ZeroDivisionError: a bug in the plugin" in err
    assert "--debug" in err and "Traceback" not in err
    (tmp_path / "no_import.py").write_text("raise ImportError('missing dependency')\n")
    assert cli.main(["render", str(scene), "--integrator", str(tmp_path / "no_import.py"), "-o", str(out)]) == 5
    assert f"cannot load integrator plugin {tmp_path / 'no_import.py'}: {tmp_path / 'no_import.py'}:1: ImportError" \
        in capsys.readouterr().err
    assert cli.main(["render", str(scene), "--integrator", "rk5", "-o", str(out)]) == 2  # not found: usage

    def bug(args):
        raise RuntimeError("a bug in cloth-sandbox")

    monkeypatch.setattr(cli, "_validate", bug)
    assert cli.main(["validate", str(scene)]) == 1
    err = capsys.readouterr().err
    assert "internal error: RuntimeError: a bug in cloth-sandbox" in err and "Traceback" not in err
    assert cli.main(["validate", str(scene), "--debug"]) == 1
    assert "Traceback" in capsys.readouterr().err


def test_a_signal_in_start_up_is_a_message_and_its_exit_code(tmp_path, capsys, monkeypatch):
    def signalled(args):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler raises here

    monkeypatch.setattr(cli, "_validate", signalled)
    assert cli.main(["validate", str(scene_file(tmp_path, PAIR))]) == 143
    err = capsys.readouterr().err
    assert err.strip() == "cloth-sandbox: error: terminated"
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # put back


def test_an_ignored_signal_stays_ignored(tmp_path, monkeypatch):
    seen = {}
    monkeypatch.setattr(cli, "_validate", lambda args: seen.setdefault("hup", signal.getsignal(signal.SIGHUP)) and 0)
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)  # as under nohup
    try:
        assert cli.main(["validate", str(scene_file(tmp_path, PAIR))]) == 0
    finally:
        signal.signal(signal.SIGHUP, previous)
    assert seen["hup"] is signal.SIG_IGN


@pytest.mark.parametrize("signum, code, word", [(signal.SIGTERM, 143, "terminated"),
                                                (signal.SIGINT, 130, "interrupted")])
def test_a_signal_while_encoding_cleans_up_and_exits_with_its_code(tmp_path, signum, code, word):
    scene = scene_file(tmp_path, PAIR.replace("dt: 0.01", "dt: 0.005"))
    out = tmp_path / "out"
    out.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "sandbox", "render", str(scene), "-o", str(out / "x.mp4"),
                             "--duration", "600", "--size", "64x64", "--quiet"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while (not any(f.stat().st_size > 0 for f in out.iterdir())  # the partial video has frames in it
           and time.monotonic() < deadline and proc.poll() is None):
        time.sleep(0.1)
    assert proc.poll() is None and any(out.iterdir())
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert f"cloth-sandbox: error: {word}; no video was written" in err and "Traceback" not in err
    assert list(out.iterdir()) == []


# --------------------------------------------------------------------------- fuzz


def _mutants(rng: random.Random, text: str):
    """Ways a hand-edited scene goes wrong: characters, lines, numbers, indentation, YAML features."""
    lines = text.splitlines()
    if not lines:
        return "dt: 0.01\n"
    k = rng.randrange(len(lines))
    kind = rng.randrange(13)
    if kind == 0:                       # a character deleted
        i = rng.randrange(len(text))
        return text[:i] + text[i + 1:]
    if kind == 1:                       # a character inserted
        i = rng.randrange(len(text))
        return text[:i] + rng.choice(":-[]{}#&*!|>'\"\t ,.0e\x07") + text[i:]
    if kind == 2:                       # a line deleted or doubled
        return "\n".join(lines[:k] + ([lines[k]] * rng.choice([0, 2])) + lines[k + 1:])
    if kind == 3:                       # two lines swapped
        j = rng.randrange(len(lines))
        lines[k], lines[j] = lines[j], lines[k]
        return "\n".join(lines)
    if kind == 4:                       # indentation changed
        lines[k] = " " * rng.randrange(0, 9) + lines[k].lstrip()
        return "\n".join(lines)
    if kind in (5, 6, 7):               # a number replaced by an extreme or wrong value
        import re

        numbers = list(re.finditer(r"-?\d+(\.\d+)?(e-?\d+)?", text))
        if not numbers:
            return text
        m = rng.choice(numbers)
        value = rng.choice(["0", "-1", "1e300", "-1e308", "1e-320", ".nan", ".inf", "1e40", "100000000",
                            "2.5", "'3'", "true", "null", "[1, 2]", "{}", "99999999999999999999999", "0x10"])
        return text[:m.start()] + value + text[m.end():]
    if kind == 8:                       # a key misspelt
        i = rng.randrange(len(text))
        return text[:i] + "x" + text[i:]
    if kind == 9:                       # deep nesting spliced in
        depth = rng.choice([10, 70, 400])
        return text.replace(": ", ": " + "[" * depth + "1" + "]" * depth + " #", 1)
    if kind == 10:                      # an anchor and aliases
        return text.replace("bodies:", "bodies: &b", 1) + "\nextra: [*b, *b, *b]\n"
    if kind == 11:                      # a value anywhere replaced by one of another shape
        return _replace_somewhere(rng, text)
    return text[: rng.randrange(len(text))]  # cut short


def _replace_somewhere(rng, text):
    import yaml

    from sandbox.yamlio import YamlError, load_yaml

    try:
        data = load_yaml("mutant", text=text).data
    except YamlError:
        return text
    node, steps = data, rng.randrange(1, 8)
    for _ in range(steps):
        if isinstance(node, dict) and node:
            key = rng.choice(list(node))
        elif isinstance(node, list) and node:
            key = rng.randrange(len(node))
        else:
            break
        if not isinstance(node[key], (dict, list)) or rng.random() < 0.3:
            node[key] = rng.choice([None, "cloth", "top_edge", -3, 0, 2**40, 1e300, [], {}, [0, 0, 0], {"type": "x"},
                                    [[1, 2], [3]], {"at": [0, "top_left"]}, {"type": "orbit"}, "./missing.py",
                                    {"name": "rk4", "x": 1}, True])
            break
        node = node[key]
    return yaml.safe_dump(data, sort_keys=False)


def test_fuzz_library_scenes_give_a_scene_or_positioned_errors(tmp_path):
    rng = random.Random(12)
    library = sorted((ROOT / "scenes").glob("*.yaml"))
    texts = [p.read_text() for p in library]
    outcomes = {"valid": 0, "errors": 0}
    start = time.perf_counter()
    for case in range(300):
        text = texts[case % len(texts)]
        for _ in range(rng.choice([1, 1, 2, 3])):
            text = _mutants(rng, text)
        path = tmp_path / f"mutant{case}.yaml"
        path.write_text(text)
        try:
            scene = load_scene(path, precision="f32", limits=Limits(memory=4 * 2**30))
        except SceneError as exc:
            outcomes["errors"] += 1
            for issue in exc.issues:
                assert issue.file == str(path) and issue.line is not None, (text, str(issue))
        else:
            assert isinstance(scene, sandbox.Scene)
            outcomes["valid"] += 1
    elapsed = time.perf_counter() - start
    assert outcomes["valid"] > 20 and outcomes["errors"] > 150, outcomes
    assert elapsed < 20, f"{elapsed:.1f} s"


def test_fuzz_python_dicts_give_a_scene_or_scene_errors():
    from sandbox.yamlio import load_yaml

    rng = random.Random(12)
    datas = [load_yaml(p).data for p in sorted((ROOT / "scenes").glob("*.yaml"))]
    odd = [None, "cloth", -3, 0, 2**40, 1e300, math.nan, [], {}, [0, 0, 0], {"type": "x"}, [[1, 2], [3]],
           {"at": [0, "top_left"]}, True, np.int64(3), np.float32(2.5), np.array([1.0, 2.0, 3.0]), (1, 2, 3),
           b"x", object(), 1j, {1: 2}, {None: 1}, "x" * 1000]
    valid = 0
    for case in range(300):
        data = copy.deepcopy(datas[case % len(datas)])
        node = data
        for _ in range(rng.randrange(1, 8)):
            key = (rng.choice(list(node)) if isinstance(node, dict) and node
                   else rng.randrange(len(node)) if isinstance(node, list) and node else None)
            if key is None:
                break
            if not isinstance(node[key], (dict, list)) or rng.random() < 0.3:
                node[key] = rng.choice(odd)
                break
            node = node[key]
        try:
            load_scene(data, precision=rng.choice(["f32", "f64", None]))
            valid += 1
        except SceneError as exc:
            assert all(issue.message for issue in exc.issues)
    assert 10 < valid < 300
