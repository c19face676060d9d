# Flag in the wind.
#
# A 1.2 m x 0.8 m flag pinned along its left edge to a pole, in a steady
# wind with gusts that travel downwind along it, so waves run from the pole
# to the free edge.
#
# Try: gust: 0 (a steady wind: the flag streams and flutters less);
# speed: 8 (a gale; watch the energy in the viewer's panel);
# integrator: explicit_euler (unstable) or rk4 (four times the cost).
name: flag in wind
dt: 0.002
integrator: symplectic_euler
bodies:
  - type: cloth
    size: [1.2, 0.8]
    resolution: [30, 20]
    mass: 0.3
    position: [0.6, 1.6, 0.0]
    orientation: vertical
    springs:
      structural: {ks: 60.0, kd: 0.02}
      shear: {ks: 15.0, kd: 0.01}
      bending: {ks: 2.0, kd: 0.002}
    pins: [left_edge]
wind: {direction: [1.0, 0.0, 0.3], speed: 5.0, coupling: 2.0, gust: 0.5, gust_frequency: 1.0}
constraints:
  - {type: distance, springs: structural, max_stretch: 0.05}
relaxation: {iterations: 8}
camera: {position: [0.6, 1.4, 3.5], target: [0.6, 1.3, 0.0]}
