# Explicit Euler explodes: the lecture's overshooting example.
#
# One stiff spring (ks = 1000 N/m, 1 kg, so w = 31.6 rad/s) stepped at
# dt = 0.02 s (w dt = 0.63). Explicit Euler multiplies the energy by
# 1 + (w dt)^2 = 1.4 every step: the ball overshoots further each swing and
# the run stops after about a second with "diverged". This scene is
# MEANT to diverge.
#
# Try: --integrator symplectic_euler (same dt, bounded energy: stable for
# w dt < 2); --integrator rk4 (stable for w dt < 2.83, slowly damped);
# --dt 0.0005 with explicit_euler (still grows, just slowly).
name: euler explodes
dt: 0.02
integrator: explicit_euler
gravity: [0.0, 0.0, 0.0]
bodies:
  - type: particles
    particles:
      - {position: [0.0, 1.0, 0.0], pinned: true}
      - {position: [0.0, 0.3, 0.0], mass: 1.0}
    springs:
      - {i: 0, j: 1, ks: 1000.0, rest_length: 0.5}
camera: {position: [0.0, 0.65, 2.2], target: [0.0, 0.65, 0.0]}
