"""The default cape reads as cloth: folds, normals that point many ways, and it lies on the runner's back.

Measured through the API as a user would (``sandbox.drape``), on the shipped scene and
resolution: every 0.5 s over t = 0.5 ... 6 s for the shape, every 0.1 s for the contact.
"""

from pathlib import Path

import numpy as np

import sandbox
from sandbox.drape import interior_edges, mean_dihedral_deg, normal_spread

CAPE = Path(__file__).resolve().parent.parent / "scenes" / "cape.yaml"


def back_contact(torso, x: np.ndarray, t: float, free: np.ndarray, gap: float) -> int:
    """How many free particles lie within ``gap`` of the capsule's back (behind its axis, beside its cylinder)."""
    pose = torso.pose_at(t)
    q = (x - pose.center) @ pose.rotation      # body frame: the runner runs towards -z
    along = q @ torso.axis
    near = torso.signed_distance(x, t) < torso.spec.margin + gap
    return int(np.count_nonzero(near & free & (q[:, 2] > 0.0) & (np.abs(along) < torso.half[0])))


def test_default_cape_folds_drapes_and_lies_on_the_back():
    sim = sandbox.Simulation(CAPE)
    cape = sim.system.arrays.bodies[0]
    triangles, free = cape.triangles, ~sim.system.arrays.pinned
    pairs = interior_edges(triangles)
    torso = next(o for o in sim.obstacles if o.name == "torso")
    period = torso.spec.motion.period
    tenth = round(0.1 / sim.dt)
    dihedral, spread, touching = [], [], {}
    for k in range(1, 61):                      # t = 0.1 ... 6 s
        sim.step(tenth)
        x, t = sim.positions(), sim.time
        if k >= 5 and k % 5 == 0:
            dihedral.append(mean_dihedral_deg(x, triangles, pairs))
            spread.append(normal_spread(x, triangles))
        if k >= 5:
            touching.setdefault(int(t // period), []).append(back_contact(torso, x, t, free, gap=0.01) >= 5)
    assert len(dihedral) == 12
    assert np.median(dihedral) >= 8.0, dihedral          # a flat board: 0.9 deg
    assert np.median(spread) >= 0.15, spread             # a flat board: 0.007
    for lap, samples in touching.items():                # lap 0 and most of lap 1
        assert np.mean(samples) >= 0.75, (lap, samples)
