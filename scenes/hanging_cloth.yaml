# Hanging cloth: a square cloth pinned at its two top corners.
#
# It falls from a flat vertical start, swings and settles into the classic
# catenary drape with folds between the pins. A max-stretch distance
# constraint (10 %) stops the soft springs from over-stretching near the
# pins, the classic fix for "rubber" cloth.
#
# Try: remove the distance constraint and watch the corners stretch; set
# `max_stretch: 0.0` (no stretch at all); `method: jacobi` with fewer
# iterations and compare `Simulation.constraint_residual`; pin `top_edge`.
name: hanging cloth
dt: 0.002
integrator: symplectic_euler
bodies:
  - type: cloth
    size: [1.0, 1.0]
    resolution: [24, 24]
    mass: 0.5
    position: [0.0, 1.2, 0.0]
    orientation: vertical
    springs:
      structural: {ks: 60.0, kd: 0.02}
      shear: {ks: 15.0, kd: 0.01}
      bending: {ks: 1.0, kd: 0.002}
    pins: [top_left, top_right]
constraints:
  - {type: distance, springs: [structural, shear], max_stretch: 0.1}
  - {type: relaxation, iterations: 12}
