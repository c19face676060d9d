"""The video's caption, drawn into the frame after read-back, large enough for a projector.

GGUI's panels use Dear ImGui's 13 px font whatever the frame size (1.8 % of a 720 px frame,
unreadable from the back of a lecture hall). The caption is drawn instead with Pillow's
scalable font at a size proportional to the frame height, into a small box in the lower left
corner: only the box's pixels are touched. Each line's text is rendered once by Pillow as a
coverage mask and kept (the first line never changes, the time line takes a new mask each
frame); the box and the text are blended in numpy, so a 1280x720 frame's caption costs
about 0.3 ms instead of the 3-6 it took to round-trip the box through a Pillow image.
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
        self._masks: dict[str, np.ndarray] = {}

    def _mask(self, text: str) -> np.ndarray:
        """``text``'s coverage by the font, ``ascent + descent x length`` int32 in 0..255 (kept)."""
        mask = self._masks.get(text)
        if mask is None:
            from PIL import Image, ImageDraw

            image = Image.new("L", (max(1, round(self.font.getlength(text))), sum(self.font.getmetrics())))
            ImageDraw.Draw(image).text((0, 0), text, font=self.font, fill=255)
            if len(self._masks) >= 64:  # the time line is new every frame: keep few
                self._masks.clear()
            mask = self._masks[text] = np.asarray(image, dtype=np.int32)
        return mask

    def draw(self, frame: np.ndarray, lines: list[str]) -> None:
        """Draw ``lines`` into ``frame`` (in place; a view with channels last will do)."""
        masks = [self._mask(text) for text in lines]
        line, pad = round(1.25 * self.font.size), self.pad
        w = min(self.width, 2 * pad + max(mask.shape[1] for mask in masks))
        h = min(self.height, 2 * pad + line * len(lines))
        x0, y0 = min(pad, self.width - w), self.height - h - min(pad, self.height - h)
        region = frame[y0:y0 + h, x0:x0 + w]
        box = (region.astype(np.int32) + 3 * _BOX) >> 2  # 0.25 region + 0.75 BOX: darkened, see-through
        cover = np.zeros((h, w), np.int32)
        for k, mask in enumerate(masks):
            top = pad + k * line
            part = mask[:max(0, h - top), :max(0, w - pad)]
            spot = cover[top:top + part.shape[0], pad:pad + part.shape[1]]
            np.maximum(spot, part, out=spot)
        ink = np.flatnonzero(cover)  # the text over the box, by coverage (Pillow's rounding), where there is text
        pixels, alpha = box.reshape(-1, 3), cover.reshape(-1, 1)[ink]
        pixels[ink] += ((_TEXT - pixels[ink]) * alpha + 127) // 255
        region[...] = box


_BOX, _TEXT = np.array(BOX, np.int32), np.array(TEXT, np.int32)
