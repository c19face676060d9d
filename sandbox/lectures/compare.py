"""Integrators side by side: one scene run once per integrator, drawn as a labelled grid of tiles.

Every copy starts from the same state with the same ``dt`` and is seen through one camera
(framed on the scene, as ``render`` frames it). Each tile carries its integrator's name and a
live energy strip: the total energy over time, ``asinh`` of its change relative to the start,
so a slow drift and an explosion both stay readable. A copy that diverges keeps its last
finite picture, marked "diverged at t = ... s", while the others go on.

GGUI draws one tile at a time into one off-screen window of the tile's size; the tiles are
composed and labelled in numpy and Pillow (Pillow comes with imageio) and handed to the
video writer of :class:`~sandbox.viewer.video.ViewerVideo`.
"""

from __future__ import annotations

import math

import numpy as np

from ..simulation import Diverged

__all__ = ["grid_layout", "CompareGrid"]

STRIP_FRACTION = 0.2   # of the tile's height
LABEL = (235, 235, 235)
DIVERGED = (255, 70, 60)
STRIP_LINE = (255, 205, 80)


def grid_layout(count: int, size: tuple[int, int]) -> tuple[int, int, tuple[int, int]]:
    """``(columns, rows, tile size)`` for ``count`` tiles in a video of about ``size`` (even tiles)."""
    w, h = size

    def picture(columns):  # the largest 16:9 view that fits a tile
        return min(w / columns / 16, h / math.ceil(count / columns) / 9)

    columns = max(range(1, count + 1), key=picture)
    rows = math.ceil(count / columns)
    tile = (w // columns, h // rows)
    tile = (max(16, tile[0] - tile[0] % 2), max(16, tile[1] - tile[1] % 2))
    return columns, rows, tile


class _Tile:
    def __init__(self, sim):
        self.sim = sim
        self.times: list[float] = []
        self.energy: list[float] = []
        self.diverged: float | None = None
        self.picture: np.ndarray | None = None  # the last drawn scene, kept when frozen

    def sample(self) -> None:
        self.times.append(self.sim.time)
        self.energy.append(self.sim.system.energy()["total"])


class CompareGrid:
    """Draws simulations of one scene as tiles of one picture.

    Args:
        sims: the simulations (same scene, each with its integrator).
        size: the video's size [px]; the grid takes the largest even tiles that fit.
        duration: the video's length [s] (the strips' time axis; longer runs compress it).
    """

    def __init__(self, sims, size: tuple[int, int], duration: float):
        self.tiles = [_Tile(sim) for sim in sims]
        self.columns, self.rows, self.tile_size = grid_layout(len(sims), size)
        self.size = (self.columns * self.tile_size[0], self.rows * self.tile_size[1])
        self.duration = duration

    def open(self) -> None:
        import taichi as ti

        from ..viewer.camera import OrbitCamera
        from ..viewer.render import SceneRenderer, scene_bounds
        from ..viewer.video import _window

        first = self.tiles[0].sim
        self.window = _window("cloth-sandbox compare", self.tile_size, show=False)
        self.canvas, self.scene = self.window.get_canvas(), self.window.get_scene()
        self.ti_camera = ti.ui.Camera()
        self.camera = OrbitCamera.framing(*scene_bounds(first), first.scene.camera)  # one camera for all
        self.renderers = [SceneRenderer(tile.sim) for tile in self.tiles]
        self._font = _font(max(10, self.tile_size[1] // 18))
        self._draw_scene(0)  # imgui lays a new window out one frame late: draw a frame to throw away
        for tile in self.tiles:
            tile.sample()

    def close(self) -> None:
        if hasattr(self, "window"):
            self.window.destroy()
            del self.window

    # -- stepping -------------------------------------------------------------------

    def advance(self, steps: int) -> None:
        """``steps`` steps of every copy still running; a copy that diverges is frozen."""
        for tile in self.tiles:
            if tile.diverged is not None or steps == 0:
                continue
            try:
                tile.sim.step(steps)
                tile.sim.check_divergence()
            except Diverged as exc:
                tile.diverged = exc.time
                continue
            tile.sample()

    @property
    def diverged(self) -> list[tuple[str, float]]:
        return [(t.sim.integrator_name, t.diverged) for t in self.tiles if t.diverged is not None]

    # -- drawing --------------------------------------------------------------------

    def _draw_scene(self, k: int) -> np.ndarray:
        from ..viewer.render import BACKGROUND, DrawOptions, image_into

        w, h = self.tile_size
        self.camera.apply(self.ti_camera, w / h)
        self.scene.set_camera(self.ti_camera)
        renderer = self.renderers[k]
        renderer.update()
        renderer.draw(self.scene, DrawOptions(), self.camera, height_px=h)
        self.canvas.set_background_color(BACKGROUND)
        self.canvas.scene(self.scene)
        return image_into(self.window.get_image_buffer_as_numpy(), np.empty((h, w, 3), np.uint8))

    def render(self) -> np.ndarray:
        """The grid at the current time, ``height x width x 3`` uint8."""
        w, h = self.tile_size
        out = np.zeros((self.size[1], self.size[0], 3), np.uint8)
        for k, tile in enumerate(self.tiles):
            if tile.diverged is None or tile.picture is None:
                tile.picture = self._draw_scene(k)
            r, c = divmod(k, self.columns)
            out[r * h:(r + 1) * h, c * w:(c + 1) * w] = self._label(tile)
        return out

    def _label(self, tile: _Tile) -> np.ndarray:
        from PIL import Image, ImageDraw

        w, h = self.tile_size
        image = Image.fromarray(tile.picture)
        draw = ImageDraw.Draw(image, "RGBA")
        font, pad = self._font, max(2, h // 60)
        sim = tile.sim
        draw.text((pad, pad), f"{sim.integrator_name}  dt = {sim.dt:g} s", fill=LABEL, font=font)
        time = tile.diverged if tile.diverged is not None else sim.time
        draw.text((pad, pad + getattr(font, "size", 11) + 2), f"t = {time:.2f} s", fill=LABEL, font=font)
        # the energy strip: asinh of the relative change of the total energy
        top = h - int(h * STRIP_FRACTION)
        draw.rectangle((0, top, w, h), fill=(0, 0, 0, 150))
        energy = np.asarray(tile.energy)
        scale = max(abs(energy[0]), 1e-12)
        values = np.arcsinh((energy - energy[0]) / scale * 100.0)  # 1 % of a change is a visible step
        height = max(float(np.max(np.abs(values))), 1.0)
        mid, half = (top + h) / 2, (h - top) / 2 - pad
        span = max(self.duration, tile.times[-1], 1e-12)  # a viewer running past it compresses the strip
        xs = np.asarray(tile.times) / span * (w - 2 * pad) + pad
        ys = mid - values / height * half
        draw.line([(0, mid), (w, mid)], fill=(120, 120, 120, 200), width=1)
        if len(xs) > 1:
            draw.line(list(zip(xs.tolist(), ys.tolist())), fill=STRIP_LINE, width=2)
        draw.text((pad, top + 1), f"E = {energy[-1]:.4g} J", fill=LABEL, font=font)
        if tile.diverged is not None:
            message = f"diverged at t = {tile.diverged:.3g} s"
            box = draw.textbbox((0, 0), message, font=font)
            x, y = (w - (box[2] - box[0])) / 2, (top - (box[3] - box[1])) / 2
            draw.rectangle((x - pad, y - pad, x + box[2] - box[0] + pad, y + box[3] - box[1] + pad),
                           fill=(0, 0, 0, 180))
            draw.text((x, y), message, fill=DIVERGED, font=font)
        return np.asarray(image)


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)  # Pillow's own scalable font (FreeType)
    except (TypeError, OSError):  # an old Pillow, or one without FreeType: the bitmap font
        return ImageFont.load_default()
