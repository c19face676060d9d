"""Relative costs inside the compiled step: RK4 and backward Euler against symplectic Euler,
self-collision against none, relaxation against force evaluations, and the cost per
particle-step from 32² to 512² cloths.

Usage: python benchmarks/costs.py [--arch cpu] [--rounds 5] [--sizes 32 64 128 256 512]
       [--steps 40] [--parts rk4 implicit self_collision relaxation sizes]

``--steps``: the steps of one ``Simulation.step`` call in the sizes part (40, about a frame of the
128² cloth). Each call also pays its host work and launch (about 25 us on the 2-core VM), and
the small cloths start each call with caches that the other sizes' calls cooled: ``--steps 400``
leaves the step's own cost.

Every figure is a median over interleaved rounds of the candidates it compares, in one
process; ratios are of medians measured in the same run. A figure, not a test: the machine
is shared and noisy.
"""

import argparse
import statistics
import time

import taichi as ti

import sandbox


def cloth(n: int, integrator: str = "symplectic_euler", iterations: int | None = None) -> dict:
    family = {"ks": 3e4, "kd": 1e4 / n, "model": "strain"}
    # dt = 4e-2 / n above 128 (the example's scaling: stiffer per length), the example's below
    scene = {"dt": 4e-2 / max(n, 128), "gravity": [0, -9.8, 0], "drag": 1.0, "integrator": integrator,
             "bodies": [{"type": "cloth", "size": [1.0, 1.0], "resolution": [n, n], "mass": float(n * n),
                         "position": [0, 0.6, 0], "orientation": "horizontal", "pins": ["top_edge"],
                         "springs": {"structural": family, "shear": family, "bending": family}}]}
    if iterations is not None:
        scene["constraints"] = [{"type": "distance", "springs": "structural", "max_stretch": 0.01}]
        scene["relaxation"] = {"iterations": iterations}
    return scene


def seconds_per_step(sims: dict, steps: int, rounds: int) -> dict:
    for sim in sims.values():
        sim.check_interval = 1 << 30
        sim.step(max(steps // 10, 1))  # compile
    ti.sync()
    samples = {k: [] for k in sims}
    for _ in range(rounds):
        for key, sim in sims.items():
            t0 = time.perf_counter()
            sim.step(steps)
            ti.sync()
            samples[key].append((time.perf_counter() - t0) / steps)
    for key, sim in sims.items():  # a blown-up state would skip the work it is timed for
        assert sim.system.state_is_finite(), f"{key}: the state is no longer finite; the figure would be wrong"
    return {k: statistics.median(v) for k, v in samples.items()}


def implicit(arch: str, rounds: int) -> None:
    """Backward Euler against symplectic Euler: a step at the scene's dt, and at 50x stiff_cloth's limit."""
    limit = 4.1e-4   # symplectic Euler's divergence on stiff_cloth (tests/test_implicit.py)
    for scene, big in (("cape", None), ("stiff_cloth", 50 * limit)):
        path = f"scenes/{scene}.yaml"
        sims = {m: sandbox.Simulation(path, arch=arch, integrator=m) for m in ("symplectic_euler", "backward_euler")}
        if big:
            sims["backward_euler_50x"] = sandbox.Simulation(path, arch=arch, integrator="backward_euler")
            sims["backward_euler_50x"].dt = big
        t = seconds_per_step(sims, 60, rounds)
        be, se = t["backward_euler"], t["symplectic_euler"]
        iterations = sims["backward_euler"].integrator.stats()["cg_iterations"]
        line = (f"{scene}: backward_euler step = {be / se:.1f} symplectic_euler steps ({be * 1e6:.0f} vs "
                f"{se * 1e6:.0f} us, {iterations} CG iterations at dt = {sims['symplectic_euler'].dt:.3g} s)")
        if big:
            b50 = t["backward_euler_50x"]
            per_second = (b50 / big) / (se / sims["symplectic_euler"].dt)
            line += (f"; at dt = {big:.3g} s (50x the limit) {b50 * 1e6:.0f} us a step, "
                     f"{sims['backward_euler_50x'].integrator.stats()['cg_iterations']} CG iterations: "
                     f"a simulated second costs {per_second:.2f} x symplectic_euler's at the scene's dt")
        print(line, flush=True)


def self_collision(arch: str, rounds: int) -> None:
    """cloth_heap with and without its self_collision entry: while it folds, and in the heap."""
    import yaml

    scene = yaml.safe_load(open("scenes/cloth_heap.yaml"))
    without = dict(scene, constraints=[])
    for phase, t0 in (("folding", 0.3), ("in the heap", 2.5)):
        sims = {"with": sandbox.Simulation(scene, arch=arch), "without": sandbox.Simulation(without, arch=arch)}
        for sim in sims.values():
            sim.step(round(t0 / sim.dt))
        t = seconds_per_step(sims, 100, rounds)
        builds = sims["with"].solver.constraints[0].builds[None]
        print(f"cloth_heap {phase} (from t = {t0} s): self_collision step = {t['with'] / t['without']:.2f} steps "
              f"without it ({t['with'] * 1e6:.0f} vs {t['without'] * 1e6:.0f} us; {builds} contact-list builds "
              f"in {sims['with'].steps} steps)", flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arch", default="cpu")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--sizes", type=int, nargs="+", default=[32, 64, 128, 256, 512])
    parser.add_argument("--steps", type=int, default=40, help="steps a call in the sizes part")
    parser.add_argument("--parts", nargs="+", default=["rk4", "implicit", "self_collision", "relaxation", "sizes"],
                        choices=["rk4", "implicit", "self_collision", "relaxation", "sizes"])
    args = parser.parse_args()
    sandbox.init(args.arch, "f32")
    print(f"arch={args.arch}, f32, medians of {args.rounds} interleaved rounds")

    if "rk4" in args.parts:
        cape = "scenes/cape.yaml"
        t = seconds_per_step({m: sandbox.Simulation(cape, arch=args.arch, integrator=m)
                              for m in ("symplectic_euler", "rk4")}, 300, args.rounds)
        print(f"cape: rk4 step = {t['rk4'] / t['symplectic_euler']:.2f} symplectic_euler steps "
              f"({t['rk4'] * 1e6:.0f} vs {t['symplectic_euler'] * 1e6:.0f} us)")
    if "implicit" in args.parts:
        implicit(args.arch, args.rounds)
    if "self_collision" in args.parts:
        self_collision(args.arch, args.rounds)
    if "relaxation" in args.parts:
        relaxation(args.arch, args.rounds)
    if "sizes" in args.parts:
        sizes(args.arch, args.rounds, args.sizes, args.steps)


def relaxation(arch: str, rounds: int) -> None:
    sims = {"euler": sandbox.Simulation(cloth(128), arch=arch),
            "rk4": sandbox.Simulation(cloth(128, "rk4"), arch=arch),
            "relax1": sandbox.Simulation(cloth(128, iterations=1), arch=arch),
            "relax11": sandbox.Simulation(cloth(128, iterations=11), arch=arch)}
    t = seconds_per_step(sims, 50, rounds)
    # rk4 = 4 evaluations + 4 stage updates; symplectic Euler = 1 + 1: an evaluation with its update
    evaluation = (t["rk4"] - t["euler"]) / 3
    relax10 = t["relax11"] - t["relax1"]
    print(f"128x128: rk4 step = {t['rk4'] / t['euler']:.2f} symplectic_euler steps; one force evaluation "
          f"~ {evaluation * 1e6:.0f} us; 10 relaxation passes (distance, structural) {relax10 * 1e6:.0f} us "
          f"= {relax10 / evaluation:.2f} force evaluations")


def sizes(arch: str, rounds: int, sizes: list[int], steps: int) -> None:
    sims = {n: sandbox.Simulation(cloth(n), arch=arch) for n in sizes}
    t = seconds_per_step(sims, steps, rounds)
    print(f"{steps} steps a call")
    base = t[sizes[0]] / sizes[0] ** 2
    print(f"{'cloth':>9s} {'us/step':>9s} {'ns/particle-step':>17s} {'vs smallest':>12s}")
    for n in sizes:
        per = t[n] / n ** 2
        print(f"{n:4d}x{n:<4d} {t[n] * 1e6:9.0f} {per * 1e9:17.1f} {per / base:11.2f}x")


if __name__ == "__main__":
    main()
