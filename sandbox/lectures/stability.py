"""The stability finder: the largest ``dt`` at which an integrator keeps a scene bounded.

A step ``dt`` *survives* a duration ``T`` when ``ceil(T / dt)`` steps from the scene's start (at
least :data:`MIN_SHORT_STEPS` / :data:`SHORT_FRACTION`, so that a huge step is not one harmless step)
leave every position and velocity finite and the kinetic + spring energy below the
simulation's own divergence bound (:attr:`Simulation.energy_growth_limit` times the scene's
energy scale, the check a render stops on). The finder brackets and bisects that predicate.

That alone cannot tell "stable below some step" from "unstable at every step": explicit Euler
on an undamped oscillator multiplies the energy by ``1 + (w dt)^2`` each step, so *some* small
step always survives a fixed ``T``, and that step shrinks as ``T`` grows (``dt ~ 1 / T``; for
midpoint and Heun, ``|R(i w dt)|^2 = 1 + (w dt)^4 / 4``, ``dt ~ T^(-1/3)``). A method with a
true limit keeps it however long it runs. So the finder bisects over ``T / 16`` first and then
asks whether ``1 / 1.25`` of that step survives the whole ``T``: if not, the largest surviving
step shrinks with the duration and the integrator is reported unstable at every ``dt``, with
its energy growth per step at the scene's ``dt`` instead of a limit; if it does, the limit is
bisected again over ``T`` between the two. The short run holds at least :data:`MIN_SHORT_STEPS`
steps, enough for a step above a true limit to blow up in it.

On the linear oscillator (``w = sqrt(ks / m)``) theory gives ``2 / w`` for symplectic Euler and
both Verlets, ``2 sqrt(2) / w`` for RK4 and, with a damper ``kd`` on a pinned anchor, ``kd / ks``
for explicit Euler (``|1 + lambda dt| < 1``); the tests check these to 0.5 %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..simulation import Diverged, Simulation

__all__ = ["Stability", "find_stable_dt", "energy_growth", "table", "SHORT_FRACTION", "MIN_SHORT_STEPS"]

#: the short run of the classification is this fraction of the duration
SHORT_FRACTION = 1 / 16
#: a short run has at least this many steps, so that a step above a true limit blows up in it
MIN_SHORT_STEPS = 100
#: a step above a true limit blows up within the short run; 1 / PROBE of it must survive the whole run
PROBE = 1.25
#: steps between divergence checks while searching (a check is a reduction; a blow-up stays visible)
CHECK_INTERVAL = 1024
#: the bracket search goes at most this many doublings or halvings from the scene's dt
MAX_DOUBLINGS = 24


@dataclass(frozen=True)
class Stability:
    """What the finder found for one integrator on one scene.

    Attributes:
        integrator: the integrator's id.
        dt: the largest stable step [s] (within ``rel_tol``); None if unstable at every step.
        scene_dt: the scene's step [s].
        growth: kinetic + spring energy factor per step at ``scene_dt`` (mean over the
            measured steps; ``1 + (w dt)^2`` for explicit Euler on an undamped oscillator).
        duration: simulated time [s] each trial ran.
        trials: simulation runs the search took.
        bounded: False if ``dt`` is only a lower bound (the search stopped at its largest step).
    """

    integrator: str
    dt: float | None
    scene_dt: float
    growth: float
    duration: float
    trials: int
    bounded: bool = True

    @property
    def stable(self) -> bool:
        return self.dt is not None

    def describe(self) -> str:
        """The table cell: the limit, or why there is none."""
        if self.dt is None:
            return "unstable at every dt"
        return f"{self.dt:.5g}" if self.bounded else f">= {self.dt:.5g}"


def survives(sim: Simulation, dt: float, duration: float, max_steps: int, min_steps: int = 1) -> bool:
    """True if ``ceil(duration / dt)`` steps of ``dt`` (at least ``min_steps``) from the start stay
    finite and bounded."""
    steps = max(min_steps, math.ceil(duration / dt - 1e-9))
    if steps > max_steps:
        raise ValueError(f"a trial at dt = {dt:.3g} s over {duration:g} s takes {steps:,} steps, more than "
                         f"{max_steps:,}: use a shorter --duration or raise the bound")
    sim.reset()
    sim.dt = dt
    try:
        sim.step(steps)
        sim.check_divergence()
    except Diverged:
        return False
    return True


def energy_growth(sim: Simulation, dt: float, steps: int = 256, chunk: int = 16) -> float:
    """The kinetic + spring energy factor per step at ``dt``: ``(H_n / H_0)^(1/n)`` from the start.

    Stops at the last finite, bounded state before a blow-up (``n`` may then be below ``steps``).
    """
    sim.reset()
    sim.dt = dt
    h0 = h = sim.system.health()[1]
    done = 0
    while done < steps:
        try:
            sim.step(chunk)
            sim.check_divergence()
        except Diverged:
            break
        done += chunk
        h = sim.system.health()[1]
    if done == 0 or h0 <= 0:
        return math.nan
    return (h / h0) ** (1.0 / done)


class _Search:
    def __init__(self, sim: Simulation, duration: float, max_steps: int):
        self.sim, self.duration, self.max_steps, self.trials = sim, duration, max_steps, 0

    def survives(self, dt: float, duration: float) -> bool:
        self.trials += 1
        short = duration < self.duration
        return survives(self.sim, dt, duration, self.max_steps,
                        MIN_SHORT_STEPS if short else round(MIN_SHORT_STEPS / SHORT_FRACTION))

    def bracket(self, start: float, duration: float) -> tuple[float | None, float | None]:
        """``(lo, hi)``: lo survives, hi does not; None where the search ran out of doublings."""
        if self.survives(start, duration):
            lo = start
            for _ in range(MAX_DOUBLINGS):
                if not self.survives(2 * lo, duration):
                    return lo, 2 * lo
                lo *= 2
            return lo, None
        hi = start
        for _ in range(MAX_DOUBLINGS):
            if self.survives(hi / 2, duration):
                return hi / 2, hi
            hi /= 2
        return None, hi

    def bisect(self, lo: float, hi: float, duration: float, rel_tol: float) -> tuple[float, float]:
        """``(lo, hi)`` narrowed to ``hi / lo <= 1 + rel_tol`` (geometric bisection): lo survives, hi not."""
        while hi / lo > 1 + rel_tol:
            mid = math.sqrt(lo * hi)
            if self.survives(mid, duration):
                lo = mid
            else:
                hi = mid
        return lo, hi


def find_stable_dt(sim: Simulation, duration: float, rel_tol: float = 1e-3,
                   max_steps: int = 20_000_000) -> Stability:
    """Bisect the largest stable step of ``sim``'s integrator on its scene (see the module docstring).

    Args:
        sim: the simulation, reset and stepped at trial steps (left reset at the scene's dt).
        duration: simulated time [s] a stable step must survive.
        rel_tol: relative width of the final bracket.
        max_steps: a trial needing more steps raises ValueError instead of running for hours.
    """
    scene_dt = float(sim.scene.dt)
    interval = sim.check_interval
    sim.check_interval = CHECK_INTERVAL
    try:
        search = _Search(sim, duration, max_steps)
        short = duration * SHORT_FRACTION
        lo, hi = search.bracket(scene_dt, short)
        result = dict(integrator=sim.integrator_name, scene_dt=scene_dt, duration=duration)
        if lo is None:  # nothing survives even the short run
            dt, bounded = None, True
        elif hi is None:  # stable at the largest step searched
            dt, bounded = lo, False
        else:
            lo_short, hi_short = search.bisect(lo, hi, short, 1e-2)
            probe = lo_short / PROBE
            if search.survives(probe, duration):
                # what fails the short run fails the whole one
                dt, bounded = search.bisect(probe, hi_short, duration, rel_tol)[0], True
            else:  # the largest surviving step shrinks with the duration
                dt, bounded = None, True
        growth = energy_growth(sim, scene_dt)
        sim.reset()
        sim.dt = scene_dt
        return Stability(dt=dt, growth=growth, trials=search.trials, bounded=bounded, **result)
    finally:
        sim.check_interval = interval


def table(results: list[Stability], title: str) -> str:
    """The results as a plain-text table (one row per integrator)."""
    rows = [("integrator", "largest stable dt [s]", "x scene dt", "energy x/step at scene dt")]
    for r in results:
        ratio = f"{r.dt / r.scene_dt:.4g}" if r.dt is not None else "-"
        growth = "-" if r.stable else f"1 {'+' if r.growth >= 1 else '-'} {abs(r.growth - 1):.4g}"
        rows.append((r.integrator, r.describe(), ratio, growth))
    widths = [max(len(row[c]) for row in rows) for c in range(4)]
    lines = [title] + ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]
    return "\n".join(lines)
