"""Regenerate the README's figures from real renders, so they cannot go stale.

Usage: python docs/figures.py [--only NAME ...]

- ``docs/viewer.png``: the interactive viewer on the default cape, 2.5 s in (under a virtual
  X display, Xvfb, when there is none; needs the packages the viewer tests need);
- ``docs/cape.png``: a frame of the default video (``cloth-sandbox render``) at t = 3 s;
- ``docs/scenes.png``: every library scene at t = 2 s of its default render, as a contact sheet.

Each figure is what the command line produces, at the README's size; nothing is retouched.
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import imageio.v3 as iio
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DOCS, SCENES = ROOT / "docs", ROOT / "scenes"


def cli(*args, env=None) -> None:
    subprocess.run([sys.executable, "-m", "sandbox", *map(str, args)], cwd=ROOT, check=True,
                   env={**os.environ, "XDG_RUNTIME_DIR": os.environ.get("XDG_RUNTIME_DIR", "/tmp"), **(env or {})})


def frame_at(scene: Path, t: float, size: str, folder: Path) -> np.ndarray:
    """The default render's frame at time ``t`` [s] (rendered at 10 fps up to it)."""
    shutil.rmtree(folder, ignore_errors=True)
    cli("render", scene, "--frames", folder, "--size", size, "--fps", 10, "--duration", t + 0.1, "--quiet")
    return iio.imread(sorted(folder.glob("frame_*.png"))[round(t * 10)])


def viewer(out: Path) -> None:
    env, xvfb = {}, None
    if not os.environ.get("DISPLAY"):
        n = next(n for n in range(120, 200) if not Path(f"/tmp/.X11-unix/X{n}").exists())
        xvfb = subprocess.Popen(["Xvfb", f":{n}", "-screen", "0", "1280x720x24", "-nolisten", "tcp"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        while not Path(f"/tmp/.X11-unix/X{n}").exists():
            time.sleep(0.05)
        env["DISPLAY"] = f":{n}"
    try:
        with tempfile.TemporaryDirectory() as tmp:  # GGUI writes imgui.ini into the working folder
            shot = Path(tmp) / "viewer.png"
            # --fps 20: every frame advances 1/20 s, however slow a software renderer draws it
            cli("view", SCENES / "cape.yaml", "--size", "1280x720", "--fps", 20, "--quit-after", 2.5,
                "--screenshot", shot, env=env)
            shutil.copyfile(shot, out)
    finally:
        if xvfb is not None:
            xvfb.terminate()
            xvfb.wait(10)


def still(out: Path) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        iio.imwrite(out, frame_at(SCENES / "cape.yaml", 3.0, "1280x720", Path(tmp) / "frames"))


def contact_sheet(out: Path, columns: int = 4, size=(320, 180)) -> None:
    tiles = []
    with tempfile.TemporaryDirectory() as tmp:
        for scene in sorted(SCENES.glob("*.yaml")):
            t = 0.3 if "explodes" in scene.stem else 2.0  # euler_explodes is gone by 0.5 s
            tiles.append(frame_at(scene, t, f"{size[0]}x{size[1]}", Path(tmp) / scene.stem))
    rows = -(-len(tiles) // columns)
    sheet = np.full((rows * size[1], columns * size[0], 3), (28, 31, 38), np.uint8)  # the background
    for k, tile in enumerate(tiles):
        r, c = divmod(k, columns)
        sheet[r * size[1]:(r + 1) * size[1], c * size[0]:(c + 1) * size[0]] = tile
    iio.imwrite(out, sheet)


FIGURES = {"viewer": viewer, "cape": still, "scenes": contact_sheet}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", choices=sorted(FIGURES), default=sorted(FIGURES))
    for name in parser.parse_args().only:
        FIGURES[name](DOCS / f"{name}.png")
        print(f"wrote docs/{name}.png")


if __name__ == "__main__":
    main()
