"""Built-in integrator plugins of cloth-sandbox, one module per family.

They register themselves with :func:`sandbox.register_integrator` like any
user plugin; the core names them only as lazy ``"integrators.rk:RK4"`` strings.
"""
