"""Substeps per second for a 128×128 cloth, against Taichi's own cloth example.

The baseline is the physics of ``taichi/examples/ggui_examples/mass_spring_3d_ggui.py``
as shipped in the installed wheel: its source is read, cut before the rendering
part, and its ``substep()`` kernel is timed on the same arch, in the same run.
cloth-sandbox then runs the same cloth (128×128 particles of 1 kg, strain
springs ks = 3e4 to the 12 neighbours |di| + |dj| <= 2, dampers
kd = 1e4 / 128, linear drag 1, dt = 4e-2 / 128) through its plugin
architecture, with each integrator named on the command line. The example
also projects velocities against a ball in the same kernel; cloth-sandbox runs
here without obstacles, which slightly favours it.

Usage: python benchmarks/step_rate.py [--arch cpu] [--integrators symplectic_euler rk4]
       [--rounds 9] [--steps 200]

Rounds of ``--steps`` substeps alternate between the baseline and each
candidate; it prints each one's median, min and max substeps/s and the median
over rounds of its ratio to the baseline round next to it. A figure, not a
test: the machine is shared and noisy.
"""

import argparse
import os
import statistics
import time

import taichi as ti

import sandbox
from sandbox import runtime

N = 128
DT = 4e-2 / N


def example_substep():
    """The wheel's example physics, executed from its own source file."""
    path = os.path.join(os.path.dirname(ti.__file__), "examples", "ggui_examples", "mass_spring_3d_ggui.py")
    with open(path, encoding="utf-8") as file:
        source = file.read()
    physics = source.split("@ti.kernel\ndef update_vertices")[0]
    # Taichi re-reads kernel source by line number: blank out lines, never remove them
    physics = "\n".join("" if line.startswith(("arch =", "ti.init(")) else line for line in physics.splitlines())
    namespace = {"__name__": "mass_spring_3d_ggui"}
    exec(compile(physics, path, "exec"), namespace)
    namespace["initialize_mass_points"]()
    assert namespace["n"] == N and abs(namespace["dt"] - DT) < 1e-12, "the example changed; update the benchmark"
    return namespace["substep"]


def sandbox_scene(integrator: str) -> dict:
    family = {"ks": 3e4, "kd": 1e4 / N, "model": "strain"}
    return {
        "dt": DT, "gravity": [0, -9.8, 0], "drag": 1.0, "integrator": integrator,
        "bodies": [{"type": "cloth", "size": [1.0 - 1.0 / N, 1.0 - 1.0 / N], "resolution": [N, N],
                    "mass": float(N * N), "position": [0, 0.6, 0], "orientation": "horizontal",
                    "springs": {"structural": family, "shear": family, "bending": family}}],
    }


def timed(run, steps: int) -> float:
    """Substeps per second of one round of ``steps`` substeps."""
    t0 = time.perf_counter()
    run(steps)
    ti.sync()
    return steps / (time.perf_counter() - t0)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arch", default="cpu")
    parser.add_argument("--integrators", nargs="+", default=["symplectic_euler", "rk4"])
    parser.add_argument("--rounds", type=int, default=9)
    parser.add_argument("--steps", type=int, default=200)
    args = parser.parse_args()

    backend = runtime.init(args.arch, "f32")
    substep = example_substep()

    def run_example(steps):
        for _ in range(steps):
            substep()

    runs = {"taichi example (baseline)": run_example}
    for name in args.integrators:
        sim = sandbox.Simulation(sandbox_scene(name), arch=args.arch)
        sim.check_interval = 1 << 30  # time the physics only
        runs[f"cloth-sandbox {name}"] = sim.step
    for run in runs.values():  # compile and warm up
        timed(run, args.steps)
    # interleaved rounds: a slow spell of the shared machine hits every candidate alike
    samples = {label: [] for label in runs}
    for _ in range(args.rounds):
        for label, run in runs.items():
            samples[label].append(timed(run, args.steps))
    base = samples["taichi example (baseline)"]
    print(f"arch={args.arch} ({backend}), 128x128 cloth, {args.rounds} interleaved rounds x {args.steps} substeps")
    print(f"{'':32s} {'median':>9s} {'min':>9s} {'max':>9s}  ratio to baseline (median of rounds)")
    for label, rates in samples.items():
        ratio = statistics.median(r / b for r, b in zip(rates, base))
        print(f"{label:32s} {statistics.median(rates):9.0f} {min(rates):9.0f} {max(rates):9.0f}  {ratio:.2f}x")


if __name__ == "__main__":
    main()
