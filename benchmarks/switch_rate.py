"""Switching the integrator live: the time from ``set_integrator`` to the end of the next frame.

A switch recompiles the simulation's frame kernel. With Taichi's offline cache warm that is
Taichi's Python frontend plus loading the cached binary. Taichi writes its offline cache when a
process ends, so each measurement is a process of its own: a first one fills the cache, then
``--rounds`` pairs alternate a process as shipped and one where Taichi formats every source
position anew (no :func:`sandbox.kernels.memoise_source_positions`), the baseline of the same
run. Each process switches to every integrator in turn (alternating with symplectic Euler, the
scene's own) and times the switch plus one frame; the medians over processes are printed, with
the build of the simulation and its first frame, and the slowest switch back to symplectic Euler
(the simulation kept it with its compiled step, so that switch compiles nothing).

    python benchmarks/switch_rate.py [--scene scenes/cape.yaml] [--rounds 3] [--arch cpu]

Target (issue 8): under a second with a warm cache.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def measure(scene: str, arch: str, memoise: bool) -> dict:
    sys.path.insert(0, str(ROOT))
    import sandbox.runtime

    if not memoise:
        sandbox.runtime.memoise_source_positions = lambda: False
    import sandbox

    t = time.perf_counter()
    sim = sandbox.Simulation(scene, arch=arch)
    frame = max(1, round(1 / (60 * sim.dt)))
    sim.step(frame)
    first = time.perf_counter() - t
    times, backs = {"first": first}, []
    for name in sandbox.integrators():
        for target in (name, "symplectic_euler"):
            t = time.perf_counter()
            sim.set_integrator(target)
            sim.step(frame)
            seconds = time.perf_counter() - t
            if target == "symplectic_euler":
                backs.append(seconds)
            else:
                times[target] = seconds
    times["back"] = max(backs)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default=str(ROOT / "scenes" / "cape.yaml"))
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--arch", default="cpu")
    parser.add_argument("--child", choices=["memoised", "plain"], help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(measure(args.scene, args.arch, args.child == "memoised")))
        return
    def child(mode: str) -> dict:
        out = subprocess.run([sys.executable, __file__, "--scene", args.scene, "--arch", args.arch, "--child", mode],
                             capture_output=True, text=True, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])

    child("memoised")   # fills Taichi's offline cache
    runs = {"memoised": [], "plain": []}
    for _ in range(args.rounds):
        for mode in runs:
            runs[mode].append(child(mode))
    results = {mode: {key: statistics.median(r[key] for r in rs) for key in rs[0]} for mode, rs in runs.items()}
    print(f"{Path(args.scene).stem}, arch={args.arch}, warm offline cache, median of {args.rounds} processes: "
          "a switch + one frame [s]")
    print(f"{'integrator':18} {'memoised':>9} {'plain':>9} {'ratio':>6}")
    for name in results["memoised"]:
        a, b = results["memoised"][name], results["plain"][name]
        label = {"first": "build + frame", "back": "switch back (max)"}.get(name, name)
        print(f"{label:18} {a:9.2f} {b:9.2f} {b / a:6.2f}")


if __name__ == "__main__":
    main()
