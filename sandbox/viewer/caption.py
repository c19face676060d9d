"""The video's caption, drawn into the frame after read-back, large enough for a projector.

GGUI's panels use Dear ImGui's 13 px font whatever the frame size (1.8 % of a 720 px frame,
unreadable from the back of a lecture hall). The caption is drawn instead with Pillow's
scalable font at a size proportional to the frame height, into a small box in the lower left
corner: only the box's pixels are touched. Each line's text is rendered once by Pillow as a
coverage mask and kept (the first line never changes, the time line takes a new mask each
frame); the box is darkened through a table and the text blended on its own pixels in numpy,
so a 1280x720 frame's caption costs about 1.4 ms on the 2-core VM (2.8 with the whole box in
int32 arithmetic, 3-6 through a Pillow image).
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
        for c in range(3):  # (v + 3 BOX) >> 2, 0.25 region + 0.75 BOX: darkened, see-through; a table a channel
            np.take(_DARKEN[c], region[..., c], out=region[..., c], mode="clip")
        cover = np.zeros((h, w), np.int32)
        for k, mask in enumerate(masks):
            top = pad + k * line
            part = mask[:max(0, h - top), :max(0, w - pad)]
            spot = cover[top:top + part.shape[0], pad:pad + part.shape[1]]
            np.maximum(spot, part, out=spot)
        rows, cols = np.nonzero(cover)  # the text over the box, by coverage (Pillow's rounding), where there is text
        ink, alpha = region[rows, cols].astype(np.int32), cover[rows, cols][:, None]
        region[rows, cols] = ink + ((_TEXT - ink) * alpha + 127) // 255


_BOX, _TEXT = np.array(BOX, np.int32), np.array(TEXT, np.int32)
#: ``(v + 3 BOX[c]) >> 2`` for every 8-bit ``v``, a row per channel
_DARKEN = ((np.arange(256)[None, :] + 3 * _BOX[:, None]) >> 2).astype(np.uint8)
