# Curtain: many pins along a rail, drawn half closed.
#
# A 1.6 m x 1.2 m curtain hangs from nine rings spaced along its top edge
# (every fourth particle). Over the first 2 s the rings slide along the rail
# towards the left one (keyframe motions), gathering the curtain to half its
# width: the cloth between the rings has nowhere to go but out of the plane,
# and falls into vertical folds. A gusting breeze from the window behind it
# makes it billow.
#
# Try: drop the motions (pins: [0, 4, 8, ...]: a flat curtain with scallops
# between the rings); fewer rings, e.g. [0, 16, 32]; wind speed 4 or gust
# 1.0; drag the bottom hem in the viewer.
name: curtain
dt: 0.002
integrator: verlet
drag: 0.0005
bodies:
  - type: cloth
    size: [1.6, 1.2]
    resolution: [33, 25]
    mass: 0.6
    position: [0.0, 1.4, 0.0]
    orientation: vertical
    springs:
      structural: {ks: 60.0, kd: 0.02}
      shear: {ks: 15.0, kd: 0.01}
      bending: {ks: 1.0, kd: 0.002}
    pins:                   # ring k slides 0.1 k m to the left: 0.2 m spacing becomes 0.1 m
      - {at:  0, motion: {type: keyframes, keys: [{time: 0.0}, {time: 2.0, offset: [0.0, 0.0, 0.0]}]}}
      - {at:  4, motion: {type: keyframes, keys: [{time: 0.0}, {time: 2.0, offset: [-0.1, 0.0, 0.0]}]}}
      - {at:  8, motion: {type: keyframes, keys: [{time: 0.0}, {time: 2.0, offset: [-0.2, 0.0, 0.0]}]}}
      - {at: 12, motion: {type: keyframes, keys: [{time: 0.0}, {time: 2.0, offset: [-0.3, 0.0, 0.0]}]}}
      - {at: 16, motion: {type: keyframes, keys: [{time: 0.0}, {time: 2.0, offset: [-0.4, 0.0, 0.0]}]}}
      - {at: 20, motion: {type: keyframes, keys: [{time: 0.0}, {time: 2.0, offset: [-0.5, 0.0, 0.0]}]}}
      - {at: 24, motion: {type: keyframes, keys: [{time: 0.0}, {time: 2.0, offset: [-0.6, 0.0, 0.0]}]}}
      - {at: 28, motion: {type: keyframes, keys: [{time: 0.0}, {time: 2.0, offset: [-0.7, 0.0, 0.0]}]}}
      - {at: 32, motion: {type: keyframes, keys: [{time: 0.0}, {time: 2.0, offset: [-0.8, 0.0, 0.0]}]}}
wind: {direction: [0.0, 0.0, 1.0], speed: 1.5, coupling: 0.6, gust: 0.8, gust_frequency: 0.4}
constraints:
  - {type: distance, springs: structural, max_stretch: 0.05}
relaxation: {iterations: 8}
