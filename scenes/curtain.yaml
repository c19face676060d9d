# Curtain: many pins along a rail.
#
# A 1.6 m x 1.2 m curtain hangs from nine rings spaced along its top edge
# (every fourth particle). Between the rings the top edge sags into
# scallops; a gusting breeze from the window behind it makes it billow.
#
# Try: pins: [top_edge] (a straight top); fewer rings, e.g. [0, 16, 32];
# wind speed 4 or gust 1.0; drag the bottom hem in the viewer.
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
    pins: [0, 4, 8, 12, 16, 20, 24, 28, 32]
wind: {direction: [0.0, 0.0, 1.0], speed: 1.5, coupling: 0.6, gust: 0.8, gust_frequency: 0.4}
constraints:
  - {type: distance, springs: structural, max_stretch: 0.05}
  - {type: relaxation, iterations: 8}
