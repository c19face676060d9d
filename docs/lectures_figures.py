"""Regenerate the lecture stills and tables of README.md and docs/lectures.md.

    python docs/lectures_figures.py          # from the repository root, about two minutes

Every picture is an output of the command docs/lectures.md shows for it (a still is the last
frame of the video); nothing is drawn by hand. Writes docs/lectures/*.png and *.txt.
"""

import contextlib
import io
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = Path("docs") / "lectures"  # paths relative to the root, as the tables print them
SCENES = Path("scenes")
sys.path.insert(0, str(ROOT))
os.chdir(ROOT)
os.environ.setdefault("XDG_RUNTIME_DIR", "/tmp")


def run(*argv) -> str:
    """``cloth-sandbox ARGV``; its printed output (it must succeed)."""
    import taichi  # noqa: F401  imported before the redirect (under one it logs a line about it)

    from sandbox.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main([str(a) for a in argv])
    if code != 0:
        raise SystemExit(f"cloth-sandbox {' '.join(map(str, argv))} failed with exit code {code}")
    return out.getvalue()


def last_frame(video: Path, png: Path) -> None:
    import imageio.v3 as iio

    iio.imwrite(png, iio.imread(video, index=None)[-1])


def small_steps() -> None:
    """benchmarks/small_steps.py's table and plot (a script, not a command: it compares set-ups)."""
    import subprocess

    table = subprocess.run([sys.executable, "benchmarks/small_steps.py", "--plot", str(OUT / "small_steps.png")],
                           check=True, capture_output=True, text=True).stdout
    lines = [line for line in table.splitlines() if not line.startswith("wrote ")]
    (OUT / "small_steps.txt").write_text("\n".join(lines).strip() + "\n")


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        video = Path(tmp) / "compare.mp4"
        run("compare", SCENES / "euler_spiral.yaml", "-o", video, "--duration", "6", "--size", "960x540",
            "--trail", "1", "--quiet")
        last_frame(video, OUT / "compare.png")
    run("energy", SCENES / "euler_spiral.yaml", "--duration", "10", "-o", OUT / "energy.png")
    run("residual", SCENES / "rope.yaml", "-o", OUT / "residual.png")
    tables = [run("stability", SCENES / "linear_oscillator.yaml", "--duration", "400"),
              run("stability", SCENES / "linear_oscillator.yaml", "--duration", "400", "--integrators",
                  "explicit_euler", "--set", "bodies.0.springs.0.kd=16"),
              run("stability", SCENES / "linear_oscillator.yaml", "--duration", "400", "--integrators",
                  "symplectic_euler,rk4", "--sweep", "bodies.0.springs.0.ks=100,400,1600", "--jobs", "1")]
    (OUT / "stability.txt").write_text("\n\n".join(t.strip() for t in tables) + "\n")
    small_steps()
    for name in ("compare.png", "energy.png", "residual.png", "stability.txt", "small_steps.png",
                 "small_steps.txt"):
        print(f"wrote {OUT / name}")


if __name__ == "__main__":
    main()
