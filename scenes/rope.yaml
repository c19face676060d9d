# Rope: a chain of 20 beads held together by distance constraints, not springs.
#
# The top bead is pinned and shuttles back and forth (an `oscillate`
# motion); the chain starts horizontal, falls, swings and whips. The weak
# springs only carry the topology: the distance constraint with Verlet keeps
# every link at its rest length (the lecture's main reason for Verlet).
#
# Try: `iterations: 1` and watch the rope stretch (compare
# `Simulation.constraint_residual`); `method: jacobi`; integrator
# `symplectic_euler` or `rk4`; a keyframes motion on the top bead.
name: rope
dt: 0.002
integrator: verlet
bodies:
  - type: particles
    name: rope
    particles:
      - {position: [0.0, 1.5, 0.0], pinned: true,
         motion: {type: oscillate, amplitude: [0.6, 0.0, 0.0], period: 2.0}}
      - {position: [0.05, 1.5, 0.0], mass: 0.02}
      - {position: [0.10, 1.5, 0.0], mass: 0.02}
      - {position: [0.15, 1.5, 0.0], mass: 0.02}
      - {position: [0.20, 1.5, 0.0], mass: 0.02}
      - {position: [0.25, 1.5, 0.0], mass: 0.02}
      - {position: [0.30, 1.5, 0.0], mass: 0.02}
      - {position: [0.35, 1.5, 0.0], mass: 0.02}
      - {position: [0.40, 1.5, 0.0], mass: 0.02}
      - {position: [0.45, 1.5, 0.0], mass: 0.02}
      - {position: [0.50, 1.5, 0.0], mass: 0.02}
      - {position: [0.55, 1.5, 0.0], mass: 0.02}
      - {position: [0.60, 1.5, 0.0], mass: 0.02}
      - {position: [0.65, 1.5, 0.0], mass: 0.02}
      - {position: [0.70, 1.5, 0.0], mass: 0.02}
      - {position: [0.75, 1.5, 0.0], mass: 0.02}
      - {position: [0.80, 1.5, 0.0], mass: 0.02}
      - {position: [0.85, 1.5, 0.0], mass: 0.02}
      - {position: [0.90, 1.5, 0.0], mass: 0.02}
      - {position: [0.95, 1.5, 0.0], mass: 0.02}
    springs:
      - {i: 0, j: 1, ks: 5.0, kd: 0.001}
      - {i: 1, j: 2, ks: 5.0, kd: 0.001}
      - {i: 2, j: 3, ks: 5.0, kd: 0.001}
      - {i: 3, j: 4, ks: 5.0, kd: 0.001}
      - {i: 4, j: 5, ks: 5.0, kd: 0.001}
      - {i: 5, j: 6, ks: 5.0, kd: 0.001}
      - {i: 6, j: 7, ks: 5.0, kd: 0.001}
      - {i: 7, j: 8, ks: 5.0, kd: 0.001}
      - {i: 8, j: 9, ks: 5.0, kd: 0.001}
      - {i: 9, j: 10, ks: 5.0, kd: 0.001}
      - {i: 10, j: 11, ks: 5.0, kd: 0.001}
      - {i: 11, j: 12, ks: 5.0, kd: 0.001}
      - {i: 12, j: 13, ks: 5.0, kd: 0.001}
      - {i: 13, j: 14, ks: 5.0, kd: 0.001}
      - {i: 14, j: 15, ks: 5.0, kd: 0.001}
      - {i: 15, j: 16, ks: 5.0, kd: 0.001}
      - {i: 16, j: 17, ks: 5.0, kd: 0.001}
      - {i: 17, j: 18, ks: 5.0, kd: 0.001}
      - {i: 18, j: 19, ks: 5.0, kd: 0.001}
constraints:
  - {type: distance}
relaxation: {iterations: 40}
camera: {position: [1.45, 2.63, 0.57], target: [0.475, 1.5, 0.0], follow: true}   # follows the rope, from high up and to the side (a level rope crosses the view diagonally)
