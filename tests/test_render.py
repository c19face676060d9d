"""Headless video export, end to end: real GGUI rendering (Vulkan, lavapipe on a CPU) and ffmpeg."""

import os
import signal
import subprocess
import sys
import time

import imageio.v3 as iio
import numpy as np
import pytest

from sandbox.cli import main

SCENE = """
name: render-test
dt: 0.001
camera: {position: [0.0, -0.2, 2.6], target: [0.0, -0.2, 0.0]}
bodies:
  - type: cloth
    size: [1.0, 1.0]
    resolution: [10, 10]
    mass: 0.5
    springs:
      structural: {ks: 150.0, kd: 0.1}
      shear: {ks: 40.0, kd: 0.05}
      bending: {ks: 8.0, kd: 0.01}
    pins: [top_left]
"""
WIDTH, HEIGHT, FPS = 320, 240, 24


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path_factory, monkeypatch):
    monkeypatch.chdir(tmp_path_factory.mktemp("cwd"))  # GGUI writes imgui.ini into the current folder


@pytest.fixture
def scene(tmp_path):
    path = tmp_path / "render-test.yaml"
    path.write_text(SCENE)
    return path


def _env(**extra):
    return {**os.environ, "XDG_RUNTIME_DIR": os.environ.get("XDG_RUNTIME_DIR", "/tmp"), **extra}


def _cli(*args, **env):
    return subprocess.run([sys.executable, "-m", "sandbox", *map(str, args)], env=_env(**env),
                          capture_output=True, text=True, timeout=300, cwd=os.getcwd())


def test_one_second_video_has_every_frame_and_shows_the_cloth_falling(scene, tmp_path):
    out = tmp_path / "out.mp4"
    rc = main(["render", str(scene), "-o", str(out), "--duration", "1", "--fps", str(FPS),
               "--size", f"{WIDTH}x{HEIGHT}", "--quiet"])
    assert rc == 0
    frames = iio.imread(out, index=None)
    assert frames.shape == (FPS, HEIGHT, WIDTH, 3)
    caption_rows = HEIGHT - 70  # the caption sits in the bottom-left corner
    for frame in frames[[0, -1]]:
        scene_part = frame[:caption_rows].astype(float)
        assert scene_part.std() > 10  # not one flat colour
        assert (scene_part.max(axis=2) > 150).mean() > 0.02  # the cloth covers part of the frame
    # the caption is drawn: bright text on its dark box
    assert (frames[0][caption_rows:, :200].max(axis=2) > 200).mean() > 0.005
    # pinned at one corner, the cloth swings down: the picture changes
    moved = np.abs(frames[-1][:caption_rows].astype(float) - frames[0][:caption_rows].astype(float))
    assert (moved.max(axis=2) > 60).mean() > 0.05
    assert not [p for p in tmp_path.iterdir() if "partial" in p.name]


def test_png_frames_instead_of_a_video(scene, tmp_path):
    folder = tmp_path / "frames"
    rc = main(["render", str(scene), "--frames", str(folder), "--duration", "0.25", "--fps", "8",
               "--size", "64x48", "--quiet", "--no-caption"])
    assert rc == 0
    files = sorted(folder.glob("frame_*.png"))
    assert [f.name for f in files] == [f"frame_{k:05d}.png" for k in range(2)]
    assert iio.imread(files[0]).shape[:2] == (48, 64)


def test_interrupted_render_leaves_no_file(scene, tmp_path):
    out = tmp_path / "long.mp4"
    proc = subprocess.Popen([sys.executable, "-m", "sandbox", "render", str(scene), "-o", str(out),
                             "--duration", "600", "--size", "64x48", "--quiet"],
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        # wait until frames are being encoded into the temporary file beside the output
        while not any("partial" in p.name and p.stat().st_size > 0 for p in tmp_path.iterdir()):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    assert "interrupted" in err
    assert "Traceback" not in err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [scene.name]


def test_encoder_failure_exits_4(scene, tmp_path):
    fake = tmp_path / "ffmpeg"
    fake.write_text("#!/bin/sh\necho 'ffmpeg: broken on purpose' >&2\nexit 1\n")
    fake.chmod(0o755)
    out = tmp_path / "out.mp4"
    result = _cli("render", scene, "-o", out, "--duration", "0.5", "--size", "64x48", "--quiet",
                  IMAGEIO_FFMPEG_EXE=str(fake))
    assert result.returncode == 4, result.stderr
    assert "encoder" in result.stderr and "Traceback" not in result.stderr
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([scene.name, "ffmpeg"])


def test_unwritable_output_exits_4(scene, tmp_path):
    rc = main(["render", str(scene), "-o", str(tmp_path / "missing" / "out.mp4"), "--quiet"])
    assert rc == 4


def test_diverging_render_exits_3_and_names_time_and_integrator(tmp_path):
    path = tmp_path / "unstable.yaml"
    path.write_text(SCENE.replace("dt: 0.001", "dt: 0.02").replace("ks: 150.0", "ks: 5000.0")
                    + "integrator: explicit_euler\n")
    out = tmp_path / "unstable.mp4"
    result = _cli("render", path, "-o", out, "--duration", "2", "--size", "64x48", "--quiet")
    assert result.returncode == 3, result.stderr
    assert "diverged at t =" in result.stderr and "explicit_euler" in result.stderr
    assert "smaller dt" in result.stderr and "Traceback" not in result.stderr
    assert not out.exists()


def test_collapsed_cloth_gets_finite_normals():
    # zero-area triangles (every particle at one point) must not put NaN into the mesh
    import sandbox
    from sandbox.viewer.render import SceneRenderer

    sim = sandbox.Simulation({"dt": 1e-3, "bodies": [{"type": "cloth", "resolution": [5, 4]}]})
    sim.system.x.fill(0.25)
    renderer = SceneRenderer(sim)
    renderer.update()
    normals = renderer.normal.to_numpy()
    assert np.isfinite(normals).all()
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, rtol=1e-6)
    assert np.isfinite(renderer.mesh_normal.to_numpy()).all()
