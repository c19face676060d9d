# XPBD cloth: a soft and a stiff cloth side by side, their stiffness set by compliance.
#
# Two 0.6 m cloths (16 x 16, 0.2 kg) start level, held at two corners, and
# fall. Each has an xpbd constraint on its springs (extended position-based
# dynamics, constraints/xpbd.py) with a compliance [m/N] per spring family,
# the inverse of a spring stiffness:
#   soft (red):   structural 5e-2, shear 1e-1, bending 1     (20, 10, 1 N/m)
#   stiff (blue): structural 1e-6, shear 1e-5, bending 1e-2  (1e6, 1e5, 100 N/m)
# The springs themselves are weak (ks 0.5 N/m): the compliance sets the
# stiffness. The soft cloth's stretch does not change with the iteration
# count (10 by default) or dt: that is what XPBD's multipliers buy over the
# plain distance projection. The stiff cloth is at the rigid end (compliance
# / dt^2 far below the inverse masses), where XPBD is plain projection and
# stretches less with every iteration; springs that stiff would need dt below
# about 1e-5 s with symplectic Euler (here 2e-3 s).
#
# Try: `relaxation: {iterations: 50}` (soft: the same, stiff: stiffer);
# --dt 0.001; a compliance of 0 (rigid, as the distance projection);
# --integrator verlet or rk4 (every integrator works with it).
name: soft and stiff xpbd cloth
dt: 0.002
integrator: symplectic_euler
drag: 0.004                 # [N s/m] per particle: air damps the swing (5 /s for these light particles)
bodies:
  - type: cloth
    name: soft
    size: [0.6, 0.6]
    resolution: [16, 16]
    mass: 0.2
    position: [-0.4, 1.4, 0.3]   # level, the held edge at z = 0
    orientation: horizontal
    springs:
      structural: {ks: 0.5, kd: 0.01}
      shear: {ks: 0.5, kd: 0.005}
      bending: {ks: 0.05, kd: 0.001}
    pins: [top_left, top_right]
  - type: cloth
    name: stiff
    size: [0.6, 0.6]
    resolution: [16, 16]
    mass: 0.2
    position: [0.4, 1.4, 0.3]
    orientation: horizontal
    springs:
      structural: {ks: 0.5, kd: 0.01}
      shear: {ks: 0.5, kd: 0.005}
      bending: {ks: 0.05, kd: 0.001}
    pins: [top_left, top_right]
camera: {position: [0.0, 1.95, 1.4], target: [0.0, 1.13, 0.15]}   # 22 deg above the held edges: never edge-on, level or swung back
constraints:
  - {type: xpbd, body: soft, compliance: {structural: 5.0e-2, shear: 1.0e-1, bending: 1.0}}
  - {type: xpbd, body: stiff, compliance: {structural: 1.0e-6, shear: 1.0e-5, bending: 1.0e-2}}
