"""The interactive viewer under Xvfb, driven with xdotool; state read back from --state-dump.

Needs the system packages ``xvfb xdotool mesa-vulkan-drivers libvulkan1``;
skipped when Xvfb or xdotool is missing. With no window manager the window
sits at the screen's top-left corner, so window pixels are screen pixels.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sandbox.scene import CameraSpec
from sandbox.viewer.camera import OrbitCamera
from sandbox.viewer.window import PANEL_WIDTH

pytestmark = pytest.mark.skipif(not (shutil.which("Xvfb") and shutil.which("xdotool")),
                                reason="needs Xvfb and xdotool")

WIDTH, HEIGHT = 640, 480
CAMERA = {"position": [0.0, 0.0, 3.0], "target": [0.0, 0.0, 0.0], "fov": 45.0}
NX = NY = 8
SCENE = f"""
name: viewer-test
dt: 0.001
gravity: [0.0, 0.0, 0.0]
integrator: symplectic_euler
camera: {{position: {CAMERA["position"]}, target: {CAMERA["target"]}, fov: {CAMERA["fov"]}}}
bodies:
  - type: cloth
    size: [1.0, 1.0]
    resolution: [{NX}, {NY}]
    mass: 0.5
    springs:
      structural: {{ks: 60.0, kd: 0.2}}
      shear: {{ks: 15.0, kd: 0.05}}
      bending: {{ks: 3.0, kd: 0.01}}
    pins: [top_edge]
"""


def _free_display() -> int:
    for n in range(90, 200):
        if not Path(f"/tmp/.X11-unix/X{n}").exists() and not Path(f"/tmp/.X{n}-lock").exists():
            return n
    raise RuntimeError("no free X display number")


@pytest.fixture(scope="module")
def display():
    n = _free_display()
    xvfb = subprocess.Popen(["Xvfb", f":{n}", "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for _ in range(100):
        if Path(f"/tmp/.X11-unix/X{n}").exists():
            break
        time.sleep(0.05)
    yield f":{n}"
    xvfb.terminate()
    xvfb.wait(10)


class Viewer:
    """A running ``cloth-sandbox view`` and the means to poke it."""

    def __init__(self, display, tmp_path, size=(WIDTH, HEIGHT), scene_text=SCENE):
        self.display = display
        self.env = {**os.environ, "DISPLAY": display, "XDG_RUNTIME_DIR": os.environ.get("XDG_RUNTIME_DIR", "/tmp")}
        scene = tmp_path / "viewer.yaml"
        scene.write_text(scene_text)
        self.dump = tmp_path / "state.json"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sandbox", "view", str(scene), "--size", f"{size[0]}x{size[1]}",
             "--fps", "30", "--state-dump", str(self.dump)],
            env=self.env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # imgui.ini goes there
        self.seq = 0

    def xdotool(self, *args):
        subprocess.run(["xdotool", *map(str, args)], env=self.env, check=True, timeout=20)

    def state(self, timeout=60.0) -> dict:
        """Ask for a dump (SIGUSR1) and wait for it."""
        deadline = time.monotonic() + timeout
        self.proc.send_signal(signal.SIGUSR1)
        while time.monotonic() < deadline:
            assert self.proc.poll() is None, self.proc.communicate()
            if self.dump.exists():
                state = json.loads(self.dump.read_text())
                if state["seq"] > self.seq:
                    self.seq = state["seq"]
                    return state
            time.sleep(0.05)
        raise AssertionError("the viewer wrote no state dump")

    def wait_for(self, condition, timeout=60.0) -> dict:
        """Dump until ``condition(state)`` holds (keys reach the window at one of its next frames)."""
        deadline = time.monotonic() + timeout
        while True:
            state = self.state()
            if condition(state):
                return state
            assert time.monotonic() < deadline, f"condition never held; last state: {state}"
            time.sleep(0.1)

    def wait_running(self, timeout=120.0) -> dict:
        """The first dump with simulated time past zero (the window is up and stepping)."""
        deadline = time.monotonic() + timeout
        while not self.dump.exists():  # written after the first frame: SIGUSR1 is handled from then on
            assert self.proc.poll() is None, self.proc.communicate()
            assert time.monotonic() < deadline, "the viewer did not start"
            time.sleep(0.1)
        while time.monotonic() < deadline:
            state = self.state()
            if state["time"] > 0:
                return state
            time.sleep(0.2)
        raise AssertionError("the viewer does not advance time")

    def close(self):
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(10)


@pytest.fixture
def viewer(display, tmp_path):
    v = Viewer(display, tmp_path)
    yield v
    v.close()


def _pixel(point):
    camera = OrbitCamera.framing(np.zeros(3), np.ones(3), CameraSpec(**CAMERA))
    camera.shift = -PANEL_WIDTH  # the window centres the scene beside its panel
    return camera, camera.project(point, WIDTH, HEIGHT)


def test_pause_step_reset_integrator_and_drag(viewer):
    start = viewer.wait_running()
    assert start["integrator"] == "symplectic_euler"
    frame_time = start["substeps"] * start["dt"]
    assert start["substeps"] == round(1 / (30 * 0.001))

    # space pauses: frames go on, time stands still
    viewer.xdotool("key", "space")
    paused = viewer.wait_for(lambda s: s["paused"])
    time.sleep(0.5)
    still = viewer.state()
    assert still["frame"] > paused["frame"]
    assert still["time"] == paused["time"]

    # n advances exactly one frame of substeps and stays paused
    viewer.xdotool("key", "n")
    stepped = viewer.wait_for(lambda s: s["time"] != still["time"])
    assert stepped["time"] == pytest.approx(still["time"] + frame_time, rel=1e-9)
    assert stepped["paused"] is True
    time.sleep(0.3)
    assert viewer.state()["time"] == stepped["time"]

    # i switches the integrator live; space resumes
    viewer.xdotool("key", "i")
    switched = viewer.wait_for(lambda s: s["integrator"] != "symplectic_euler")
    assert switched["switching_to"] is None and 0 < switched["last_switch_s"] < 60   # (announced, then switched)
    viewer.xdotool("key", "space")
    running = viewer.wait_for(lambda s: not s["paused"] and s["time"] > stepped["time"])
    assert running["integrator"] == switched["integrator"]
    switched = running

    # a drag on a free particle of the bottom row pulls it towards the mouse
    positions = np.array(switched["positions"])
    index = NX * (NY - 1) + NX // 2
    camera, (px, py) = _pixel(positions[index])
    viewer.xdotool("mousemove", round(px), round(py))
    viewer.wait_for(lambda s: s["hover"] == index)
    viewer.xdotool("mousedown", "1")
    viewer.wait_for(lambda s: s["grabbed"] == index)
    goal_px = (px + 80, py + 40)
    for k in range(1, 9):  # a drag, not a jump
        viewer.xdotool("mousemove", round(px + 10 * k), round(py + 5 * k))
        time.sleep(0.05)
    before = positions[index]
    goal = camera.plane_point(goal_px[0] / WIDTH, 1 - goal_px[1] / HEIGHT, WIDTH / HEIGHT, before)
    assert np.linalg.norm(goal - before) > 0.2
    # the particle goes (almost all) the way to the point under the mouse, and stays held
    held = viewer.wait_for(lambda s: s["grabbed"] == index and np.linalg.norm(
        np.array(s["positions"][index]) - goal) < 0.1 * np.linalg.norm(goal - before))
    neighbour = np.array(held["positions"][index - NX])  # the particle above it follows
    assert np.linalg.norm(neighbour - positions[index - NX]) > 0.02
    viewer.xdotool("mouseup", "1")
    viewer.wait_for(lambda s: s["grabbed"] is None)

    # r resets: back to the start, time near zero
    viewer.xdotool("key", "r")
    reset = viewer.wait_for(lambda s: s["time"] < held["time"])
    assert reset["time"] < 1.0
    assert reset["integrator"] == switched["integrator"]

    viewer.xdotool("key", "Escape")
    out, err = viewer.proc.communicate(timeout=30)
    assert viewer.proc.returncode == 0
    assert "compiling kernels…" in err.decode() and b"compiling" not in out  # on stderr


# a taller window shows every widget of the panel without scrolling
TALL = (900, 1000)
PANEL_LEFT = (1 - PANEL_WIDTH) * TALL[0] + 8      # the panel's content starts 8 px in
WINDY = SCENE + ("wind: {speed: 1.0, enabled: false}\nconstraints: [{type: distance, max_stretch: 0.1}]\n"
                 "relaxation: {iterations: 7}\n")


def test_every_key_and_button_does_something(display, tmp_path):
    """Every key in CONTROLS and every button and checkbox of the panel, each checked for its effect."""
    from sandbox.viewer.window import CONTROLS, RENDER_KEYS

    v = Viewer(display, tmp_path, size=TALL, scene_text=WINDY)
    try:
        start = v.wait_running()
        layout = start["layout"]
        home = start["camera"]

        def click(label, dx=10):
            # ImGui sees a press where the mouse was at the last frame: move, let a frame pass, press
            v.xdotool("mousemove", round(PANEL_LEFT + dx), round(layout[label]))
            v.state()
            v.xdotool("click", "1")

        def key(name):
            v.xdotool("key", name)

        def hold(*names, seconds=0.4):
            v.xdotool("keydown", *names)
            time.sleep(seconds)
            v.xdotool("keyup", *reversed(names))

        # the rows never move: the layout is the same paused, running, with a message or without
        key("space")
        paused = v.wait_for(lambda s: s["paused"])
        same = dict(paused["layout"])
        same["pause (space)"] = same.pop("resume (space)")   # the button says what it will do
        assert same == layout
        layout = {**layout, **paused["layout"]}
        click("resume (space)")
        v.wait_for(lambda s: not s["paused"])
        click("pause (space)")
        still = v.wait_for(lambda s: s["paused"])
        frame = still["substeps"] * still["dt"]
        key("n")
        stepped = v.wait_for(lambda s: s["time"] > still["time"])
        assert stepped["time"] == pytest.approx(still["time"] + frame, rel=1e-9)
        click("single step (n)")
        stepped = v.wait_for(lambda s: s["time"] > stepped["time"] + 0.5 * frame)

        # dragging while paused moves the particle now, its neighbours stay, and resuming makes no jump
        index = NX * (NY - 1) + NX // 2
        camera = OrbitCamera(np.array(stepped["camera"]["target"]), 3.0, shift=-PANEL_WIDTH)
        px, py = camera.project(stepped["positions"][index], *TALL)
        v.xdotool("mousemove", round(px), round(py))
        v.wait_for(lambda s: s["hover"] == index)
        v.xdotool("mousedown", "1")
        v.wait_for(lambda s: s["grabbed"] == index)
        for k in range(1, 9):
            v.xdotool("mousemove", round(px + 8 * k), round(py + 6 * k))
            time.sleep(0.03)
        moved = v.wait_for(lambda s: np.linalg.norm(np.subtract(s["positions"][index],
                                                                stepped["positions"][index])) > 0.15)
        assert moved["time"] == stepped["time"]                      # still paused
        neighbours = [index - NX, index - 1, index + 1]
        np.testing.assert_allclose(np.array(moved["positions"])[neighbours],
                                   np.array(stepped["positions"])[neighbours], atol=1e-6)
        key("space")
        resumed = v.wait_for(lambda s: not s["paused"] and s["time"] > moved["time"])
        assert np.linalg.norm(np.subtract(resumed["positions"][index], moved["positions"][index])) < 0.05
        v.xdotool("mouseup", "1")
        v.wait_for(lambda s: s["grabbed"] is None)

        # p pins the particle under the mouse (paused, so the cloth stays under it)
        key("space")
        here = v.wait_for(lambda s: s["paused"])
        v.xdotool("mousemove", *map(round, camera.project(here["positions"][NX + 1], *TALL)))
        # (a frame or two can still report the hover of the mouse's last place, off the drag: wait for this one)
        v.wait_for(lambda s: s["hover"] == NX + 1)
        key("p")
        v.wait_for(lambda s: NX + 1 in s["pinned"])
        key("space")

        # i and its button switch the integrator
        names = [start["integrator"]]
        key("i")
        names.append(v.wait_for(lambda s: s["integrator"] != names[-1])["integrator"])
        click("next integrator (i)")
        names.append(v.wait_for(lambda s: s["integrator"] != names[-1])["integrator"])

        # sliders moved, then "scene dt" gives back the exact dt and r every slider; the camera stays
        dt0 = start["dt"]
        click("dt [ms] slider", dx=150)
        changed = v.wait_for(lambda s: abs(s["dt"] - dt0) > 0.05 * dt0)
        click("scene dt")
        v.wait_for(lambda s: s["dt"] == dt0)
        click("dt [ms] slider", dx=150)
        click("stiffness x slider", dx=150)
        click("relaxation iterations slider", dx=150)
        changed = v.wait_for(lambda s: s["sliders"]["ks"] != 1.0 and s["sliders"]["iterations"] != 7
                             and s["dt"] != dt0)
        hold("w")
        zoomed = v.wait_for(lambda s: s["camera"]["eye"] != home["eye"])
        key("r")
        reset = v.wait_for(lambda s: s["time"] < changed["time"] and s["sliders"]["ks"] == 1.0)
        assert reset["dt"] == dt0 and reset["sliders"]["iterations"] == 7 and reset["integrator"] == names[-1]
        assert reset["camera"] == zoomed["camera"]                   # r keeps the camera...
        key("c")
        v.wait_for(lambda s: s["camera"] == home)                    # ...c puts it back
        later = v.wait_for(lambda s: s["time"] > 0.3)
        click("reset (r)")
        v.wait_for(lambda s: s["time"] < later["time"])

        # right drag orbits, middle drag pans (over the view, not the panel)
        for button, what in (("3", "eye"), ("2", "target")):
            before = v.state()["camera"][what]
            v.xdotool("mousemove", 150, 500)
            v.state()
            v.xdotool("mousedown", button)
            for k in range(1, 6):
                v.xdotool("mousemove", 150 + 20 * k, 500 + 10 * k)
                v.state()
            v.xdotool("mouseup", button)
            v.wait_for(lambda s, before=before, what=what: s["camera"][what] != before)

        # the camera keys: orbit, pan, zoom out
        for keys, what in [(("Left",), "eye"), (("Up",), "eye"), (("shift", "Right"), "target"), (("s",), "eye")]:
            before = v.state()["camera"][what]
            hold(*keys)
            v.wait_for(lambda s, before=before, what=what: s["camera"][what] != before)

        # g and the wind checkbox; the render-mode keys and their checkboxes, checker and pins
        key("g")
        v.wait_for(lambda s: s["wind"]["enabled"])
        click("wind (g)")
        v.wait_for(lambda s: not s["wind"]["enabled"])
        for k, option, label in RENDER_KEYS:
            was = v.state()["options"][option]
            key(k)
            v.wait_for(lambda s, option=option, was=was: s["options"][option] != was)
            click(f"{label} ({k})")
            v.wait_for(lambda s, option=option, was=was: s["options"][option] == was)
        for label in ("checker", "pins"):
            was = v.state()["options"][label]
            click(label)
            v.wait_for(lambda s, label=label, was=was: s["options"][label] != was)

        # u and its button reload plugin files (none here: the message says so); r clears a message
        key("u")
        v.wait_for(lambda s: "reload" in s["message"])
        key("r")
        v.wait_for(lambda s: s["message"] == "")
        click("reload plugins (u)")
        v.wait_for(lambda s: "reload" in s["message"])

        # h hides the panel (and the view re-centres), h shows it
        key("h")
        v.wait_for(lambda s: not s["panel"])
        key("h")
        v.wait_for(lambda s: s["panel"])

        tested = {"left drag", "right drag", "w / s", "space", "n", "r", "i", "p", "g", "c", "h", "esc", "u",
                  " ".join(k for k, _, _ in RENDER_KEYS),
                  "u"}  # u (hot reload): tests/test_hot_reload.py
        assert {k for k, _ in CONTROLS} <= tested, "a control is advertised but not tested"
        key("Escape")
        v.proc.communicate(timeout=30)
        assert v.proc.returncode == 0
    finally:
        v.close()
