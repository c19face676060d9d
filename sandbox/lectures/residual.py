"""Relaxation's residual: Gauss-Seidel against Jacobi, over iterations and over time.

*Against iterations*: the scene runs (with its own pass count) to the time ``at``; from that
one state, a single step is taken with ``k = 0, 1, ..., K`` passes and the residual (the
largest constraint violation, :attr:`Simulation.constraint_residual`) read after it. Every
``k`` starts from the same positions, velocities and time, and a two-step integrator (Verlet)
restarts from them, so the curves differ only in the passes. *Against time*: the scene runs
with the chosen count, the residual read once per sample. Each method is its own simulation
of the scene with ``relaxation.method`` set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..simulation import Simulation

__all__ = ["METHODS", "ResidualStudy", "study"]

METHODS = ("gauss_seidel", "jacobi")


@dataclass
class ResidualStudy:
    """One method's residuals [m]: ``by_iterations[k]`` after a step of ``k`` passes; over time."""

    method: str
    iterations: int                     # the chosen count (over time)
    at: float                           # the state's time [s] for the iterations curve
    by_iterations: list[float] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    over_time: list[float] = field(default_factory=list)


def study(sim: Simulation, at: float, max_iterations: int, duration: float, samples: int = 100) -> ResidualStudy:
    """The residual of ``sim``'s relaxation against passes (at time ``at``) and over ``duration``."""
    solver, system = sim.solver, sim.system
    chosen = solver.iterations
    result = ResidualStudy(solver.method, chosen, at)
    sim.reset()
    sim.step(max(0, math.ceil(at / sim.dt - 1e-9)))
    x, v, time, steps = system.x.to_numpy(), system.v.to_numpy(), system.time, sim.steps
    try:
        for k in range(max_iterations + 1):
            system.x.from_numpy(x)
            system.v.from_numpy(v)
            system.time, sim.steps = time, steps
            sim.integrator.reset()
            solver.iterations = k
            sim.step(1)
            result.by_iterations.append(sim.constraint_residual)
    finally:
        solver.iterations = chosen
    sim.reset()
    total = max(1, math.ceil(duration / sim.dt - 1e-9))
    every = max(1, total // samples)
    done = 0
    while done < total:
        n = min(every, total - done)
        sim.step(n)
        done += n
        result.times.append(sim.time)
        result.over_time.append(sim.constraint_residual)
    sim.check_divergence()
    return result


def write_csv(path, studies: list[ResidualStudy]) -> None:
    """Rows ``method, kind, x, residual_m``: kind ``iterations`` (x: passes) or ``time`` (x: seconds)."""
    import csv

    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["method", "kind", "x", "residual_m"])
        for s in studies:
            out.writerows([s.method, "iterations", k, repr(r)] for k, r in enumerate(s.by_iterations))
            out.writerows([s.method, "time", repr(t), repr(r)] for t, r in zip(s.times, s.over_time))


def plot(path, studies: list[ResidualStudy], title: str) -> None:
    """Two panels: residual against passes (log), and over time for the chosen count."""
    from .common import require

    matplotlib = require("matplotlib", "plots", "the residual plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.2))
    for s, colour in zip(studies, ("C0", "C3")):
        name = s.method.replace("_", "-").title()
        left.semilogy(range(len(s.by_iterations)), np.maximum(s.by_iterations, 1e-12), "o-", ms=3,
                      color=colour, label=name)
        right.plot(s.times, s.over_time, color=colour, label=f"{name}, {s.iterations} passes")
    left.set(xlabel="passes in the step", ylabel="residual: largest violation [m]",
             title=f"one step from the state at t = {studies[0].at:g} s")
    right.set(xlabel="time [s]", ylabel="residual after the step [m]", title="over time")
    for ax in (left, right):
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=9)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
