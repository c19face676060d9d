# Single spring with damper: the lecture's first example.
#
# A 1 kg ball hangs from a pinned anchor on one spring (ks = 50 N/m,
# kd = 0.5 N s/m) and is released 0.5 m below its rest position... and above
# the sag that gravity gives it, so it bobs and settles where the spring
# force balances gravity: 1 m + m g / ks = 1.196 m below the anchor.
#
# Try: kd: 0 (it never settles; compare the energy of explicit_euler,
# symplectic_euler and rk4 over a minute); dt: 0.05 with explicit_euler
# (it overshoots and explodes: see euler_explodes.yaml).
name: single spring
dt: 0.001
integrator: symplectic_euler
gravity: [0.0, -9.81, 0.0]
bodies:
  - type: particles
    particles:
      - {position: [0.0, 2.0, 0.0], pinned: true}
      - {position: [0.0, 0.5, 0.0], mass: 1.0}
    springs:
      - {i: 0, j: 1, ks: 50.0, kd: 0.5, rest_length: 1.0}
camera: {position: [0.0, 1.2, 4.0], target: [0.0, 1.2, 0.0]}
