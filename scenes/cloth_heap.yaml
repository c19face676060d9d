# Cloth heap: a cloth dropped on the ground folds onto itself, and does not pass through.
#
# A 1 x 1 m cloth of 20 x 20 particles (spacing 5.3 cm) hangs from its top
# edge, its lower edge 5 cm above the ground; the edge is lowered to the
# ground in 1.5 s while it moves 0.3 m sideways, so the cloth buckles and
# folds onto itself in layers. Self-collision keeps every particle 4 cm
# from the cloth's triangles and from the particles it shares no spring with
# (contact lists from hashed grids, rebuilt when the particles have moved
# 8.75 mm relative to each other), with Coulomb friction between the layers,
# so the folds pile up instead of passing through each other.
#
# Try: drop the self_collision entry (the layers sink into each other and
# the heap flattens); thickness: 0.02 (thinner layers, less than half the
# particle spacing: the triangles still hold them, 2 cm apart).
name: cloth heap
dt: 0.001
integrator: symplectic_euler
drag: 0.002
bodies:
  - type: cloth
    size: [1.0, 1.0]
    resolution: [20, 20]
    mass: 0.4
    position: [0.0, 0.55, 0.0]
    orientation: vertical
    springs:
      structural: {ks: 150.0, kd: 0.05}
      shear: {ks: 40.0, kd: 0.02}
      bending: {ks: 1.0, kd: 0.005}
    pins:
      - {at: top_edge, motion: {type: keyframes, keys: [{time: 0.0}, {time: 1.5, offset: [0.0, -0.95, 0.3]}]}}
obstacles:
  - {type: plane, name: ground, point: [0.0, 0.0, 0.0], normal: [0.0, 1.0, 0.0], friction: 0.6}
constraints:
  - {type: self_collision, thickness: 0.04, friction: 0.3}
relaxation: {iterations: 4, method: jacobi}
camera: {position: [0.0, 1.3, 0.86], target: [0.0, 0.58, 0.05], follow: true}   # from above and in front, down with the cloth onto its heap
