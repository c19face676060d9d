# Stiff cloth: where the step-size limit bites.
#
# A stiff 24 x 24 cloth (structural ks = 4000 N/m on 0.87 g particles) hangs
# from its top edge. Its fastest mode has w of roughly 2 sqrt(sum of ks / m),
# a few thousand rad/s, so symplectic Euler is stable only for dt below about
# 4e-4 s (measured: 4.0e-4 runs, 4.1e-4 diverges); the scene runs at
# dt = 2e-4 s, i.e. 5,000 substeps per simulated second, which is why stiff
# cloth is expensive with explicit integrators.
#
# Try: --dt 6e-4 (symplectic Euler blows up within a few frames: the
# "diverged" message says when); --integrator rk4 --dt 5e-4 (RK4's larger
# stability interval, |w dt| < 2.83, at four evaluations per step);
# --integrator explicit_euler (diverges at any dt without enough damping);
# --integrator backward_euler --dt 2e-2 (implicit: stable at 50x the step
# where symplectic Euler diverges, 4.1e-4 s, about 120 CG iterations a step).
name: stiff cloth
dt: 0.0002
integrator: symplectic_euler
bodies:
  - type: cloth
    size: [1.0, 1.0]
    resolution: [24, 24]
    mass: 0.5
    position: [0.0, 1.0, 0.0]
    orientation: vertical
    springs:
      structural: {ks: 4000.0, kd: 0.05}
      shear: {ks: 1000.0, kd: 0.02}
      bending: {ks: 200.0, kd: 0.01}
    pins: [top_edge]
