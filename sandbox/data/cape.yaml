# Cape: the project's default scene.
#
# A cape pinned across the shoulders of a runner who circles a carousel: the
# anchor moves AND turns (an orbit with `turn: true`), speeding up smoothly
# over the first 1.5 s. Only the middle third of the top edge is pinned (the
# shoulders, 0.33 m of a 1 m wide cloth), so the rest of the top edge falls
# over the arms and the cape hangs in folds. It starts spread out flat above
# the runner and falls over the torso, a capsule obstacle on the same orbit,
# so it lies on the runner's back and streams out behind. Distance constraints
# keep the cloth from stretching (max 4 %); the soft springs only give it body,
# and the bending springs are soft enough (0.2 N/m) to let it fold. A gusty
# breeze blows across, and the scene's drag is the still air resisting motion.
#
# Try: `pins: [{at: top_edge, ...}]` (the whole top edge pinned: a board that
# swings); `bending: {ks: 5.0}` (stiff felt); `period: 2.5` for a wilder ride;
# `turn: false` (the cape keeps facing one way and flaps sideways);
# `springs: all` in the distance constraint (stiffer cloth); `method: jacobi`
# in the relaxation; integrator `verlet` or `rk4`; `wind: {speed: 4}` for a
# gale, or no wind at all.
name: cape
dt: 0.0016666666666666668   # 10 substeps per 60 Hz frame
integrator: symplectic_euler
gravity: [0.0, -9.81, 0.0]
drag: 0.0005                # [N s/m] per particle: the air slows the cape a little
bodies:
  - type: cloth
    name: cape
    size: [1.0, 1.2]
    resolution: [28, 32]
    mass: 0.4
    position: [0.0, 1.52, 0.44]  # flat, its top edge over the torso's axis (z = -0.16 m)
    orientation: horizontal
    springs:
      structural: {ks: 40.0, kd: 0.02}
      shear: {ks: 10.0, kd: 0.01}
      bending: {ks: 0.2, kd: 0.001}   # soft: the cloth folds
    pins:
      - at: [9, 10, 11, 12, 13, 14, 15, 16, 17, 18]   # the shoulders: the middle of the top edge
        motion: {type: orbit, center: [-1.6, 0.0, 0.0], axis: [0.0, 1.0, 0.0], period: 4.0,
                 turn: true, spin_up: 1.5}
obstacles:
  - type: capsule
    name: torso
    a: [0.0, 0.55, -0.16]
    b: [0.0, 1.35, -0.16]
    radius: 0.14
    margin: 0.01
    friction: 0.3
    motion: {type: orbit, center: [-1.6, 0.0, 0.0], axis: [0.0, 1.0, 0.0], period: 4.0, turn: true, spin_up: 1.5}
  - type: plane
    name: ground
    point: [0.0, 0.0, 0.0]
    normal: [0.0, 1.0, 0.0]
wind:                         # a gusty breeze across the carousel; the viewer's panel switches it off
  direction: [1.0, 0.0, 0.4]
  speed: 1.5                  # [m/s]
  coupling: 0.8               # [1/s]
  gust: 0.6
  gust_frequency: 0.5         # [Hz]
camera:                       # rides along with the runner, looking at the cape from behind and above
  position: [1.1, 2.3, 2.1]
  target: [0.0, 1.02, 0.25]
  follow: torso
constraints:
  - {type: distance, springs: structural, max_stretch: 0.04}
relaxation: {iterations: 6}   # residual ~1 mm; 10 passes cost a third more per step
