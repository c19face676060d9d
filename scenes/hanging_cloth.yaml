# Hanging cloth: a square cloth held by its two top corners.
#
# It starts flat and level, held at two corners like a sheet about to be
# hung on a line; it falls, swings, and the hands move 0.2 m towards each
# other over the first 1.5 s (keyframe motions). The top edge, now longer
# than the gap between the hands, sags into a catenary, and the cloth below
# it falls into the classic folds between the pins; the scene's drag (the
# still air) lets the swing die down. A max-stretch distance
# constraint (10 %) stops the soft springs from over-stretching near the
# pins, the classic fix for "rubber" cloth.
#
# Try: drop the motions (pins: [top_left, top_right]); remove the distance constraint and watch the corners stretch; set
# `max_stretch: 0.0` (no stretch at all); `method: jacobi` with fewer
# iterations and compare `Simulation.constraint_residual`; pin `top_edge`.
name: hanging cloth
dt: 0.002
integrator: symplectic_euler
drag: 0.002                 # [N s/m] per particle: the still air damps the swing
bodies:
  - type: cloth
    size: [1.0, 1.0]
    resolution: [24, 24]
    mass: 0.5
    position: [0.0, 1.6, 0.5]   # level, the held edge at z = 0
    orientation: horizontal
    springs:
      structural: {ks: 60.0, kd: 0.02}
      shear: {ks: 15.0, kd: 0.01}
      bending: {ks: 1.0, kd: 0.002}
    pins:
      - {at: top_left, motion: {type: keyframes, keys: [{time: 0.0}, {time: 1.5, offset: [0.2, 0.0, 0.0]}]}}
      - {at: top_right, motion: {type: keyframes, keys: [{time: 0.0}, {time: 1.5, offset: [-0.2, 0.0, 0.0]}]}}
constraints:
  - {type: distance, springs: [structural, shear], max_stretch: 0.1}
relaxation: {iterations: 12}
camera: {position: [0.77, 2.45, 2.37], target: [0.0, 1.15, 0.25]}   # from above the hands: the level start and the drape both fill the view
