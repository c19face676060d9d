"""Mesh export: the OBJ files and the USD stage read back hold the simulation's positions."""

import numpy as np
import pytest
import yaml

import sandbox
from sandbox.cli import main

FPS, SUBSTEPS, FRAMES = 30.0, 10, 4  # dt = 1 / 300 s divides a frame: no adjustment
SCENE = {
    "name": "export test", "dt": 1.0 / (FPS * SUBSTEPS), "integrator": "symplectic_euler",
    "bodies": [
        {"type": "cloth", "name": "sheet", "size": [1.0, 0.8], "resolution": [6, 5], "mass": 0.3,
         "position": [0.0, 1.5, 0.0], "pins": [{"at": "top_left"}, {"at": "top_right"}],
         "springs": {"structural": {"ks": 40.0, "kd": 0.02}}},
        {"type": "particles", "name": "bob",
         "particles": [{"position": [2.0, 2.0, 0.0], "pinned": True}, {"position": [2.3, 1.6, 0.0]}],
         "springs": [{"i": 0, "j": 1, "ks": 20.0, "rest_length": 0.4}]},
    ],
}


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("export") / "scene.yaml"
    path.write_text(yaml.safe_dump(SCENE))
    return path


@pytest.fixture(scope="module")
def expected():
    """Positions at frame k (after k * SUBSTEPS steps), from the API."""
    sim = sandbox.Simulation(SCENE)
    frames = []
    for k in range(FRAMES):
        frames.append(sim.positions())
        sim.step(SUBSTEPS)
    return frames


def read_obj(path):
    objects, current = {}, None
    for line in path.read_text().splitlines():
        kind, *rest = line.split()
        if kind == "o":
            current = objects.setdefault(rest[0], {"v": [], "vt": [], "vn": [], "f": [], "l": []})
        elif kind in ("v", "vt", "vn"):
            current[kind].append([float(r) for r in rest])
        elif kind in ("f", "l"):
            current[kind].append(rest)
    return {name: {k: np.array(v) for k, v in o.items()} for name, o in objects.items()}


def test_obj_per_frame(tmp_path, scene_file, expected):
    out = tmp_path / "frames"
    assert main(["export", str(scene_file), "-o", str(out), "--format", "obj", "--fps", str(FPS),
                 "--duration", str(FRAMES / FPS)]) == 0
    files = sorted(out.glob("frame_*.obj"))
    assert len(files) == FRAMES
    for k, path in enumerate(files):
        objects = read_obj(path)
        sheet, bob = objects["sheet"], objects["bob"]
        points = np.concatenate([sheet["v"], bob["v"]])
        np.testing.assert_allclose(points, expected[k], rtol=0, atol=1e-6)
        assert len(sheet["f"]) == 2 * 5 * 4 and len(sheet["vt"]) == len(sheet["vn"]) == 30
        assert sheet["vt"].min() == 0.0 and sheet["vt"].max() == 1.0
        np.testing.assert_allclose(np.linalg.norm(sheet["vn"], axis=1), 1.0, atol=1e-5)
        # a vertex's normal is perpendicular to the triangles around it, to first order
        tri = np.array([[int(c.split("/")[0]) - 1 for c in f] for f in sheet["f"]])
        a, b, c = (sheet["v"][tri[:, i]] for i in range(3))
        face = np.cross(b - a, c - a)
        face /= np.linalg.norm(face, axis=1, keepdims=True)
        assert np.mean(np.sum(face * sheet["vn"][tri[:, 0]], axis=1)) > 0.9
        assert bob["l"].tolist() == [["31", "32"]]  # 1-based, after the sheet's 30 vertices
    # the cloth moved: frames differ
    assert not np.allclose(expected[0], expected[-1])


def test_usd_time_samples(tmp_path, scene_file, expected):
    pytest.importorskip("pxr", reason="usd-core (the 'usd' extra) is part of the 'test' extra")
    from pxr import Usd, UsdGeom

    out = tmp_path / "scene.usda"
    assert main(["export", str(scene_file), "-o", str(out), "--format", "usd", "--fps", str(FPS),
                 "--duration", str(FRAMES / FPS)]) == 0
    stage = Usd.Stage.Open(str(out))
    assert stage.GetTimeCodesPerSecond() == FPS and stage.GetEndTimeCode() == FRAMES - 1
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Scene/sheet"))
    points = UsdGeom.Points(stage.GetPrimAtPath("/Scene/bob"))
    assert len(mesh.GetFaceVertexCountsAttr().Get()) == 40
    st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st").Get()
    assert len(st) == 30
    for k in range(FRAMES):
        got = np.concatenate([np.array(mesh.GetPointsAttr().Get(k)), np.array(points.GetPointsAttr().Get(k))])
        np.testing.assert_allclose(got, expected[k], rtol=0, atol=1e-6)
        assert len(mesh.GetNormalsAttr().Get(k)) == 30


def test_usd_missing_names_the_extra(tmp_path, scene_file, monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "pxr", None)
    assert main(["export", str(scene_file), "-o", str(tmp_path / "s.usd"), "--format", "usd",
                 "--duration", "0.1"]) == 4
    assert "cloth-sandbox[usd]" in capsys.readouterr().err
