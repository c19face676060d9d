"""Kutta's third-order method, by its tableau (registered by the entry point, no decorator needed)."""

import sandbox


class Kutta3(sandbox.ExplicitRK):
    """Kutta's third-order method (RK3)."""

    order, evaluations = 3, 3
    tableau = sandbox.ButcherTableau.of(a=[[0, 0, 0], ["1/2", 0, 0], [-1, 2, 0]], b=["1/6", "2/3", "1/6"],
                                        c=[0, "1/2", 1])
