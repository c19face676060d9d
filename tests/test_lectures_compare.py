"""compare: one video, a tile per integrator; a diverging copy freezes with its message."""

import imageio.v3 as iio
import numpy as np
import pytest
import yaml

from sandbox.cli import main

FPS, FRAMES = 30, 8
TILE_W, TILE_H = 160, 120
# w = sqrt(ks / m) = 300 rad/s and dt = 1 / 300 s: w dt = 1, so explicit Euler doubles the
# energy every step and diverges within the second frame; symplectic Euler is stable (w dt < 2)
SCENE = {
    "name": "compare test", "dt": 1.0 / (FPS * 10), "gravity": [0.0, 0.0, 0.0],
    "bodies": [{"type": "particles",
                "particles": [{"position": [0.0, 1.0, 0.0], "pinned": True},
                              {"position": [0.5, 1.0, 0.0], "mass": 1.0}],
                "springs": [{"i": 0, "j": 1, "ks": 90000.0, "rest_length": 0.3}]}],
}


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    folder = tmp_path_factory.mktemp("compare")
    scene = folder / "scene.yaml"
    scene.write_text(yaml.safe_dump(SCENE))
    out = folder / "compare.mp4"
    code = main(["compare", str(scene), "--integrators", "explicit_euler,symplectic_euler", "-o", str(out),
                 "--duration", str(FRAMES / FPS), "--fps", str(FPS), "--size", f"{2 * TILE_W}x{TILE_H}",
                 "--quiet"])
    assert code == 0
    return iio.imread(out, index=None).astype(float)


def red(tile):
    # the message's red, anti-aliased and chroma-subsampled; the yellow balls and strip are R - G < 60
    return ((tile[..., 0] - tile[..., 1] > 80) & (tile[..., 0] - tile[..., 2] > 80)).mean()


def test_grid_of_two_tiles(video):
    assert video.shape == (FRAMES, TILE_H, 2 * TILE_W, 3)
    left, right = video[:, :, :TILE_W], video[:, :, TILE_W:]
    # the same start, the same camera: the first frames' scenes agree (labels apart)
    scene_rows = slice(TILE_H // 4, TILE_H - TILE_H // 4)
    assert np.abs(left[0, scene_rows] - right[0, scene_rows]).mean() < 3
    # a label and an energy strip in each tile: bright text on the dark strip
    strip = slice(TILE_H - TILE_H // 5, TILE_H)
    assert (video[0, strip].max(axis=2) > 200).mean() > 0.01


def test_diverging_tile_freezes_with_its_message(video):
    left, right = video[:, :, :TILE_W], video[:, :, TILE_W:]
    assert red(left[0]) == 0 and red(right[-1]) == 0
    assert red(left[-1]) > 0.003  # "diverged at t = ... s"
    # frozen: the last frames of the explicit Euler tile are the same picture (up to the codec) ...
    assert np.abs(left[-1] - left[-3]).mean() < 1.5
    # ... while the symplectic Euler particle keeps moving
    moved = [np.abs(right[k + 1] - right[k]).max(axis=2) > 60 for k in range(3, FRAMES - 1)]
    assert min(m.mean() for m in moved) > 0.002
