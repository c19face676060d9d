# The linear oscillator: the lecture's stability facts, to the tolerance of theory.
#
# A 1 kg particle on a long spring (rest length 100 m, ks = 100 N/m, no damping, no gravity)
# released 10 cm from rest, so w = sqrt(ks / m) = 10 rad/s. The long spring keeps the force
# linear: a short one folds over once a growing amplitude carries the particle past its anchor
# (see PHYSICS.md). Without gravity the spring can point any way: it hangs straight down from
# an anchor 100 m above, so the particle bobs up and down about y = 0 and its trail (the last
# 120 frames) shows the swing, a growing one with explicit Euler. Theory: symplectic Euler and both Verlets are stable for dt < 2 / w = 0.2 s,
# RK4 for dt < 2 sqrt(2) / w = 0.283 s; explicit Euler, midpoint and RK2 gain energy at every dt
# (by 1 + (w dt)^2 and 1 + (w dt)^4 / 4 a step).
#
# Try: cloth-sandbox stability scenes/linear_oscillator.yaml --duration 400;
# --set bodies.0.springs.0.kd=16 (explicit Euler's limit appears: dt < kd / ks = 0.16 s);
# --sweep bodies.0.springs.0.ks=100,400,1600 (stiffer springs, smaller steps: 2 / sqrt(ks)).
name: linear oscillator
dt: 0.01
integrator: symplectic_euler
gravity: [0.0, 0.0, 0.0]
bodies:
  - type: particles
    particles:
      - {position: [0.0, 100.0, 0.0], pinned: true}
      - {position: [0.0, -0.1, 0.0], mass: 1.0}
    springs:
      - {i: 0, j: 1, ks: 100.0, kd: 0.0, rest_length: 100.0}
trail: {particles: [1], frames: 120}
camera: {position: [0.0, 0.0, 0.87], target: [0.0, 0.0, 0.0]}   # 0.72 m of height: the 0.2 m swing in the middle, the spring above
