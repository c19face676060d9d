"""Steps per second and real-time factor of every scene in scenes/ (headless, no rendering).

Usage: python benchmarks/scene_rates.py [--arch cpu] [--steps 300] [--rounds 5] [SCENE ...]

For each scene: the median over rounds of the wall time of ``--steps`` steps, and how many
simulated seconds pass per wall-clock second (the viewer needs >= 1 to run in real time).
A figure, not a test: the machine is shared and noisy.
"""

import argparse
import statistics
import time
from pathlib import Path

import taichi as ti

import sandbox

SCENES = Path(__file__).resolve().parent.parent / "scenes"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenes", nargs="*", type=Path)
    parser.add_argument("--arch", default="cpu")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    print(f"arch={args.arch}, {args.rounds} rounds x {args.steps} steps, medians")
    print(f"{'scene':18s} {'particles':>9s} {'us/step':>9s} {'steps/s':>8s} {'real time':>10s}")
    for path in args.scenes or sorted(SCENES.glob("*.yaml")):
        sim = sandbox.Simulation(path, arch=args.arch)
        sim.step(10)  # compile
        ti.sync()
        samples = []
        for _ in range(args.rounds):
            t0 = time.perf_counter()
            try:
                sim.step(args.steps)
            except sandbox.Diverged:
                break
            ti.sync()
            samples.append((time.perf_counter() - t0) / args.steps)
        if not samples:
            print(f"{path.stem:18s} diverged (as it is meant to)" if "explodes" in path.stem else f"{path.stem}: diverged")
            continue
        step = statistics.median(samples)
        print(f"{path.stem:18s} {sim.system.n:9d} {step * 1e6:9.0f} {1 / step:8.0f} {sim.dt / step:9.2f}x")


if __name__ == "__main__":
    main()
