"""Reusable physics checks for integrator authors (and the built-in test suite).

Every function builds a small scene with a known analytic solution, runs a
registered integrator on it and returns the measured number, so a plugin's
own tests read like ``assert measure_order("ralston") == pytest.approx(2, abs=0.2)``.
All checks run in f64 unless told otherwise.

(Over 400 lines: the plugin kit, every check a plugin's own test suite and ``cloth-sandbox check``
import, beside the small scenes the checks share; one public function a check.)
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from .simulation import Simulation

__all__ = ["isolated_plugins", "oscillator_scene", "oscillator_exact", "oscillator_error", "measure_order",
           "energy_extremes", "free_fall_error", "momentum_drift", "pinned_drift", "stability_limit",
           "evaluations_per_step", "cloth_check",
           "constraint_scene", "residual_by_iterations", "constraint_run", "CheckResult", "check_integrator",
           "check_constraint", "format_table", "resolve_plugin", "check", "bench", "bench_scene", "OSCILLATOR_REST_LENGTH"]

@contextlib.contextmanager
def isolated_plugins():
    """Plugins registered (and plugin files loaded) inside the block are forgotten after it.

    For tests that register plugins: two tests may then use the same name without a clash.
    """
    from .plugins import FILE_MODULE_PREFIX
    from .registry import CONSTRAINTS, INTEGRATORS

    states = [(registry, registry.snapshot()) for registry in (INTEGRATORS, CONSTRAINTS)]
    modules = set(sys.modules)
    try:
        yield
    finally:
        for registry, state in states:
            registry.restore(state)
        for name in set(sys.modules) - modules:
            if name.startswith(FILE_MODULE_PREFIX):
                del sys.modules[name]


#: a long rest length keeps the one-spring oscillator linear (see PHYSICS.md)
OSCILLATOR_REST_LENGTH = 100.0


def oscillator_scene(ks: float = 4.0, mass: float = 1.0, amplitude: float = 1.0, dt: float = 1e-3,
                     velocity: float = 0.0, kd: float = 0.0) -> dict:
    """One free particle on a spring (with damper ``kd``) to a pinned anchor, no gravity.

    The particle moves on the x axis, so without damping ``x(t) - l0 = A cos(w t) + v0/w
    sin(w t)`` with ``w = sqrt(ks / m)`` exactly (see :func:`oscillator_exact`).
    """
    l0 = OSCILLATOR_REST_LENGTH
    return {
        "dt": dt, "gravity": [0.0, 0.0, 0.0],
        "bodies": [{"type": "particles",
                    "particles": [{"position": [0.0, 0.0, 0.0], "pinned": True},
                                  {"position": [l0 + amplitude, 0.0, 0.0], "velocity": [velocity, 0.0, 0.0],
                                   "mass": mass}],
                    "springs": [{"i": 0, "j": 1, "ks": ks, "kd": kd, "rest_length": l0}]}],
    }


def oscillator_exact(t: float, ks: float = 4.0, mass: float = 1.0, kd: float = 0.0, amplitude: float = 1.0) -> float:
    """``x(t) - l0`` of the (underdamped) oscillator released at rest from ``amplitude``.

    ``x = A e^(-g t) (cos(w_d t) + g / w_d sin(w_d t))`` with ``g = kd / (2 m)`` and
    ``w_d = sqrt(ks / m - g^2)``.
    """
    g = kd / (2.0 * mass)
    wd = math.sqrt(ks / mass - g * g)
    return amplitude * math.exp(-g * t) * (math.cos(wd * t) + g / wd * math.sin(wd * t))


# --------------------------------------------------------------------------- the bench

#: the bench's particles: a pinned anchor, the oscillator on it, a free pair on a spring, a thrown particle,
#: and a 4 x 4 cloth hanging from two pinned corners
ANCHOR, OSCILLATOR, PAIR, THROWN, CLOTH = 0, 1, (2, 3), 4, range(5, 21)
#: the thrown particle's start [m] and [m/s], and the bench's gravity when it falls [m/s^2]
THROW_X0, THROW_V0, GRAVITY = (0.5, 2.0, -1.0), (1.0, 3.0, 0.5), (0.0, -9.81, 0.0)
_KS, _KD = 4.0, 1.0   # the oscillator's nominal spring; scale_springs sets the ks and kd asked for
_PAIR_V = ((0.3, -0.2, 0.1), (-0.5, 0.4, 0.2))
_benches: dict = {}


def _cloth_mesh(first: int, n: int = 4, spacing: float = 0.1, mass: float = 0.03) -> tuple[list, list]:
    """A horizontal ``n x n`` mesh at y = 10 m, pinned at two corners, with structural and shear springs
    damped enough (kd / ks >= 4 ms) for explicit Euler at 1 ms."""
    particles = [{"position": [c * spacing, 10.0, r * spacing], "mass": mass,
                  "pinned": r == 0 and c in (0, n - 1)} for r in range(n) for c in range(n)]
    at = lambda r, c: first + r * n + c
    springs = []
    for r in range(n):
        for c in range(n):
            if c + 1 < n:
                springs.append({"i": at(r, c), "j": at(r, c + 1), "ks": 50.0, "kd": 0.2})
            if r + 1 < n:
                springs.append({"i": at(r, c), "j": at(r + 1, c), "ks": 50.0, "kd": 0.2})
            if r + 1 < n and c + 1 < n:
                springs += [{"i": at(r, c), "j": at(r + 1, c + 1), "ks": 20.0, "kd": 0.1},
                            {"i": at(r, c + 1), "j": at(r + 1, c), "ks": 20.0, "kd": 0.1}]
    return particles, springs


def bench_scene(dt: float = 0.02) -> dict:
    """One small scene for every integrator check, so that one compiled step serves them all.

    Particle 0 is pinned; 1 hangs on it by a linear spring (the oscillator of
    :func:`oscillator_scene`, ``w = 2 /s``); 2 and 3 are a free pair on a softer spring
    (``w = 1 /s``, so the oscillator sets the stability limit), whose momentum must be kept;
    4 is thrown; 5-20 are a small cloth pinned at two corners. Gravity is off (the cloth starts
    at rest, its springs at their rest lengths, so it stays put); :func:`free_fall_error` and
    :func:`cloth_check` switch it on.
    """
    l0 = OSCILLATOR_REST_LENGTH
    particles = [{"position": [0.0, 0.0, 0.0], "pinned": True},
                 {"position": [l0 + 1.0, 0.0, 0.0], "mass": 1.0},
                 {"position": [0.0, 5.0, 0.0], "velocity": list(_PAIR_V[0]), "mass": 1.0},
                 {"position": [1.2, 5.3, -0.1], "velocity": list(_PAIR_V[1]), "mass": 3.0},
                 {"position": list(THROW_X0), "velocity": list(THROW_V0), "mass": 1.0}]
    cloth, cloth_springs = _cloth_mesh(len(particles))
    return {"dt": dt, "gravity": [0.0, 0.0, 0.0], "bodies": [{"type": "particles", "particles": particles + cloth,
                                                              "springs": [
        {"i": 0, "j": 1, "ks": _KS, "kd": _KD, "rest_length": l0},
        {"i": 2, "j": 3, "ks": 0.375, "kd": 0.0, "rest_length": 1.0}] + cloth_springs}]}


def _resolve(integrator, params: dict | None = None) -> tuple[type, dict]:
    """The class and parameters of an integrator spec (an id, a path, a class, or :class:`_Configured`)."""
    from .registry import INTEGRATORS

    if isinstance(integrator, _Configured):
        return integrator.cls, dict(integrator.params)
    return INTEGRATORS.get(integrator), dict(params or {})


def bench(integrator, precision: str = "f64", params: dict | None = None, ks: float = _KS, kd: float = 0.0,
          gravity=(0.0, 0.0, 0.0)) -> Simulation:
    """The bench simulation of ``integrator`` (cached per integrator, precision and step path), reset.

    The first call compiles its step (about a second); later calls reuse it, so a plugin's checks
    cost one compile together.
    """
    from . import runtime

    cls, params = _resolve(integrator, params)
    key = (cls, precision, Simulation.default_fused, repr(sorted(params.items())))
    sim = _benches.get(key)
    if sim is None or sim._generation != runtime.generation:
        sim = Simulation(bench_scene(), precision=precision, integrator=cls(**params))
        _benches[key] = sim
    sim.check_interval = 10 ** 9  # the checks watch the state themselves
    sim.system.gravity = gravity
    sim.system.scale_springs(ks / _KS, kd / _KD)
    sim.reset()
    return sim


def _oscillator_energy(sim: Simulation, ks: float) -> float:
    x, v = sim.positions(), sim.velocities()
    stretch = np.linalg.norm(x[OSCILLATOR] - x[ANCHOR]) - OSCILLATOR_REST_LENGTH
    return 0.5 * float(v[OSCILLATOR] @ v[OSCILLATOR]) + 0.5 * ks * stretch * stretch


# --------------------------------------------------------------------------- the integrator checks


def oscillator_error(integrator, dt: float, t_end: float = 1.0, ks: float = 4.0, mass: float = 1.0,
                     kd: float = 0.0, arch: str = "cpu", precision: str = "f64") -> float:
    """Absolute position error of the oscillator at ``t_end`` [m]."""
    steps = round(t_end / dt)
    if mass == 1.0 and arch == "cpu":
        sim = bench(integrator, precision, ks=ks, kd=kd)
    else:
        cls, params = _resolve(integrator)
        sim = Simulation(oscillator_scene(ks, mass, dt=dt, kd=kd), arch=arch, precision=precision,
                         integrator=cls(**params))
    sim.dt = dt
    sim.step(steps)
    exact = oscillator_exact(steps * dt, ks, mass, kd)
    return abs(sim.positions()[OSCILLATOR, 0] - OSCILLATOR_REST_LENGTH - exact)


def measure_order(integrator, dt: float = 0.02, t_end: float = 1.0, halvings: int = 2, kd: float = 0.0) -> float:
    """Observed order of convergence: log2 of the error ratio under step halving (median).

    With ``kd > 0`` the force depends on velocity, which some schemes (velocity Verlet with
    a half-step velocity, say) lose an order on. One compiled bench serves every step size.
    """
    errors = [oscillator_error(integrator, dt / 2 ** k, t_end, kd=kd) for k in range(halvings + 1)]
    ratios = [math.log2(errors[k] / errors[k + 1]) for k in range(halvings)]
    return float(np.median(ratios))


def energy_extremes(integrator, w_dt: float, steps: int, ks: float = 4.0,
                    precision: str = "f64", chunk: int = 100) -> tuple[float, float]:
    """Min and max of ``E(t) / E(0)`` of the undamped oscillator at ``w dt`` over ``steps`` steps."""
    sim = bench(integrator, precision, ks=ks)
    sim.dt = w_dt / math.sqrt(ks)
    e0 = _oscillator_energy(sim, ks)
    lo = hi = 1.0
    for _ in range(steps // chunk):
        sim.step(chunk)
        e = _oscillator_energy(sim, ks) / e0
        if not math.isfinite(e):
            return lo, math.inf
        lo, hi = min(lo, e), max(hi, e)
    return lo, hi


def free_fall_error(integrator, dt: float = 0.01, steps: int = 100, precision: str = "f64") -> float:
    """Largest position error against ``x0 + v0 t + g t^2 / 2`` for a thrown particle [m].

    The bench's springs are off meanwhile: an implicit method's linear solve is then diagonal and
    exact, not stopped at a tolerance shared with the springs.
    """
    sim = bench(integrator, precision, ks=0.0, gravity=GRAVITY)
    sim.dt = dt
    g, x0, v0 = np.array(GRAVITY), np.array(THROW_X0), np.array(THROW_V0)
    worst = 0.0
    for k in range(1, steps + 1):
        sim.step()
        t = k * dt
        worst = max(worst, float(np.abs(sim.positions()[THROWN] - (x0 + v0 * t + 0.5 * g * t * t)).max()))
    return worst


def momentum_drift(integrator, dt: float = 0.01, steps: int = 1000, precision: str = "f64") -> float:
    """``|p(T) - p(0)|`` of the free pair on its spring (no external force) [kg m/s]."""
    sim = bench(integrator, precision)
    sim.dt = dt

    def momentum():
        v, m = sim.velocities(), sim.system.arrays.masses
        return sum(m[p] * v[p] for p in PAIR)

    p0 = momentum()
    sim.step(steps)
    return float(np.abs(momentum() - p0).max())


def pinned_drift(integrator, dt: float = 0.01, steps: int = 200, precision: str = "f64") -> float:
    """How far the bench's pinned anchor moved under gravity and its spring's pull [m] (must be 0)."""
    sim = bench(integrator, precision, gravity=GRAVITY)
    sim.dt = dt
    sim.step(steps)
    return float(np.abs(sim.positions()[ANCHOR]).max())


def stability_limit(integrator, precision: str = "f64", duration: float = 60.0):
    """The largest stable ``w dt`` on the bench's oscillator (``w = 2 /s``), by bisection.

    Returns the :class:`~sandbox.lectures.stability.Stability` of ``find_stable_dt`` with ``dt``
    scaled to ``w dt``: 2 for symplectic Euler and the Verlets, ``2 sqrt(2)`` for RK4, None where
    the method is unstable at every step (explicit Euler), unbounded (``bounded=False``) where
    no limit was found (backward Euler).
    """
    from dataclasses import replace

    from .lectures.stability import find_stable_dt

    sim = bench(integrator, precision)
    found = find_stable_dt(sim, duration, rel_tol=1e-2)
    w = math.sqrt(_KS)
    return replace(found, dt=None if found.dt is None else found.dt * w, scene_dt=found.scene_dt * w)


def evaluations_per_step(integrator, params: dict | None = None) -> int | None:
    """Acceleration evaluations in one step, counted: the plan's :class:`~sandbox.Evaluate` stages,
    or the ``eval_acceleration`` calls of a Python-level ``step``. None where a :class:`~sandbox.Once`
    stage evaluates forces itself (the count is then the method's own)."""
    from .integrator import Evaluate, Once

    sim = bench(integrator, "f64", params)
    plan = getattr(sim.integrator, "_plan", None)
    if plan is not None:
        if any(isinstance(stage, Once) and stage.c is not None for stage in plan):
            return None
        return sum(isinstance(stage, Evaluate) for stage in plan)
    system, calls = sim.system, []
    original = system.eval_acceleration

    def counted(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    system.eval_acceleration = counted
    try:
        sim.integrator.step(system, sim.dt)
    finally:
        del system.eval_acceleration
    return len(calls)


def cloth_check(integrator, precision: str = "f64", steps: int = 400, params: dict | None = None) -> dict:
    """The bench's small cloth falling under gravity for ``steps`` steps of 1 ms.

    Returns ``{"finite", "pin_drift" [m] (must be 0), "sag" [m]}`` (the sag, about 0.1 m, says
    it did move).
    """
    sim = bench(integrator, precision, params, gravity=GRAVITY)
    sim.dt = 1e-3
    cloth = list(CLOTH)
    x0 = sim.positions()[cloth]
    pins = sim.system.arrays.pinned[cloth]
    sim.step(steps)
    x = sim.positions()[cloth]
    finite = bool(np.isfinite(x).all())
    return {"finite": finite, "pin_drift": float(np.abs(x[pins] - x0[pins]).max()) if finite else math.inf,
            "sag": float(x0[:, 1].mean() - x[:, 1].mean()) if finite else math.nan}


# --------------------------------------------------------------------------- the constraint checks


def constraint_scene(constraint: str, params: dict | None = None, method: str = "gauss_seidel") -> dict:
    """Two small cloths (particle bodies, 4 x 4) side by side 5 cm above the origin, falling under gravity:
    body 0 pinned at two corners, body 1 free and tumbling (for momentum); ``constraint`` on both."""
    pinned, springs = _cloth_mesh(0)
    free, free_springs = _cloth_mesh(0)   # (spring ends index the body's own particles)
    for particle in pinned:
        particle["position"][1] = 0.05
    for k, particle in enumerate(free):
        particle["pinned"] = False
        particle["position"] = [particle["position"][0] + 0.6, 0.05, particle["position"][2]]
        particle["velocity"] = [0.1 * math.sin(k), 0.2 * math.cos(3 * k), 0.1 * math.sin(2 * k + 1)]
    return {"dt": 1e-3, "bodies": [{"type": "particles", "particles": pinned, "springs": springs},
                                   {"type": "particles", "particles": free, "springs": free_springs}],
            "constraints": [{"type": constraint, **(params or {})}],
            "relaxation": {"iterations": 10, "method": method}}


def _constraint_bench(constraint, params: dict | None, scene: dict | None, precision: str) -> Simulation:
    from . import runtime
    from .registry import CONSTRAINTS

    cls = CONSTRAINTS.get(constraint)
    spec = constraint if isinstance(constraint, str) else f"{cls.__module__}:{cls.__qualname__}"
    method = cls.methods[0]
    key = ("constraint", cls, precision, Simulation.default_fused, repr(params), repr(scene))
    sim = _benches.get(key)
    if sim is None or sim._generation != runtime.generation:
        data = scene if scene is not None else constraint_scene(spec, params, method)
        sim = Simulation(data, precision=precision, integrator="symplectic_euler")
        _benches[key] = sim
    sim.check_interval = 10 ** 9
    sim.reset()
    return sim


def residual_by_iterations(constraint, params: dict | None = None, iterations=(1, 3, 10), steps: int = 300,
                           scene: dict | None = None, precision: str = "f64") -> list[float]:
    """The constraint's residual [m] after one step with each count of relaxation passes, every
    time from the same state: the bench after ``steps`` steps (at its 10 passes)."""
    sim = _constraint_bench(constraint, params, scene, precision)
    sim.step(steps)
    system = sim.system
    x, v, t, done = system.to_float(sim.positions()), system.to_float(sim.velocities()), sim.time, sim.steps
    out = []
    for k in iterations:
        system.x.from_numpy(x)
        system.v.from_numpy(v)
        system.time, sim.steps = t, done
        sim.integrator.reset()
        sim.solver.iterations = k
        sim.step(1)
        out.append(sim.constraint_residual)
    sim.solver.iterations = 10
    return out


def constraint_run(constraint, params: dict | None = None, steps: int = 300, scene: dict | None = None,
                   precision: str = "f64") -> dict:
    """Run the constraint bench twice from its start: ``{"finite", "pin_drift" [m], "momentum_error"
    [kg m/s] (of the free body against its start plus gravity's impulse), "deterministic"}``."""
    sim = _constraint_bench(constraint, params, scene, precision)
    arrays = sim.system.arrays
    # the free body: the last one without pins (its momentum changes only by gravity's impulse)
    free = np.zeros(len(arrays.masses), dtype=bool)
    for body in arrays.bodies[::-1]:
        span = slice(body.first_particle, body.first_particle + body.n)
        if not arrays.pinned[span].any():
            free[span] = True
            break
    m = arrays.masses[free][:, None]
    p0 = (m * sim.velocities()[free]).sum(axis=0)
    x0 = sim.positions()
    sim.step(steps)
    x1, v1 = sim.positions(), sim.velocities()
    sim.reset()
    sim.step(steps)
    x2 = sim.positions()
    impulse = m.sum() * np.asarray(sim.system.gravity) * steps * sim.dt
    finite = bool(np.isfinite(x1).all() and np.isfinite(v1).all())
    return {"finite": finite,
            "pin_drift": float(np.abs(x1[arrays.pinned] - x0[arrays.pinned]).max(initial=0.0)),
            "momentum_error": float(np.abs((m * v1[free]).sum(axis=0) - p0 - impulse).max()) if free.any() else 0.0,
            "deterministic": bool(np.array_equal(x1, x2, equal_nan=True))}


# --------------------------------------------------------------------------- the check table (cloth-sandbox check)


@dataclass(frozen=True)
class CheckResult:
    """One row of :func:`check_integrator` / :func:`check_constraint`.

    Attributes:
        name: the check.
        passed: True, False, or None for a measurement with nothing to pass (an energy or
            stability figure that only describes the method).
        measured, expected: the numbers, as text.
        seconds: wall time of the check [s].
    """

    name: str
    passed: bool | None
    measured: str
    expected: str
    seconds: float = 0.0


def _run_check(name: str, expected: str, measure) -> CheckResult:
    """``measure()`` returns ``(passed, measured text)``; an exception is a failed check that names it."""
    from .plugin_checks import describe_failure

    start = time.perf_counter()
    try:
        passed, measured = measure()
    except Exception as exc:  # noqa: BLE001 -- a plugin may fail in any way; the row says how
        fault = describe_failure(exc, "raised")
        passed, measured = False, str(fault) if fault is not None else f"{type(exc).__name__}: {exc}"
    return CheckResult(name, passed, measured, expected, time.perf_counter() - start)


def check_integrator(integrator, params: dict | None = None, precisions=("f64", "f32")) -> list[CheckResult]:
    """Every integrator check, in ``precisions`` (f64 first: changing precision re-initialises Taichi).

    Order against the declared one (+-0.3), free fall (exact for order >= 2, O(dt) below), momentum of a
    free pair, pinned particles, a small cloth, evaluations per step against the declared count, the
    energy over many steps and the stability limit (described, not judged), and, in f32, free fall
    and the cloth again.
    """
    from .registry import INTEGRATORS

    cls = INTEGRATORS.get(integrator)
    spec = _Configured(cls, params) if params else integrator
    order = int(cls.order)
    rows = []
    for precision in precisions:
        tag = f" ({precision})"
        if precision == "f64":
            dt = 0.04 if order >= 4 else 0.02

            def order_check():
                measured = measure_order(spec, dt=dt)
                return abs(measured - order) <= 0.3, f"{measured:.3f}"

            rows.append(_run_check("convergence order" + tag, f"{order} +- 0.3 (declared)", order_check))

        eps = 1e-12 if precision == "f64" else 2e-5

        def free_fall():
            err = free_fall_error(spec, precision=precision)
            if order >= 2:
                return err <= eps * 10, f"{err:.2e} m"
            return err <= 2 * 9.81 * 0.01, f"{err:.2e} m"

        rows.append(_run_check("free fall" + tag, f"<= {eps * 10:.0e} m (exact at order >= 2)"
                               if order >= 2 else "O(g dt T) <= 0.2 m (first order)", free_fall))

        def momentum():
            drift = momentum_drift(spec, precision=precision)
            limit = 1e-12 if precision == "f64" else 1e-5
            return drift <= limit, f"{drift:.2e} kg m/s"

        rows.append(_run_check("momentum of a free pair" + tag,
                               "<= 1e-12 kg m/s" if precision == "f64" else "<= 1e-5 kg m/s", momentum))

        def pins():
            drift = pinned_drift(spec, precision=precision)
            return drift == 0.0, f"{drift:.2e} m"

        rows.append(_run_check("pinned particle stays put" + tag, "0 m exactly", pins))

        def cloth():
            out = cloth_check(spec, precision=precision)
            ok = out["finite"] and out["pin_drift"] == 0.0 and 0.01 < out["sag"] < 1.0
            return ok, f"finite {out['finite']}, pins moved {out['pin_drift']:.1e} m, sagged {out['sag']:.3f} m"

        rows.append(_run_check("small cloth, 0.4 s" + tag, "finite, pins 0 m, sags 0.01-1 m", cloth))
        if precision != "f64":
            continue

        declared = bench(spec).integrator.evaluations  # (an instance may set it from its parameters)

        def evaluations():
            counted = evaluations_per_step(cls, params)
            if counted is None:
                return None, "not countable (a Once stage evaluates forces itself)"
            return counted == declared, f"{counted}"

        rows.append(_run_check("evaluations per step", f"{declared} (declared)", evaluations))

        def energy():
            lo, hi = energy_extremes(spec, w_dt=0.1, steps=2000)
            if not math.isfinite(hi):
                return False, "not finite"
            kind = ("bounded" if lo > 0.9 and hi < 1.1 else "decays" if hi <= 1.0 + 1e-9 else "grows")
            return None, f"E/E0 in [{lo:.4f}, {hi:.4g}] ({kind})"

        rows.append(_run_check("energy, 2000 steps at w dt = 0.1", "(described)", energy))

        def stability():
            found = stability_limit(spec)
            return None, "w dt " + found.describe()

        rows.append(_run_check("stability limit (bisection)", "(described: 2 symplectic Euler, 2.83 RK4)",
                               stability))
    return rows


class _Configured:
    """An integrator class with parameters, as a spec for the bench."""

    def __init__(self, cls, params):
        self.cls, self.params = cls, params


def check_constraint(constraint, params: dict | None = None, internal: bool = False,
                     scene: dict | None = None, precision: str = "f64") -> list[CheckResult]:
    """Every constraint check on :func:`constraint_scene` (or ``scene``): the residual falling with
    the passes, pinned particles untouched, the free body's momentum (``internal`` constraints
    only), determinism, a finite state."""
    rows = []

    def residual():
        r1, r3, r10 = residual_by_iterations(constraint, params, scene=scene, precision=precision)
        ok = r10 <= r3 * (1 + 1e-9) + 1e-12 and r3 <= r1 * (1 + 1e-9) + 1e-12 and (r10 < r1 or r1 <= 1e-9)
        return ok, f"{r1:.2e}, {r3:.2e}, {r10:.2e} m"

    rows.append(_run_check("residual after a step of 1, 3, 10 passes", "falling (or 0 at once)", residual))
    run = {}

    def once():
        run.update(constraint_run(constraint, params, scene=scene, precision=precision))
        return run["finite"], "finite" if run["finite"] else "not finite"

    rows.append(_run_check("finite after 0.3 s", "finite", once))
    if run:
        rows.append(CheckResult("pinned particles untouched", run["pin_drift"] == 0.0, f"{run['pin_drift']:.2e} m",
                                "0 m exactly"))
        rows.append(CheckResult("deterministic (two runs)", run["deterministic"],
                                "bit-identical" if run["deterministic"] else "differ", "bit-identical"))
        if internal:
            limit = 1e-10 if precision == "f64" else 1e-4
            rows.append(CheckResult("momentum of the free body", run["momentum_error"] <= limit,
                                    f"{run['momentum_error']:.2e} kg m/s", f"<= {limit:.0e} kg m/s (internal)"))
        else:
            rows.append(CheckResult("momentum of the free body", None, f"{run['momentum_error']:.2e} kg m/s",
                                    "(external constraint: not kept)"))
    return rows


def format_table(rows: list[CheckResult]) -> str:
    """The rows as a plain-text table with pass / FAIL / info."""
    cells = [("check", "result", "measured", "expected", "time")]
    for r in rows:
        result = "info" if r.passed is None else "pass" if r.passed else "FAIL"
        cells.append((r.name, result, r.measured, r.expected, f"{r.seconds:.2f} s"))
    widths = [max(len(c[k]) for c in cells) for k in range(4)]
    return "\n".join("  ".join(c[k].ljust(widths[k]) for k in range(4)) + "  " + c[4] for c in cells)


def resolve_plugin(spec) -> tuple[str, type]:
    """``("integrator" | "constraint", class)`` of an id, a file, ``file:Class`` or ``module:Class``."""
    from .plugin_checks import PluginFault
    from .plugins import PluginError
    from .registry import CONSTRAINTS, INTEGRATORS

    errors = []
    for kind, registry in (("integrator", INTEGRATORS), ("constraint", CONSTRAINTS)):
        if isinstance(spec, str) and spec in registry.names():
            return kind, registry.get(spec)
    for kind, registry in (("integrator", INTEGRATORS), ("constraint", CONSTRAINTS)):
        try:
            return kind, registry.get(spec)
        except PluginFault:
            raise
        except PluginError as exc:
            errors.append(str(exc))
    if any("not found" in e or "is a folder" in e or "not a Python file" in e or "no module" in e for e in errors):
        raise PluginError(errors[0])
    raise PluginError(f"'{spec}' is neither an integrator nor a constraint: {errors[0]}; {errors[1]}")


def check(spec, params: dict | None = None, internal: bool = False,
          precisions=("f64", "f32")) -> tuple[str, type, list[CheckResult]]:
    """The checks of ``cloth-sandbox check``: ``(kind, class, rows)`` for an integrator or a constraint."""
    kind, cls = resolve_plugin(spec)
    if kind == "integrator":
        return kind, cls, check_integrator(cls, params, precisions)
    rows = []
    for precision in precisions:
        rows += [CheckResult(f"{r.name} ({precision})", r.passed, r.measured, r.expected, r.seconds)
                 for r in check_constraint(cls, params, internal, precision=precision)]
    return kind, cls, rows
