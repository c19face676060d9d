# Explicit Euler spirals out: a particle circling an anchor.
#
# A 1 kg particle on a spring (ks = 20 N/m, rest length 0.5 m) circles a
# pinned anchor at radius 1 m, starting straight above it (so the first frame
# already shows the spring's length), with exactly the speed of a circular orbit,
# v = sqrt(ks (r - l0) r / m) = 3.1623 m/s (one turn in 1.99 s). The exact
# path is a circle; explicit Euler's radius grows every step however small
# dt is (on the lecture's rotation field by sqrt(1 + dt^2) per step), so it
# spirals outwards. Symplectic Euler and Verlet keep it on a (slightly
# wobbling) closed orbit; RK4 stays on the circle to the eye. The trail draws
# the particle's path of the last 600 frames (10 s in the viewer, 20 s in a
# 30 fps video); the camera frames the spiral of a 6 s render (radius 1.37 m).
#
# Try: --integrator symplectic_euler, verlet, rk4; --dt 0.001 with
# explicit_euler (slower, but still spiralling out).
name: euler spiral
dt: 0.01
integrator: explicit_euler
gravity: [0.0, 0.0, 0.0]
bodies:
  - type: particles
    particles:
      - {position: [0.0, 0.0, 0.0], pinned: true}
      - {position: [0.0, 1.0, 0.0], velocity: [-3.1622776601683795, 0.0, 0.0], mass: 1.0}   # counter-clockwise
    springs:
      - {i: 0, j: 1, ks: 20.0, rest_length: 0.5}
trail: {particles: [1], frames: 600}
camera: {position: [0.0, 0.0, 4.6], target: [0.0, 0.0, 0.0]}   # 3.8 m of height: the first frame's 1 m spring covers 28 %
