# Tearing: a cloth pulled apart along its top edge.
#
# A 1 x 1 m cloth of 20 x 20 particles hangs from its top edge, held by two
# pin groups: the left half of the edge moves 0.6 m to the left over 2 s, the
# right half 0.6 m to the right. Only the springs between the two groups take
# the stretch, so the top edge tears in the middle first (every spring family
# breaks past 40 % strain, `tear_at: 0.4`), and the tear runs down the cloth
# until it hangs in two pieces. A broken spring is gone for good: no force, no
# energy, no triangle in the picture; r resets the scene and mends it.
#
# Try: tear_at: 1.0 on the shear and bending families (the tear frays
# diagonally); --integrator backward_euler --dt 5e-3 (implicit steps through
# the snap of each break); `constraints: [{type: distance, tear_at: 0.4}]` with
# `relaxation: {method: jacobi}` (an inextensible cloth: the constraint holds
# every spring at its length, breaks it past 40 % and the same springs go;
# with gauss_seidel the stretch piles up where the passes start and it frays).
name: tear
dt: 0.001
integrator: symplectic_euler
drag: 0.002
bodies:
  - type: cloth
    size: [1.0, 1.0]
    resolution: [20, 20]
    mass: 0.4
    position: [0.0, 1.2, 0.0]
    orientation: vertical
    springs:
      structural: {ks: 200.0, kd: 0.05, tear_at: 0.4}
      shear: {ks: 50.0, kd: 0.02, tear_at: 0.4}
      bending: {ks: 5.0, kd: 0.005, tear_at: 0.4}
    pins:
      - {at: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9],
         motion: {type: keyframes, keys: [{time: 0.0}, {time: 2.0, offset: [-0.6, 0.0, 0.0]}]}}
      - {at: [10, 11, 12, 13, 14, 15, 16, 17, 18, 19],
         motion: {type: keyframes, keys: [{time: 0.0}, {time: 2.0, offset: [0.6, 0.0, 0.0]}]}}
camera: {position: [0.0, 1.25, 2.5], target: [0.0, 1.2, 0.0]}   # face on: both pieces, 2.2 m apart at the end, stay in view
