"""``view SCENE --integrators A,B,...``: compare's tiles live in one window, one pause/step/reset for all.

GGUI (Taichi 1.7) draws one scene per window and has no viewports, and a second GGUI window in
one process is not reliable, so the tiles are drawn off-screen by :class:`~.compare.CompareGrid`
(the same picture as ``compare``'s video) and shown in a Tk window (Python's own toolkit, with
Pillow's ``ImageTk``). Keys: space pauses, n steps one frame, r resets every copy, Esc or q closes.
"""

from __future__ import annotations

import time
from pathlib import Path

from ..runner import substeps_per_frame

__all__ = ["CompareView"]

KEYS = "space: pause   n: one frame   r: reset   Esc/q: close"


class CompareView:
    """Runs the copies of a :class:`~.compare.CompareGrid` in a Tk window at ``fps``.

    Args:
        grid: the tiles (not yet opened).
        fps: frames per second; each frame advances the copies by ``1 / fps`` s.
        paused: start paused.
        quit_after: close once the simulated time reaches this [s].
        screenshot: save the last shown picture as PNG here on close.
    """

    def __init__(self, grid, fps: float, paused: bool = False, quit_after: float | None = None,
                 screenshot: Path | None = None):
        self.grid, self.fps, self.paused = grid, float(fps), paused
        self.quit_after, self.screenshot = quit_after, screenshot
        self.frame, self._step, self._image = 0, False, None

    @staticmethod
    def toolkit():
        """``(tkinter, PIL.Image, PIL.ImageTk)``, or :class:`~.common.MissingExtra` saying how to get Tk."""
        try:
            import tkinter

            from PIL import Image, ImageTk
        except ImportError:
            from .common import MissingExtra

            raise MissingExtra("view --integrators shows its tiles in a Tk window and needs Python's tkinter "
                               "(Debian and Ubuntu: apt-get install python3-tk); 'cloth-sandbox compare' makes "
                               "the same picture as a video without it") from None
        return tkinter, Image, ImageTk

    def run(self) -> None:
        tk, Image, ImageTk = self.toolkit()

        self._Image, self._ImageTk = Image, ImageTk
        self.root = tk.Tk()
        scene = self.grid.tiles[0].sim.scene
        self.root.title(f"cloth-sandbox: {scene.name or 'scene'}   ({KEYS})")
        self.label = tk.Label(self.root, borderwidth=0)
        self.label.pack()
        self.root.bind("<KeyPress>", self._key)
        self.root.protocol("WM_DELETE_WINDOW", self.root.destroy)
        self.grid.open()
        try:
            self._tick()
            self.root.mainloop()
        finally:
            if self.screenshot is not None and self._image is not None:
                self._image.save(self.screenshot)
            self.grid.close()

    def _key(self, event) -> None:
        key = event.keysym.lower()
        if key == "space":
            self.paused = not self.paused
        elif key == "n":
            self.paused, self._step = True, True
        elif key == "r":
            for tile in self.grid.tiles:
                tile.sim.reset()
                tile.diverged, tile.picture, tile.times, tile.energy = None, None, [], []
                tile.sample()
            self.frame = 0
        elif key in ("escape", "q"):
            self.root.destroy()

    def _tick(self) -> None:
        start = time.perf_counter()
        image = self._Image.fromarray(self.grid.render())
        self._image = image
        self._photo = self._ImageTk.PhotoImage(image)  # kept: Tk shows it only while Python holds it
        self.label.configure(image=self._photo)
        sim = self.grid.tiles[0].sim
        if not self.paused or self._step:
            self._step = False
            self.frame += 1
            self.grid.advance(substeps_per_frame(self.fps, sim.dt, self.frame))
        running = [t.sim.time for t in self.grid.tiles if t.diverged is None]
        if self.quit_after is not None and (not running or max(running) >= self.quit_after - 1e-9):
            self.root.after(1, self.root.destroy)
            return
        wait = max(1, int(1000 * (1.0 / self.fps - (time.perf_counter() - start))))
        self.root.after(wait, self._tick)
