"""Relative costs inside the compiled step: RK4 against symplectic Euler, relaxation against
force evaluations, and the cost per particle-step from 32² to 512² cloths.

Usage: python benchmarks/costs.py [--arch cpu] [--rounds 5] [--sizes 32 64 128 256 512]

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
        scene["constraints"] = [{"type": "distance", "springs": "structural", "max_stretch": 0.01},
                                {"type": "relaxation", "iterations": iterations}]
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


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arch", default="cpu")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--sizes", type=int, nargs="+", default=[32, 64, 128, 256, 512])
    args = parser.parse_args()
    sandbox.init(args.arch, "f32")
    print(f"arch={args.arch}, f32, medians of {args.rounds} interleaved rounds")

    cape = "scenes/cape.yaml"
    t = seconds_per_step({m: sandbox.Simulation(cape, arch=args.arch, integrator=m)
                          for m in ("symplectic_euler", "rk4")}, 300, args.rounds)
    print(f"cape: rk4 step = {t['rk4'] / t['symplectic_euler']:.2f} symplectic_euler steps "
          f"({t['rk4'] * 1e6:.0f} vs {t['symplectic_euler'] * 1e6:.0f} us)")

    sims = {"euler": sandbox.Simulation(cloth(128), arch=args.arch),
            "rk4": sandbox.Simulation(cloth(128, "rk4"), arch=args.arch),
            "relax1": sandbox.Simulation(cloth(128, iterations=1), arch=args.arch),
            "relax11": sandbox.Simulation(cloth(128, iterations=11), arch=args.arch)}
    t = seconds_per_step(sims, 50, args.rounds)
    # rk4 = 4 evaluations + 4 stage updates; symplectic Euler = 1 + 1: an evaluation with its update
    evaluation = (t["rk4"] - t["euler"]) / 3
    relax10 = t["relax11"] - t["relax1"]
    print(f"128x128: rk4 step = {t['rk4'] / t['euler']:.2f} symplectic_euler steps; one force evaluation "
          f"~ {evaluation * 1e6:.0f} us; 10 relaxation passes (distance, structural) {relax10 * 1e6:.0f} us "
          f"= {relax10 / evaluation:.2f} force evaluations")

    sims = {n: sandbox.Simulation(cloth(n), arch=args.arch) for n in args.sizes}
    t = seconds_per_step(sims, 40, args.rounds)
    base = t[args.sizes[0]] / args.sizes[0] ** 2
    print(f"{'cloth':>9s} {'us/step':>9s} {'ns/particle-step':>17s} {'vs smallest':>12s}")
    for n in args.sizes:
        per = t[n] / n ** 2
        print(f"{n:4d}x{n:<4d} {t[n] * 1e6:9.0f} {per * 1e9:17.1f} {per / base:11.2f}x")


if __name__ == "__main__":
    main()
