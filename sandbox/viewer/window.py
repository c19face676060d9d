"""The interactive window: camera, control panel, grabbing and pinning with the mouse.

(Over 400 lines: one GGUI window's frame, in one class, reads input, draws the panel and the scene
and answers the tests' state file from the same per-frame state; the drawing itself is
:mod:`sandbox.viewer.render`, the camera :mod:`sandbox.viewer.camera`.)
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import taichi as ti

from ..runtime import BackendError
from .camera import OrbitCamera
from .render import BACKGROUND, DrawOptions, SceneRenderer, StageClock, scene_bounds
from .video import _window, image_from_buffer

__all__ = ["ViewerWindow", "DisplayError", "CONTROLS"]

PANEL_WIDTH = 0.30  # fraction of the window on the right that belongs to the panel
#: Dear ImGui's built-in font (inside GGUI): ProggyClean, 13 px high, 7 px a character
CHAR_PX = 7
#: the panel's window padding on both sides and its scroll bar [px]
PANEL_MARGIN_PX = 30
#: rows kept for the facts at the top and for the status lines (paused, can't keep up): the rows
#: below them never move (a message, such as a divergence's advice, has a box of its own)
INFO_ROWS, STATUS_ROWS = 6, 2
#: the message box: left, width (fractions of the window) and how far above the bottom [px]
MESSAGE_LEFT, MESSAGE_WIDTH, MESSAGE_BOTTOM_PX = 0.01, 0.66, 8
#: camera speeds while a key is held: orbit [rad/s], pan [view heights/s], zoom [e-folds/s]
ORBIT_SPEED, PAN_SPEED, ZOOM_SPEED = 1.5, 0.45, 1.5

#: the render modes: key (GGUI delivers letters; Taichi 1.7 sends no event for digits), option, label
RENDER_KEYS = (("m", "mesh", "cloth"), ("o", "particles", "particles"), ("l", "springs", "springs"),
               ("f", "wireframe", "wireframe"))

#: shown in the panel and the README
CONTROLS = (
    ("left drag", "grab the particle under the mouse and drag it (also while paused)"),
    ("right drag", "orbit the camera (shift + right drag or middle drag: pan)"),
    ("w / s", "zoom in / out; arrow keys orbit, shift + arrows pan"),
    ("space", "pause / resume"),
    ("n", "single step (one frame) while paused"),
    ("r", "reset the scene and the panel's sliders (the camera stays)"),
    ("i", "next integrator (live, the cloth keeps moving)"),
    ("u", "reload plugin files from disk (hot reload, the cloth keeps its state)"),
    ("p", "pin / unpin the particle under the mouse"),
    ("g", "wind on / off"),
    (" ".join(k for k, _, _ in RENDER_KEYS), " / ".join(label for _, _, label in RENDER_KEYS)),
    ("c", "reset the camera"),
    ("h", "hide / show this panel"),
    ("esc", "quit"),
)


def wrap(text: str, width: int, indent: int = 0) -> list[str]:
    """``text`` in lines of at most ``width`` characters, continuation lines indented by ``indent``."""
    width = max(width, indent + 8)
    return textwrap.wrap(text, width, subsequent_indent=" " * indent, break_on_hyphens=False) or [""]


def panel_columns(window_width: int) -> int:
    """Characters of the built-in font that fit on one row of the panel."""
    return max(16, int((PANEL_WIDTH * window_width - PANEL_MARGIN_PX) // CHAR_PX))


def controls_lines(columns: int) -> list[str]:
    """The controls help, wrapped to the panel: ``keys  what``, continuations under ``what``."""
    keys = max(len(k) for k, _ in CONTROLS)
    lines = []
    for k, what in CONTROLS:
        lines += wrap(f"{k:>{keys}}  {what}", columns, keys + 2)
    return lines


class PanelRows:
    """The panel's widgets, one a row, each remembering where it is (for tests that click them).

    The positions follow Dear ImGui's default style: a 19 px title bar, 8 px window padding,
    13 px text with 4 px between rows, and widgets 6 px taller than text (frame padding).
    """

    TOP_PX, TEXT_PX, WIDGET_PX = 19 + 8, 13 + 4, 13 + 6 + 4

    def __init__(self, gui):
        self.gui = gui
        self.y = self.TOP_PX
        #: widget label -> the row's vertical centre [px from the window's top]
        self.layout: dict[str, float] = {}

    def _row(self, label: str, height: int) -> None:
        self.layout.setdefault(label, self.y + (height - 4) / 2)
        self.y += height

    def text(self, text: str, color=None) -> None:
        self.y += self.TEXT_PX  # text is not clicked: only widgets are in the layout
        self.gui.text(text, color=color) if color is not None else self.gui.text(text)

    def button(self, label: str) -> bool:
        self._row(label, self.WIDGET_PX)
        return self.gui.button(label)

    def checkbox(self, label: str, value: bool) -> bool:
        self._row(label, self.WIDGET_PX)
        return self.gui.checkbox(label, value)

    def slider(self, label: str, value, lo, hi, columns: int):
        # the label on its own row: right of a slider, ImGui cuts it at the panel's edge
        for line in wrap(label, columns):
            self.text(line)
        self._row(label + " slider", self.WIDGET_PX)
        widget = self.gui.slider_int if isinstance(value, int) else self.gui.slider_float
        return widget(f"##{label}", value, lo, hi)


def fixed_rows(lines: list[str], rows: int, columns: int) -> list[str]:
    """``lines`` wrapped to ``columns``, padded with empty rows to at least ``rows``."""
    out = [part for line in lines for part in wrap(line, columns)]
    return out + [""] * (rows - len(out))


def integrator_fact(integrator, name: str) -> str:
    """The panel's integrator row; for an implicit method (one with ``stats()``), its last solve."""
    stats = integrator.stats() if callable(getattr(integrator, "stats", None)) else {}
    if "cg_iterations" not in stats:
        return f"integrator: {name}"
    return f"integrator: {name}  CG {stats['cg_iterations']} it, r {stats['cg_residual']:.1e}"


def status_lines(columns: int, paused: bool, behind: str) -> list[tuple[str, tuple]]:
    """The panel's status block: :data:`STATUS_ROWS` rows whatever is shown, so no row moves."""
    return [(wrap(text, columns)[0], colour) for text, colour in
            [("paused" if paused else "", (1.0, 0.85, 0.3)), (behind, (1.0, 0.5, 0.2))]]


def message_columns(window_width: int) -> int:
    """Characters that fit on a row of the message box."""
    return max(16, int((MESSAGE_WIDTH * window_width - PANEL_MARGIN_PX) // CHAR_PX))


class DisplayError(BackendError):
    """No display to open a window on."""


def check_display() -> None:
    """Raise :class:`DisplayError` if there is no X or Wayland display to open a window on."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise DisplayError("no display found (DISPLAY is not set), so the viewer cannot open a window; "
                           "use 'cloth-sandbox render' to make a video instead, or run under a virtual "
                           "display (xvfb-run cloth-sandbox view ...)")


class ViewerWindow:
    """A GGUI window that shows the simulation and lets the user play with it.

    Args:
        size: ``(width, height)`` in pixels.
        fps: display rate; the simulation advances ``1 / fps`` s per frame.
        state_dump: write the state as JSON here after the first frame, on
            ``SIGUSR1`` and on exit (for tests and scripts).
        screenshot: save the last frame as PNG here on exit.
        quit_after: close the window once the simulated time reaches this [s].
        paused: start paused.
    """

    def __init__(self, size=(1280, 720), fps: float = 60.0, state_dump: str | Path | None = None,
                 screenshot: str | Path | None = None, quit_after: float | None = None, paused: bool = False):
        self.size = (int(size[0]), int(size[1]))
        self.fps = fps
        self.state_dump = Path(state_dump) if state_dump else None
        self.screenshot = Path(screenshot) if screenshot else None
        self.quit_after = quit_after
        self.start_paused = paused
        self.options = DrawOptions()
        self.show_panel = True
        self._quit = False
        self._dump_requested = False
        self._dumps = 0
        self._last_cursor = None
        self._hover: int | None = None
        self._message = ""
        #: the integrator that ``i`` asked for: the frame it was asked in says so, the next one switches
        self._switch_to: str | None = None
        self._reload_asked = False   # (u, likewise)
        #: the last switch [s] (its compile, and its first step tried and undone; None before one)
        self.last_switch_s: float | None = None
        self._frame_clock: list[float] = []
        self._stats = {"energy": None, "residual": None, "integrator": None}
        self._last_input: float | None = None
        #: time of each stage of a frame (input, update, draw, panel, render + present) [s]
        self.clock = StageClock()

    # -- backend protocol ---------------------------------------------------------

    def open(self, runner) -> None:
        check_display()
        sim = runner.simulation
        self.runner = runner
        runner.paused = self.start_paused
        print("compiling kernels…", file=sys.stderr, flush=True)
        self.window = _window(f"cloth-sandbox: {sim.scene.name or 'scene'}", self.size, show=True, fps=self.fps)
        self.canvas = self.window.get_canvas()
        self._show_compiling()
        self.scene = self.window.get_scene()
        self.ti_camera = ti.ui.Camera()
        self.home = OrbitCamera.framing(*scene_bounds(sim), sim.scene.camera)
        self.home.shift = self._view_shift()
        self.camera = OrbitCamera(**vars(self.home))
        self.renderer = SceneRenderer(sim)
        self.wind_speed_max = max(3.0 * sim.wind.speed, 10.0)
        self.dt_range = (sim.dt * 0.1, sim.dt * 4.0)
        #: what ``r`` puts the panel's sliders back to: the values the simulation started with
        solver = getattr(sim, "solver", None)
        self.initial = {"dt": sim.dt, "drag": sim.system.drag, "wind": sim.wind.enabled,
                        "wind_speed": sim.wind.speed,
                        "iterations": getattr(solver, "iterations", None) if solver else None}
        if self.state_dump is not None and hasattr(signal, "SIGUSR1"):
            signal.signal(signal.SIGUSR1, self._on_dump_signal)
            self._dump_requested = True  # the first dump says the window is up and SIGUSR1 is safe

    def _show_compiling(self) -> None:
        # the first frame compiles the step and the renderer's kernels (seconds): say so in the window
        self._notice("cloth-sandbox", "compiling kernels...", "the first frame takes a few seconds")
        self.canvas.set_background_color(BACKGROUND)
        self.window.show()

    def _notice(self, title: str, *lines: str) -> None:
        # a box in the middle of the window, over the scene and the panel (a title of its own: a sub-window
        # of the same title in the same frame is the same window). ASCII: GGUI's font draws "…" as "?"
        h = self.window.get_window_shape()[1]
        with self.window.get_gui().sub_window(title, 0.35, 0.45, 0.30, min(0.2, 60 / max(h, 1))) as w:
            for line in lines:
                w.text(line)

    def _view_shift(self) -> float:
        # the scene is centred in the part of the window the panel leaves free
        return -PANEL_WIDTH if self.show_panel else 0.0

    def is_open(self) -> bool:
        return self.window.running and not self._quit

    def show(self, runner) -> None:
        if self._reload_asked:   # (the last frame said so)
            self._reload(runner)
        if self._switch_to is not None:
            self._switch_integrator(runner)
        clock = self.clock
        clock.start()
        self._handle_events(runner)
        self._handle_mouse(runner)
        self._handle_held_keys()
        self.camera.shift = self._view_shift()
        clock.lap("input")
        self.renderer.update()
        followed = self.renderer.followed()
        if followed is not None:
            self.camera.track(*followed)
            self.home.track(*followed)  # c puts the camera back where it follows from now
        self.camera.apply(self.ti_camera, self._aspect())
        self.scene.set_camera(self.ti_camera)
        clock.lap("update")
        marker = None
        if runner.interaction.grabbed is not None:
            marker = runner.interaction.target
        elif self._hover is not None:
            marker = runner.interaction.position(self._hover)
        self.renderer.draw(self.scene, self.options, self.camera, marker, height_px=self.window.get_window_shape()[1])
        self.canvas.set_background_color(BACKGROUND)
        self.canvas.scene(self.scene)
        clock.lap("draw")
        if self.show_panel:
            self._panel(runner)
        if self._reload_asked:
            self._notice("reloading", "reloading the plugin files:", "compiling the step...")
        elif self._switch_to is not None:
            self._notice("switching", f"switching to {self._switch_to}:", "compiling its step...")
        clock.lap("panel")
        if self.quit_after is not None and runner.simulation.time >= self.quit_after:
            self._quit = True
        if self._quit and self.screenshot is not None:
            self._save_screenshot()
        if self._dump_requested:
            self._dump_requested = False
            self.write_state(runner)
        clock.start()  # a dump or a screenshot is not part of a frame
        self.window.show()  # GGUI renders and presents here
        clock.lap("render + present")
        now = time.perf_counter()
        self._frame_clock.append(now)
        del self._frame_clock[:-30]

    def diverged(self, runner, error) -> bool:
        self._message = str(error)
        return True

    def close(self, runner, completed: bool) -> None:
        if hasattr(self, "window"):
            self.write_state(runner)
            self.window.destroy()

    # -- input ----------------------------------------------------------------------

    def _cursor(self) -> tuple[float, float]:
        u, v = self.window.get_cursor_pos()
        return float(u), float(v)

    def _aspect(self) -> float:
        w, h = self.window.get_window_shape()
        return w / max(h, 1)

    def _over_panel(self, u: float, v: float) -> bool:
        return self.show_panel and u > 1.0 - PANEL_WIDTH

    def _under_mouse(self, runner) -> int | None:
        u, v = self._cursor()
        if not (0.0 <= u <= 1.0 and 0.0 <= v <= 1.0) or self._over_panel(u, v):
            return None
        origin, direction = self.camera.ray(u, v, self._aspect())
        return runner.interaction.pick(origin, direction)

    def _handle_events(self, runner) -> None:
        interaction = runner.interaction
        # GGUI events carry no type: presses first, then releases (a quick click grabs and lets go)
        presses = [e.key for e in self.window.get_events(ti.ui.PRESS)]
        releases = [e.key for e in self.window.get_events(ti.ui.RELEASE)]
        for key in presses:
            if key == ti.ui.LMB:
                u, v = self._cursor()
                if not self._over_panel(u, v):
                    p = self._under_mouse(runner)
                    if p is not None:
                        interaction.grab(p)
            elif key in self._keys:
                self._keys[key](runner)
        if ti.ui.LMB in releases:
            interaction.release()

    @property
    def _keys(self) -> dict:
        """What each key GGUI delivers does (see :data:`CONTROLS`)."""
        keys = {
            ti.ui.SPACE: lambda runner: runner.toggle_pause(),
            "n": lambda runner: runner.request_step(),
            "r": self.reset,
            "i": self._next_integrator,
            "u": self._reload_plugins,
            "p": self._toggle_pin,
            "g": self._toggle_wind,
            "c": lambda runner: self.reset_camera(),
            "h": lambda runner: setattr(self, "show_panel", not self.show_panel),
            ti.ui.ESCAPE: lambda runner: setattr(self, "_quit", True),
        }
        for key, option, _ in RENDER_KEYS:
            keys[key] = lambda runner, option=option: setattr(self.options, option,
                                                              not getattr(self.options, option))
        return keys

    def reset(self, runner) -> None:
        """``r``: the scene back to t = 0 and the panel's sliders to their start; the camera stays."""
        sim, initial = runner.simulation, self.initial
        runner.reset()
        sim.dt = initial["dt"]
        runner.interaction.scale_springs(1.0, 1.0)
        sim.system.drag = initial["drag"]
        sim.wind.enabled, sim.wind.speed = initial["wind"], initial["wind_speed"]
        if initial["iterations"] is not None:
            sim.solver.iterations = initial["iterations"]
        self._message = ""

    def reset_camera(self) -> None:
        self.camera = OrbitCamera(**vars(self.home))

    def _toggle_pin(self, runner) -> None:
        interaction = runner.interaction
        p = interaction.grabbed if interaction.grabbed is not None else self._under_mouse(runner)
        if p is not None:
            interaction.toggle_pin(p)

    @staticmethod
    def _toggle_wind(runner) -> None:
        runner.simulation.wind.enabled = not runner.simulation.wind.enabled

    def _handle_mouse(self, runner) -> None:
        window, interaction = self.window, runner.interaction
        u, v = self._cursor()
        last, self._last_cursor = self._last_cursor, (u, v)
        if interaction.grabbed is not None:
            if not window.is_pressed(ti.ui.LMB):  # the release happened outside the window
                interaction.release()
            else:
                goal = self.camera.plane_point(u, v, self._aspect(), interaction.target)
                interaction.drag_to(goal)
            self._hover = None
            return
        if last is not None and not self._over_panel(*last):
            du, dv = u - last[0], v - last[1]
            panning = window.is_pressed(ti.ui.MMB) or (window.is_pressed(ti.ui.RMB)
                                                       and window.is_pressed(ti.ui.SHIFT))
            if panning:
                self.camera.pan(du * self._aspect(), dv)
            elif window.is_pressed(ti.ui.RMB):
                self.camera.orbit(-math.pi * du, -math.pi * dv)
        self._hover = self._under_mouse(runner)

    def _handle_held_keys(self) -> None:
        # speeds per second of wall-clock time, whatever the frame rate (down to 4 fps: a longer gap,
        # such as a compile, counts as 0.25 s, so the camera does not leap)
        now = time.perf_counter()
        elapsed = min(now - self._last_input, 0.25) if self._last_input is not None else 0.0
        self._last_input = now
        window, cam = self.window, self.camera
        dx = window.is_pressed(ti.ui.RIGHT) - window.is_pressed(ti.ui.LEFT)
        dy = window.is_pressed(ti.ui.UP) - window.is_pressed(ti.ui.DOWN)
        if window.is_pressed(ti.ui.SHIFT):
            cam.pan(-dx * PAN_SPEED * elapsed, -dy * PAN_SPEED * elapsed)
        else:
            cam.orbit(-dx * ORBIT_SPEED * elapsed, dy * ORBIT_SPEED * elapsed)
        zoom = window.is_pressed("s") - window.is_pressed("w")
        if zoom:
            cam.zoom(math.exp(zoom * ZOOM_SPEED * elapsed))

    def _next_integrator(self, runner) -> None:
        """``i``: the next registered integrator (after one already asked for in this frame). Its step
        compiles when the next frame starts, for a second or more in which Taichi holds the process
        (it keeps Python's lock while compiling): this frame says so in the window first."""
        import sandbox

        names = sandbox.integrators()
        current = self._switch_to or runner.simulation.integrator_name
        self._switch_to = names[(names.index(current) + 1) % len(names)] if current in names else names[0]

    def _switch_integrator(self, runner) -> None:
        from ..reload import switch_integrator

        following, self._switch_to = self._switch_to, None
        if following == runner.simulation.integrator_name:
            return   # (round the whole list in one frame)
        started = time.perf_counter()
        try:  # tried on one step: a plugin that fails to compile or run leaves the previous one running
            switch_integrator(runner.simulation, following)
            self._message = ""
        except Exception as exc:  # a broken third-party plugin must not close the window
            self._message = f"cannot switch to '{following}': {exc}"
        self.last_switch_s = time.perf_counter() - started

    # -- hot reload (sandbox/reload.py): plugin files read again, the integrator re-selected ----------

    def _reload_plugins(self, runner) -> None:
        """``u``: every loaded plugin file from disk again; a failure keeps the old code and says why.
        It compiles the integrator's step again when that comes from a file: as for ``i``, this frame
        says so and the next reloads."""
        from ..reload import plugin_files

        if plugin_files():
            self._reload_asked = True
        else:
            self._reload(runner)   # (nothing to compile: it only says so)

    def _reload(self, runner) -> None:
        from ..reload import reload_plugins

        self._reload_asked = False
        try:
            self._message = reload_plugins(runner.simulation)
        except Exception as exc:  # the window stays open with the previous integrator
            self._message = f"reload failed, the previous code runs on: {exc}"

    # -- panel ----------------------------------------------------------------------

    @staticmethod
    def _substeps(runner) -> int:
        # an adaptive runner's frames advance what the wall clock asks for: show the last one's
        return runner.last_substeps if runner.adaptive and not runner.paused else runner.substeps

    def _panel(self, runner) -> None:
        sim, interaction = runner.simulation, runner.interaction
        gui = self.window.get_gui()
        if runner.frame % 6 == 0:
            self._stats["energy"] = sim.energy()["total"]
            has_residual = getattr(sim, "solver", None) and hasattr(type(sim), "constraint_residual")
            self._stats["residual"] = sim.constraint_residual if has_residual else None
            self._stats["integrator"] = integrator_fact(sim.integrator, sim.integrator_name)
        columns = panel_columns(self.window.get_window_shape()[0])
        with gui.sub_window("cloth-sandbox", 1.0 - PANEL_WIDTH, 0.0, PANEL_WIDTH, 1.0) as panel:
            w = PanelRows(panel)
            clock = self._frame_clock
            fps = (len(clock) - 1) / (clock[-1] - clock[0]) if len(clock) > 2 and clock[-1] > clock[0] else 0.0
            energy, residual = self._stats["energy"], self._stats["residual"]
            facts = [sim.scene.name or "scene", f"t = {sim.time:.3f} s   {fps:.0f} fps",
                     f"dt = {sim.dt * 1e3:.4g} ms, {self._substeps(runner)} substeps/frame",
                     self._stats["integrator"] or f"integrator: {sim.integrator_name}",
                     f"energy: {energy:.5g} J" if energy is not None else "energy: -",
                     f"constraint residual: {residual:.3g} m" if residual is not None else ""]
            for line in fixed_rows(facts, INFO_ROWS, columns):
                w.text(line)
            behind = (f"behind: {runner.realtime_ratio:.2f}x real time"
                      if runner.behind and not runner.paused else "")
            for text, colour in status_lines(columns, runner.paused, behind):
                w.text(text, color=colour)
            if w.button("resume (space)" if runner.paused else "pause (space)"):
                runner.toggle_pause()
            if w.button("single step (n)"):
                runner.request_step()
            if w.button("reset (r)"):
                self.reset(runner)
            if w.button("next integrator (i)"):
                self._next_integrator(runner)
            if w.button("reload plugins (u)"):
                self._reload_plugins(runner)
            if w.button("scene dt"):
                sim.dt = self.initial["dt"]
            dt_ms = w.slider("dt [ms]", sim.dt * 1e3, self.dt_range[0] * 1e3, self.dt_range[1] * 1e3, columns)
            if abs(dt_ms * 1e-3 - sim.dt) > 1e-6 * sim.dt:  # the slider's float32 must not nudge dt
                runner.set_dt(dt_ms * 1e-3)
            ks = w.slider("stiffness x", interaction.ks_scale, 0.05, 3.0, columns)
            kd = w.slider("damping x", interaction.kd_scale, 0.0, 5.0, columns)
            if ks != interaction.ks_scale or kd != interaction.kd_scale:
                interaction.scale_springs(ks, kd)
            sim.system.drag = w.slider("drag [N s/m]", sim.system.drag, 0.0, 1.0, columns)
            wind = sim.wind
            wind.enabled = w.checkbox("wind (g)", wind.enabled)
            wind.speed = w.slider("wind [m/s]", wind.speed, 0.0, self.wind_speed_max, columns)
            solver = getattr(sim, "solver", None)
            if solver and hasattr(solver, "iterations"):
                solver.iterations = w.slider("relaxation iterations", solver.iterations, 1, 100, columns)
            opts = self.options
            for key, option, label in RENDER_KEYS[:1]:
                setattr(opts, option, w.checkbox(f"{label} ({key})", getattr(opts, option)))
            opts.checker = w.checkbox("checker", opts.checker)
            for key, option, label in RENDER_KEYS[1:]:
                setattr(opts, option, w.checkbox(f"{label} ({key})", getattr(opts, option)))
            opts.pins = w.checkbox("pins", opts.pins)
            for line in controls_lines(columns):
                w.text(line)
            self.layout = w.layout
        if self._message:
            self._message_box(gui)

    def _message_box(self, gui) -> None:
        # below the view, beside the panel, as tall as the wrapped message needs
        width, height = self.window.get_window_shape()
        lines = wrap(self._message, message_columns(width))
        box = (PanelRows.TOP_PX + 8 + PanelRows.TEXT_PX * len(lines)) / height
        top = 1.0 - box - MESSAGE_BOTTOM_PX / height
        with gui.sub_window("message", MESSAGE_LEFT, top, MESSAGE_WIDTH, box) as w:
            for line in lines:
                w.text(line, color=(1.0, 0.45, 0.45))

    # -- state for tests --------------------------------------------------------------

    def _on_dump_signal(self, signum, frame) -> None:
        self._dump_requested = True

    def _save_screenshot(self) -> None:
        import imageio.v3 as iio

        iio.imwrite(self.screenshot, image_from_buffer(self.window.get_image_buffer_as_numpy()))

    def write_state(self, runner) -> None:
        """Write the state as JSON to ``state_dump`` (atomically: a reader never sees half a file)."""
        if self.state_dump is None:
            return
        sim, interaction = runner.simulation, runner.interaction
        self._dumps += 1
        inv_mass = sim.system.inv_mass.to_numpy()
        state = {
            "seq": self._dumps,
            "frame": runner.frame,
            "time": sim.time,
            "paused": runner.paused,
            "integrator": sim.integrator_name,
            "dt": sim.dt,
            "substeps": runner.substeps,
            "grabbed": interaction.grabbed,
            "target": None if interaction.target is None else interaction.target.tolist(),
            "hover": self._hover,
            "pinned": np.flatnonzero(inv_mass == 0).tolist(),
            "positions": sim.positions().tolist(),
            "wind": {"enabled": sim.wind.enabled, "speed": sim.wind.speed},
            "message": self._message,
            "switching_to": self._switch_to,
            "last_switch_s": self.last_switch_s,
            "window": list(self.window.get_window_shape()),
            "panel": self.show_panel,
            "layout": getattr(self, "layout", {}),
            "options": dict(vars(self.options)),
            "sliders": {"ks": interaction.ks_scale, "kd": interaction.kd_scale, "drag": sim.system.drag,
                        "iterations": getattr(getattr(sim, "solver", None), "iterations", None)},
            "camera": {"eye": self.camera.eye(self._aspect()).tolist(), "target": self.camera.target.tolist(),
                       "fov": self.camera.fov},
        }
        temp = self.state_dump.with_name(self.state_dump.name + ".tmp")
        temp.write_text(json.dumps(state))
        os.replace(temp, self.state_dump)
