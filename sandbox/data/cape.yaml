# Placeholder until scenes/cape.yaml lands (issue 3); this file must then be a copy of it.
name: cape
dt: 0.0005
integrator: symplectic_euler
drag: 0.002
bodies:
  - type: cloth
    name: cape
    size: [1.0, 1.4]
    resolution: [20, 28]
    mass: 0.5
    position: [0.0, 1.0, 0.0]
    springs:
      structural: {ks: 800.0, kd: 0.4}
      shear: {ks: 200.0, kd: 0.1}
      bending: {ks: 40.0, kd: 0.02}
    pins: [top_edge]
wind:
  direction: [1.0, 0.0, -0.6]
  speed: 3.0
  coupling: 1.5
  gust: 0.6
  gust_frequency: 0.7
