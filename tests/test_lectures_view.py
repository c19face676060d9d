"""view SCENE --integrators: compare's tiles in one window (under Xvfb), closed by --quit-after."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

SPIRAL = Path(__file__).resolve().parent.parent / "scenes" / "euler_spiral.yaml"

pytestmark = pytest.mark.skipif(not shutil.which("xvfb-run"), reason="needs xvfb-run (the xvfb package)")


def test_tiles_in_one_window(tmp_path):
    pytest.importorskip("tkinter", reason="the tiles' window is Tk")
    shot = tmp_path / "view.png"
    env = {**os.environ, "XDG_RUNTIME_DIR": os.environ.get("XDG_RUNTIME_DIR", "/tmp")}
    result = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 800x600x24", sys.executable, "-m", "sandbox", "view",
                             str(SPIRAL), "--integrators", "explicit_euler,symplectic_euler", "--trail", "1",
                             "--size", "320x120", "--quit-after", "1", "--screenshot", str(shot)],
                            env=env, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    image = iio.imread(shot).astype(float)
    assert image.shape[:2] == (120, 320)
    left, right = image[:, :160], image[:, 160:]
    for tile in (left, right):
        assert tile.std() > 10  # a drawn scene, a label and a strip
    # explicit Euler has left the circle after 1 s: the scenes differ, and so do the labels
    assert np.abs(left - right).max(axis=2).mean() > 0.005


@pytest.mark.skipif(not shutil.which("xdotool"), reason="needs xdotool")
@pytest.mark.parametrize("keys, moved", [("q", False), ("space sleep:6 q", True)])
def test_one_pause_for_all_and_the_close_key(tmp_path, keys, moved):
    pytest.importorskip("tkinter", reason="the tiles' window is Tk")
    shot = tmp_path / "view.png"
    presses = "\n".join(f"sleep {k[6:]}" if k.startswith("sleep:") else f"xdotool key {k}" for k in keys.split())
    script = tmp_path / "drive.sh"
    script.write_text(f"""
{sys.executable} -m sandbox view {SPIRAL} --integrators explicit_euler,symplectic_euler --paused \\
    --size 320x120 --screenshot {shot} &
pid=$!
win=$(xdotool search --sync --name 'cloth-sandbox: euler spiral' | head -1)
xdotool windowfocus --sync $win  # Tk takes keys from the keyboard focus (no window manager gives it)
sleep 1
{presses}
wait $pid
""")
    env = {**os.environ, "XDG_RUNTIME_DIR": os.environ.get("XDG_RUNTIME_DIR", "/tmp")}
    result = subprocess.run(["timeout", "120", "xvfb-run", "-a", "-s", "-screen 0 800x600x24", "bash", str(script)],
                            env=env, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    image = iio.imread(shot).astype(float)
    scene_rows = slice(30, 90)  # between the labels and the energy strip
    difference = np.abs(image[scene_rows, :160] - image[scene_rows, 160:]).max(axis=2).mean()
    # paused: both copies still at their common start; running: explicit Euler has left the circle
    assert (difference > 0.005) == moved


def test_missing_tkinter_is_named_before_anything_is_built(monkeypatch, capsys):
    import sandbox
    from sandbox.cli import main

    monkeypatch.setenv("DISPLAY", ":12345")  # a display is there (as far as the check can tell)
    monkeypatch.setitem(sys.modules, "tkinter", None)
    monkeypatch.setattr(sandbox.Simulation, "__init__", lambda *a, **k: pytest.fail("built before the check"))
    assert main(["view", str(SPIRAL), "--integrators", "explicit_euler,rk4"]) == 4
    assert "apt-get install python3-tk" in capsys.readouterr().err
