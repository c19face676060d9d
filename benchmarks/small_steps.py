"""Small steps (issue 15): n substeps x 1 iteration against 1 step x n iterations, at equal cost.

Usage: python benchmarks/small_steps.py [--n 1 2 5 10 20 50] [--duration 2] [--arch cpu] [--plot OUT.png]

A 20 x 20 cloth (1 m, 0.5 kg, springs almost without stiffness and without dampers) starts
level, held at two corners, and falls for ``--duration`` seconds at 60 frames a second.
Each frame spends n relaxation passes either as n substeps of one pass each ("small
steps", Macklin et al., "Small steps in physics simulation", SCA 2019) or as one step of
n passes (the lecture's iterated relaxation). Both constraints are shown: the plain
distance projection (rigid) and xpbd with compliance 1e-4 m/N (1e4 N/m) on the structural
and 1e-3 m/N on the shear springs. Printed per row: the structural springs' mean and
largest strain at the end, and the change of total mechanical energy (kinetic +
gravitational + springs + xpbd's compliance energy sum C^2 / (2 alpha)) from the start:
with no dampers and no drag, what is lost is numerical damping, and what xpbd gains with
few passes is the energy of pairs stretched far past what their compliance allows (the
cloth is under-resolved: it stretches like rubber). ms/frame, the wall time of a run per
frame, is a figure on a shared machine, not a measurement to quote; the passes are equal,
the substeps also cost n force evaluations.
"""

import argparse
import time

import numpy as np

import sandbox

FPS = 60.0
COMPLIANCE = {"structural": 1e-4, "shear": 1e-3}


def cloth(kind: str) -> dict:
    constraint = ({"type": "distance", "springs": ["structural", "shear"]} if kind == "distance"
                  else {"type": "xpbd", "compliance": COMPLIANCE})
    weak = {"ks": 0.01, "kd": 0.0}
    return {"dt": 1 / FPS, "integrator": "symplectic_euler",
            "bodies": [{"type": "cloth", "size": [1.0, 1.0], "resolution": [20, 20], "mass": 0.5,
                        "position": [0.0, 1.5, 0.5], "orientation": "horizontal", "pins": ["top_left", "top_right"],
                        "springs": {"structural": weak, "shear": weak, "bending": {"ks": 0.5, "kd": 0.0}}}],
            "constraints": [constraint]}


def mechanical_energy(sim) -> float:
    e = sim.energy()
    stored = sum(c.compliance_energy() for c in sim.solver.constraints if hasattr(c, "compliance_energy"))
    return e["kinetic"] + e["gravity"] + e["spring"] + stored


def run(sim, substeps: int, iterations: int, duration: float) -> dict:
    sim.reset()
    sim.dt, sim.solver.iterations = 1 / (FPS * substeps), iterations
    e0 = mechanical_energy(sim)
    frames = int(round(duration * FPS))
    t0 = time.perf_counter()
    sim.step(frames * substeps)
    wall = time.perf_counter() - t0
    arrays = sim.system.arrays
    x = sim.positions()
    structural = arrays.family == 0
    pairs = arrays.springs[structural]
    strain = np.abs(np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1) / arrays.rest_lengths[structural] - 1)
    return {"mean": strain.mean(), "max": strain.max(), "dE": mechanical_energy(sim) - e0,
            "ms_per_frame": 1e3 * wall / frames}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[1, 2, 5, 10, 20, 50])
    parser.add_argument("--duration", type=float, default=2.0, help="simulated seconds (2)")
    parser.add_argument("--arch", default="cpu")
    parser.add_argument("--plot", metavar="OUT.png", help="also plot strain and energy against n (matplotlib)")
    args = parser.parse_args()
    results = {}
    print(f"cloth 20x20, {args.duration:g} s at {FPS:g} frames/s; strain of the structural springs, "
          f"dE: total mechanical energy at the end minus at the start [J] (m g over the cloth's 1 m: 4.9 J)")
    for kind in ("distance", "xpbd"):
        sim = sandbox.Simulation(cloth(kind), arch=args.arch, precision="f64")
        sim.check_interval = 1 << 30
        run(sim, 1, 1, 1 / FPS)  # compile
        label = "distance (rigid)" if kind == "distance" else f"xpbd, compliance {COMPLIANCE} m/N"
        print(f"\n{label}")
        print(f"{'n':>4} | {'n substeps x 1 iteration':^40} | {'1 step x n iterations':^40}")
        print(f"{'':>4} | {'mean':>9} {'max':>9} {'dE [J]':>9} {'ms/frame':>9} "
              f"| {'mean':>9} {'max':>9} {'dE [J]':>9} {'ms/frame':>9}")
        for n in args.n:
            small, big = run(sim, n, 1, args.duration), run(sim, 1, n, args.duration)
            results[kind, "n x 1", n], results[kind, "1 x n", n] = small, big
            cells = [f"{r['mean']:9.2e} {r['max']:9.2e} {r['dE']:9.3f} {r['ms_per_frame']:9.2f}" for r in (small, big)]
            print(f"{n:>4} | {cells[0]} | {cells[1]}")
    if args.plot:
        plot(args.plot, results, args.n)


def plot(path: str, results: dict, ns: list[int]) -> None:
    """Mean strain and energy change against the passes a frame, one line per constraint and split."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (strain, energy) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for kind in ("distance", "xpbd"):
        for split, style in (("n x 1", "-"), ("1 x n", "--")):
            label = f"{kind}, {'n substeps x 1 iteration' if split == 'n x 1' else '1 step x n iterations'}"
            rows = [results[kind, split, n] for n in ns]
            strain.loglog(ns, [r["mean"] for r in rows], style, marker="o", label=label)
            energy.semilogx(ns, [r["dE"] for r in rows], style, marker="o", label=label)
    strain.set(xlabel="relaxation passes a frame (n)", ylabel="mean structural strain", title="strain at 2 s")
    energy.set(xlabel="relaxation passes a frame (n)", ylabel="energy change [J]", title="energy change",
               ylim=(-5, 5))
    strain.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
