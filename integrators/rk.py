"""Explicit Runge–Kutta methods, each declared by its Butcher tableau alone."""

from sandbox import ButcherTableau, ExplicitRK, register_integrator

__all__ = ["ExplicitEuler", "Midpoint", "Heun", "RK4"]


@register_integrator("explicit_euler")
class ExplicitEuler(ExplicitRK):
    """Explicit (forward) Euler: x += dt v, v += dt a, both from the old state.

    Order 1, one evaluation per step. Unstable on undamped oscillators at any
    dt: the energy grows by ``1 + (w dt)^2`` per step. Hairer, Nørsett, Wanner,
    *Solving ODEs I*, II.1.
    """

    order, evaluations = 1, 1
    tableau = ButcherTableau.of(a=[[0]], b=[1], c=[0])


@register_integrator("midpoint")
class Midpoint(ExplicitRK):
    """Explicit midpoint rule: the derivative is evaluated at the half step.

    Order 2, two evaluations per step; stable on the imaginary axis only in
    the limit (energy grows slowly, like ``1 + (w dt)^4 / 4`` per step).
    Hairer, Nørsett, Wanner, *Solving ODEs I*, II.1.
    """

    order, evaluations = 2, 2
    tableau = ButcherTableau.of(a=[[0, 0], ["1/2", 0]], b=[0, 1], c=[0, "1/2"])


@register_integrator("rk2")
class Heun(ExplicitRK):
    """Heun's method (explicit trapezoid), the other common RK2.

    Order 2, two evaluations per step; same stability polynomial as the
    midpoint rule. Hairer, Nørsett, Wanner, *Solving ODEs I*, II.1.
    """

    order, evaluations = 2, 2
    tableau = ButcherTableau.of(a=[[0, 0], [1, 0]], b=["1/2", "1/2"], c=[0, 1])


@register_integrator("rk4")
class RK4(ExplicitRK):
    """Classic fourth-order Runge–Kutta.

    Order 4, four evaluations per step. Stable on the imaginary axis for
    ``|w dt| < 2.83``, slowly damping the energy there. Hairer, Nørsett,
    Wanner, *Solving ODEs I*, II.1.
    """

    order, evaluations = 4, 4
    tableau = ButcherTableau.of(
        a=[[0, 0, 0, 0], ["1/2", 0, 0, 0], [0, "1/2", 0, 0], [0, 0, 1, 0]],
        b=["1/6", "1/3", "1/3", "1/6"], c=[0, "1/2", "1/2", 1])
