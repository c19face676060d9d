"""Energy over time per integrator, with the energy that dampers and drag remove, so the budget closes.

Along a run the kinetic, gravitational and spring energy are sampled (one reduction each
sample, :meth:`ParticleSystem.energy`), and the power the dissipative forces take out,

    P = sum over springs of kd ((v_j - v_i) . r)^2  +  sum over free particles of drag |v|^2   [W],

is integrated every step with the trapezoidal rule into ``dissipated`` [J]. Without other
sources or sinks ``total + dissipated`` stays at its initial value to the integrator's accuracy
(plus the rule's O(dt^2)). Wind, moving pins and obstacles do work, and constraint projection,
collisions and friction remove energy that is not counted here; on such scenes the
budget's drift is what they did.
"""

import math
from dataclasses import dataclass, field

import numpy as np
import taichi as ti

from ..simulation import Diverged, Simulation

__all__ = ["EnergySeries", "record_energy", "TERMS", "write_csv", "plot"]

#: the columns of a series, in order
TERMS = ("kinetic", "gravity", "spring", "total", "dissipated", "budget")


@ti.kernel
def _dissipation_power(x: ti.template(), v: ti.template(), springs: ti.template(), count: ti.i32,
                       inv_mass: ti.template(), drag: ti.f64, out: ti.types.ndarray()):
    # an ndarray out, not a return type, so that f64 stays f64 whatever the precision at import
    power = 0.0
    for s in range(count):
        record = springs[s]
        d = x[record.j] - x[record.i]
        length2 = d.norm_sqr()
        if length2 > 1e-24:  # the force's own rule: coincident ends have no damper force
            rate = (v[record.j] - v[record.i]).dot(d) / ti.sqrt(length2)
            power += record.kd * rate * rate
    for p in v:
        if inv_mass[p] > 0:
            power += drag * v[p].norm_sqr()
    out[0] = power


def dissipation_power(system) -> float:
    """What dampers and drag take out of ``system`` now [W]."""
    out = np.zeros(1, dtype=np.float64)
    _dissipation_power(system.x, system.v, system.springs, system.n_springs, system.inv_mass,
                       float(system.drag), out)
    return float(out[0])


@dataclass
class EnergySeries:
    """One integrator's samples: ``times`` [s] and a column [J] per term of :data:`TERMS`.

    Attributes:
        diverged: the time [s] of the check that found it diverged, None if it ran to the end.
    """

    integrator: str
    dt: float
    times: list[float] = field(default_factory=list)
    rows: list[tuple[float, ...]] = field(default_factory=list)
    diverged: float | None = None

    def column(self, term: str) -> np.ndarray:
        return np.array([row[TERMS.index(term)] for row in self.rows])

    def budget_drift(self) -> float:
        """The largest ``|budget(t) - budget(0)|`` [J]."""
        budget = self.column("budget")
        return float(np.max(np.abs(budget - budget[0]))) if len(budget) else math.nan


def record_energy(sim: Simulation, duration: float, samples: int = 200) -> EnergySeries:
    """Run ``sim`` from its start for ``duration`` [s], sampling the energy ``samples`` times.

    Steps one at a time (the dissipated power is integrated every step), so it suits the
    small scenes of a lecture; a cloth of 32 x 32 takes a few seconds per simulated second.
    """
    sim.reset()
    system, dt = sim.system, sim.dt
    steps = max(1, math.ceil(duration / dt - 1e-9))
    every = max(1, steps // samples)
    series = EnergySeries(sim.integrator_name, dt)
    dissipated, power = 0.0, dissipation_power(system)

    def sample():
        e = system.energy()
        series.times.append(system.time)
        series.rows.append((e["kinetic"], e["gravity"], e["spring"], e["total"], dissipated,
                            e["total"] + dissipated))

    sample()
    for k in range(1, steps + 1):
        try:
            sim.step(1)
            if k % every == 0 or k == steps:
                sim.check_divergence()
        except Diverged as exc:
            series.diverged = exc.time
            break
        after = dissipation_power(system)
        dissipated += 0.5 * dt * (power + after)
        power = after
        if k % every == 0 or k == steps:
            sample()
    return series


def write_csv(path, series: list[EnergySeries]) -> None:
    """One row per sample: integrator, dt, time and every term [J]."""
    import csv

    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["integrator", "dt_s", "time_s"] + [f"{term}_J" for term in TERMS])
        for s in series:
            for t, row in zip(s.times, s.rows):
                out.writerow([s.integrator, repr(s.dt), repr(t)] + [repr(value) for value in row])


def plot(path, series: list[EnergySeries], title: str) -> None:
    """One panel per integrator: every term over time; a symmetric log scale where energy explodes."""
    from .common import require

    matplotlib = require("matplotlib", "plots", "the energy plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = min(len(series), 2)
    rows = math.ceil(len(series) / columns)
    fig, axes = plt.subplots(rows, columns, figsize=(6.4 * columns, 3.6 * rows), squeeze=False,
                             sharex=True)
    styles = {"kinetic": ("C0", "-"), "gravity": ("C2", "-"), "spring": ("C1", "-"), "total": ("k", "-"),
              "dissipated": ("C3", ":"), "budget": ("C4", "--")}
    labels = {"budget": "total + dissipated"}
    for ax, s in zip(axes.flat, series):
        times = np.array(s.times)
        for term in TERMS:
            color, style = styles[term]
            ax.plot(times, s.column(term), style, color=color, lw=1.4, label=labels.get(term, term))
        start = np.abs(np.array(s.rows[0][:3])).sum() or 1.0
        if np.max(np.abs(s.column("total"))) > 100 * start:  # it explodes: a linear axis shows nothing else
            ax.set_yscale("symlog", linthresh=start)
        name = f"{s.integrator}, dt = {s.dt:g} s"
        if s.diverged is not None:
            ax.axvline(s.diverged, color="C3", lw=0.8)
            name += f": diverged at t = {s.diverged:.3g} s"
        ax.set_title(name, fontsize=10)
        ax.set_ylabel("energy [J]")
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(series):]:
        ax.axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    axes.flat[0].legend(fontsize=8, ncol=2)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
