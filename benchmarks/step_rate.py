"""Substeps per second for a 128×128 cloth with a ball, against Taichi's own cloth example.

The baseline is the physics of ``taichi/examples/ggui_examples/mass_spring_3d_ggui.py``
as shipped in the installed wheel: its source is read, cut before the rendering
part, and its ``substep()`` kernel is timed on the same arch, in the same run.
cloth-sandbox then runs the same cloth (128×128 particles of 1 kg, strain
springs ks = 3e4 to the 12 neighbours |di| + |dj| <= 2, dampers
kd = 1e4 / 128, linear drag 1, dt = 4e-2 / 128) and the example's ball
(radius 0.3 at the origin: one projection pass a step, no repulsion, no friction;
the example projects velocities once a substep) through its
plugin architecture, with each integrator named on the command line, as a
``type: cloth`` body (the grid path) and, with ``--particles``, as the same
cloth spelled out as a ``type: particles`` body (the general CSR path).
``--no-ball`` drops the ball on both sides.

Usage: python benchmarks/step_rate.py [--arch cpu] [--integrators symplectic_euler rk4]
       [--rounds 9] [--steps 200] [--particles] [--no-ball] [--separate]

Rounds of ``--steps`` substeps alternate between the baseline and each
candidate; it prints each one's median, min and max substeps/s and the median
over rounds of its ratio to the baseline round next to it. ``--separate`` runs
every candidate in a process of its own (started once, driven round by round),
so no candidate shares Taichi's runtime with another. A figure, not a test:
the machine is shared and noisy.

In one process the baseline shares cloth-sandbox's Taichi runtime and its settings
(``sandbox.runtime.CFG_OPTIMIZATION`` off, Taichi's control-flow-graph passes); with
``--separate`` it runs under Taichi's defaults, as the example does: that is the fair figure.

Note: run as a script, the example picks ``ti.vulkan`` whenever Taichi was built
with Vulkan (the wheel is), which on a machine without a GPU is Mesa's lavapipe
and several times slower than ``ti.cpu``; this benchmark runs it on ``--arch``.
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


def sandbox_scene(integrator: str, ball: bool = True, particles: bool = False) -> dict:
    family = {"ks": 3e4, "kd": 1e4 / N, "model": "strain"}
    cloth = {"type": "cloth", "size": [1.0 - 1.0 / N, 1.0 - 1.0 / N], "resolution": [N, N],
             "mass": float(N * N), "position": [0, 0.6, 0], "orientation": "horizontal",
             "springs": {"structural": family, "shear": family, "bending": family}}
    scene = {"dt": DT, "gravity": [0, -9.8, 0], "drag": 1.0, "integrator": integrator, "bodies": [cloth]}
    if ball:  # one projection a step, as the example treats the ball once a substep
        scene["obstacles"] = [{"type": "sphere", "center": [0, 0, 0], "radius": 0.3, "margin": 0.0,
                               "stiffness": 0.0, "damping": 0.0, "friction": 0.0}]
        scene["relaxation"] = {"iterations": 1}
    if particles:  # the same particles and springs, as an explicit body
        from sandbox.build import build_arrays
        arrays = build_arrays(sandbox.load_scene(scene))
        scene["bodies"] = [{"type": "particles",
                            "particles": [{"position": p.tolist(), "mass": 1.0} for p in arrays.positions],
                            "springs": [{"i": int(i), "j": int(j), "ks": 3e4, "kd": 1e4 / N, "model": "strain",
                                         "rest_length": float(r)}
                                        for (i, j), r in zip(arrays.springs, arrays.rest_lengths)]}]
    return scene


def timed(run, steps: int) -> float:
    """Substeps per second of one round of ``steps`` substeps."""
    t0 = time.perf_counter()
    run(steps)
    ti.sync()
    return steps / (time.perf_counter() - t0)


def make_run(label: str, arch: str, ball: bool, own_runtime: bool = False):
    """A function of ``steps`` that runs one candidate (in this process).

    ``own_runtime``: the baseline gets ``ti.init`` as the example calls it (Taichi's defaults),
    not cloth-sandbox's runtime, whose settings (no control-flow-graph IR passes) might slow it.
    """
    if own_runtime and label == "taichi example (baseline)":
        ti.init(arch=getattr(ti, arch), log_level=ti.WARN)
    else:
        runtime.init(arch, "f32")
    if label == "taichi example (baseline)":
        substep = example_substep()

        def run_example(steps):
            for _ in range(steps):
                substep()
        return run_example
    name, particles = label.split()[1], "particles" in label
    sim = sandbox.Simulation(sandbox_scene(name, ball, particles), arch=arch)
    sim.check_interval = 1 << 30  # time the physics only
    return sim.step


def worker(label: str, arch: str, ball: bool, steps: int, connection) -> None:
    run = make_run(label, arch, ball, own_runtime=True)
    timed(run, steps)  # compile and warm up
    connection.send("ready")
    while connection.recv():
        connection.send(timed(run, steps))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arch", default="cpu")
    parser.add_argument("--integrators", nargs="+", default=["symplectic_euler", "rk4"])
    parser.add_argument("--rounds", type=int, default=9)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--particles", action="store_true", help="also the cloth as a particles body")
    parser.add_argument("--no-ball", dest="ball", action="store_false", help="no ball on either side")
    parser.add_argument("--separate", action="store_true", help="every candidate in its own process")
    args = parser.parse_args()

    labels = ["taichi example (baseline)"] + [f"cloth-sandbox {name}" for name in args.integrators]
    if args.particles:
        labels.append(f"cloth-sandbox {args.integrators[0]} particles")
    if args.separate:
        import multiprocessing as mp

        context = mp.get_context("spawn")
        pipes = {}
        for label in labels:
            ours, theirs = context.Pipe()
            context.Process(target=worker, args=(label, args.arch, args.ball, args.steps, theirs), daemon=True).start()
            pipes[label] = ours
        for pipe in pipes.values():
            assert pipe.recv() == "ready"

        def round_of(label):
            pipes[label].send(True)
            return pipes[label].recv()
        backend = args.arch
    else:
        backend = runtime.init(args.arch, "f32")
        runs = {label: make_run(label, args.arch, args.ball) for label in labels}
        for run in runs.values():  # compile and warm up
            timed(run, args.steps)

        def round_of(label):
            return timed(runs[label], args.steps)
    # interleaved rounds: a slow spell of the shared machine hits every candidate alike
    samples = {label: [] for label in labels}
    for _ in range(args.rounds):
        for label in labels:
            samples[label].append(round_of(label))
    if args.separate:
        for pipe in pipes.values():
            pipe.send(False)
    base = samples["taichi example (baseline)"]
    where = "separate processes" if args.separate else "one process"
    print(f"arch={args.arch} ({backend}), 128x128 cloth, {'with' if args.ball else 'without'} the ball, {where}, "
          f"{args.rounds} interleaved rounds x {args.steps} substeps")
    print(f"{'':42s} {'median':>9s} {'min':>9s} {'max':>9s}  ratio to baseline (median of rounds)")
    for label, rates in samples.items():
        ratio = statistics.median(r / b for r, b in zip(rates, base))
        print(f"{label:42s} {statistics.median(rates):9.0f} {min(rates):9.0f} {max(rates):9.0f}  {ratio:.2f}x")


if __name__ == "__main__":
    main()
