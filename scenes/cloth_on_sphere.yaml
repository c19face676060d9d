# Cloth on a sphere: a horizontal cloth falls onto a ball and drapes over it.
#
# The sphere uses both collision mechanisms: a repulsion force (seen by every
# force evaluation) and position projection with Coulomb friction, which
# holds the cloth on the top while the edges slide and fold down.
#
# Try: `friction: 0.0` (the cloth slides off), `projection: false` (force
# only: the cloth sinks in until the repulsion balances it), a larger
# `stiffness`, or an orbit `motion` on the sphere.
name: cloth on sphere
dt: 0.002
integrator: symplectic_euler
bodies:
  - type: cloth
    size: [1.2, 1.2]
    resolution: [32, 32]
    mass: 0.5
    position: [0.0, 0.9, 0.0]
    orientation: horizontal
    springs:
      structural: {ks: 30.0, kd: 0.02}
      shear: {ks: 8.0, kd: 0.01}
      bending: {ks: 0.5, kd: 0.002}
obstacles:
  - {type: sphere, name: ball, center: [0.0, 0.4, 0.0], radius: 0.3, friction: 0.6}
  - {type: plane, name: ground, point: [0.0, 0.0, 0.0], normal: [0.0, 1.0, 0.0]}
constraints:
  - {type: distance, springs: structural, max_stretch: 0.05}
relaxation: {iterations: 10}
camera: {position: [0.83, 2.04, 1.79], target: [0.0, 0.5, 0.0]}   # from above the ball: the flat cloth and its drape both fill the view
