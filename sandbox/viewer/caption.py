"""The video's caption, drawn into the frame after read-back, large enough for a projector.

GGUI's panels use Dear ImGui's 13 px font whatever the frame size (1.8 % of a 720 px frame,
unreadable from the back of a lecture hall). The caption is drawn instead with Pillow's
scalable font at a size proportional to the frame height, into a small box in the lower left
corner: only the box's pixels are touched, so a frame costs well under a millisecond more.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Caption", "CAPTION_HEIGHT"]

#: the caption's font size as a fraction of the frame height (its capitals: about 3.2 %)
CAPTION_HEIGHT = 0.045
BOX, TEXT = (17, 19, 24), (236, 238, 242)


class Caption:
    """Two lines in the lower-left corner of ``height x width x 3`` uint8 frames.

    Args:
        size: ``(width, height)`` of the frames [px].
    """

    def __init__(self, size: tuple[int, int]):
        from PIL import ImageFont

        self.width, self.height = size
        self.font = ImageFont.load_default(size=max(8, round(CAPTION_HEIGHT * self.height)))
        self.pad = max(2, round(0.35 * self.font.size))

    def draw(self, frame: np.ndarray, lines: list[str]) -> None:
        """Draw ``lines`` into ``frame`` (in place)."""
        from PIL import Image, ImageDraw

        line = round(1.25 * self.font.size)
        w = min(self.width, 2 * self.pad + max(round(self.font.getlength(text)) for text in lines))
        h = min(self.height, 2 * self.pad + line * len(lines))
        x0, y0 = min(self.pad, self.width - w), self.height - h - min(self.pad, self.height - h)
        region = frame[y0:y0 + h, x0:x0 + w]
        box = Image.fromarray((0.25 * region + 0.75 * np.array(BOX)).astype(np.uint8))  # darkened, see-through
        pen = ImageDraw.Draw(box)
        for k, text in enumerate(lines):
            pen.text((self.pad, self.pad + k * line), text, font=self.font, fill=TEXT)
        region[...] = np.asarray(box)
