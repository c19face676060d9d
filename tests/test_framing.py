"""Every library scene's camera frames its moving subject: a real low-resolution render, read back.

The cloth is found by its colour (the checker's red, blue or green hue: grey obstacles,
the ground and its grid never match); a particle scene has no ground, so its subject is
everything that is not background. In each frame, one a second over the first seconds of
the default render, the subject must cover at least a quarter of the frame's height with
its centre in the middle third of the frame. A scene with a trail (the particle's recent path) is
rendered at the video's own 30 fps, since the trail keeps a point a frame. Its moving subject is
the trail and the particles, found by their warm hue: centred in every frame, and covering a
quarter of the height from 1 s on, once the path is swept (before, the path is a point, so the
whole oscillator with its spring, everything but background, must cover the quarter).
"""

from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

import sandbox
from sandbox.cli import main
from sandbox.viewer.render import BACKGROUND

SCENES = Path(__file__).resolve().parent.parent / "scenes"
FRAMED = ["cape", "cloth_heap", "cloth_on_ground", "cloth_on_sphere", "curtain", "euler_explodes", "euler_spiral",
          "flag_in_wind", "hanging_cloth", "linear_oscillator", "rope", "single_spring", "stiff_cloth", "tear",
          "xpbd_cloth"]
W, H = 256, 144


def subject(image: np.ndarray, cloth: bool) -> np.ndarray:
    f = image.astype(np.float32) / 255
    r, g, b = f[..., 0], f[..., 1], f[..., 2]
    if not cloth:
        return np.abs(f - np.float32(BACKGROUND)).max(axis=-1) > 0.1
    red = (r > 0.12) & (r > 1.6 * g) & (r > 1.6 * b)
    blue = (b > 0.12) & (b > 1.5 * r) & (b > 1.25 * g)
    green = (g > 0.12) & (g > 1.4 * r) & (g > 1.4 * b)
    return red | blue | green


def warm(image: np.ndarray) -> np.ndarray:
    """The trail (orange, fading) and the particles (yellow); not the grey springs or magenta pins."""
    f = image.astype(np.float32) / 255
    r, g, b = f[..., 0], f[..., 1], f[..., 2]
    return (r > b + 0.15) & (g > b)


def cover_and_centre(mask: np.ndarray) -> tuple[float, tuple[float, float]]:
    ys, xs = np.nonzero(mask)
    return (ys.max() - ys.min() + 1) / H, ((xs.max() + xs.min()) / 2 / W, (ys.max() + ys.min()) / 2 / H)


@pytest.mark.parametrize("name", FRAMED)
def test_the_camera_frames_the_moving_subject(name, tmp_path):
    scene = SCENES / f"{name}.yaml"
    loaded = sandbox.load_scene(scene)
    cloth = any(body.type == "cloth" for body in loaded.bodies)
    fps = 30 if loaded.trail is not None else 1
    main(["render", str(scene), "--frames", str(tmp_path), "--size", f"{W}x{H}", "--fps", str(fps),
          "--duration", "3", "--quiet", "--no-caption"])   # euler_explodes stops where it diverges
    frames = sorted(tmp_path.glob("*.png"))
    assert frames
    for k, path in enumerate(frames):
        image = iio.imread(path)
        mask = subject(image, cloth)
        assert mask.any(), f"{path.name}: the subject is not in view"
        cover, centre = cover_and_centre(mask)
        assert cover >= 0.25, f"{path.name}: the subject covers {cover:.0%} of the height"
        if loaded.trail is not None:   # the moving subject: the path and the particle
            assert warm(image).any(), f"{path.name}: no particle or trail in view"
            moving, centre = cover_and_centre(warm(image))
            assert k < fps or moving >= 0.25, f"{path.name}: the trail and particle cover {moving:.0%} of the height"
        assert max(abs(centre[0] - 0.5), abs(centre[1] - 0.5)) <= 1 / 6, f"{path.name}: off centre at {centre}"


def test_the_caption_is_legible_on_a_projector(tmp_path):
    h = 720   # GGUI's own 13 px font would be 1.8 % of it
    main(["render", str(SCENES / "cape.yaml"), "--frames", str(tmp_path), "--size", f"{2 * h}x{h}", "--fps", "1",
          "--duration", "1", "--quiet"])
    image = iio.imread(sorted(tmp_path.glob("*.png"))[0])
    corner = image[round(0.82 * h):, : h].astype(int)           # the caption's lower-left box
    text = (corner.min(axis=-1) > 200)                          # its near-white letters
    rows = np.flatnonzero(text.any(axis=1))
    assert len(rows), "no caption"
    runs = np.split(rows, np.flatnonzero(np.diff(rows) > 1) + 1)   # one run of rows a line of text
    assert len(runs) == 2
    tallest = max(len(run) for run in runs)
    assert tallest >= 0.03 * h, f"caption text {tallest} px high in a {h} px frame"


def test_a_camera_follows_only_an_obstacle_the_scene_has():
    scene = {"dt": 0.01, "bodies": [{"type": "cloth", "resolution": [4, 4]}],
             "obstacles": [{"type": "sphere", "name": "ball", "radius": 0.1}]}
    assert sandbox.load_scene({**scene, "camera": {"follow": "ball"}}).camera.follow == "ball"
    with pytest.raises(sandbox.SceneError, match=r"camera.follow: no obstacle is named 'bal' \(named obstacles: 'ball'\)"):
        sandbox.load_scene({**scene, "camera": {"follow": "bal"}})
