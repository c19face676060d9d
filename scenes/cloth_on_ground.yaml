# Cloth on the ground: a cloth drops onto a box standing on the ground plane,
# drapes over its edge and comes to rest half on the box, half on the floor.
#
# Shows the box obstacle (its flat faces and sharp edges), ground contact
# with friction, and a capsule "log" lying on the floor.
#
# Try: `friction: 0.0` on the ground (the cloth slides away), move the box
# with `motion: {type: oscillate, amplitude: [0.3, 0, 0], period: 2.0}`,
# integrator `verlet`.
name: cloth on ground
dt: 0.002
integrator: symplectic_euler
bodies:
  - type: cloth
    size: [1.0, 1.0]
    resolution: [28, 28]
    mass: 0.4
    position: [0.15, 0.8, 0.0]
    orientation: horizontal
    springs:
      structural: {ks: 30.0, kd: 0.02}
      shear: {ks: 8.0, kd: 0.01}
      bending: {ks: 0.5, kd: 0.002}
obstacles:
  - {type: plane, name: ground, point: [0.0, 0.0, 0.0], normal: [0.0, 1.0, 0.0], friction: 0.8}
  - {type: box, name: box, center: [-0.1, 0.2, 0.0], size: [0.4, 0.4, 0.5]}
  - {type: capsule, name: log, a: [0.45, 0.08, -0.4], b: [0.45, 0.08, 0.4], radius: 0.08}
constraints:
  - {type: distance, springs: structural, max_stretch: 0.05}
relaxation: {iterations: 10}
camera: {position: [0.9, 1.88, 1.71], target: [0.1, 0.4, 0.0]}   # from above: the flat cloth and its drape over the box and the log both fill the view
