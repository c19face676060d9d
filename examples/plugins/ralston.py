"""Example 1 of docs/plugins.md: an explicit Runge-Kutta method is its Butcher tableau alone."""

import sandbox


@sandbox.register_integrator("ralston")
class Ralston(sandbox.ExplicitRK):
    """Ralston's second-order method (minimum error bound RK2)."""

    order, evaluations = 2, 2
    tableau = sandbox.ButcherTableau.of(a=[[0, 0], ["2/3", 0]], b=["1/4", "3/4"], c=[0, "2/3"])
