"""Scene files: the validated, frozen description of what to simulate.

Data flows one way: YAML (or a dict of the same shape) → :func:`load_scene` → a frozen
:class:`Scene` → :class:`sandbox.system.ParticleSystem`. The parts, each importing only the ones
before it:

- :mod:`.models`: the pydantic schema, declared once (checks, defaults, JSON Schema and
  ``docs/scenes.md`` come from it);
- :mod:`.errors`: :class:`SceneIssue`, :class:`SceneError` and pydantic's errors translated into
  messages with file, line and key;
- :mod:`.checks`: what the schema cannot say (indices, pins, plugins, limits);
- :mod:`.overrides`: ``--set key.path=value``;
- :mod:`.load`: :func:`load_scene`.
"""

from .errors import SceneError, SceneIssue, format_path
from .load import load_scene
from .models import (BoxObstacle, CameraSpec, CapsuleObstacle, ClothBody, ClothSprings, ConstraintSpec,
                     IntegratorSpec, Keyframe, KeyframeMotion, Motion, OrbitMotion, OscillateMotion,
                     ParticleSpec, ParticlesBody, PinGroup, PlaneObstacle, RelaxationSpec, Scene,
                     SphereObstacle, SpringFamily, SpringSpec, WindSpec)

__all__ = [
    "Scene", "SceneError", "SceneIssue", "load_scene", "format_path",
    "ParticlesBody", "ClothBody", "ParticleSpec", "SpringSpec", "SpringFamily", "ClothSprings",
    "IntegratorSpec", "CameraSpec", "WindSpec", "Motion",
    "OrbitMotion", "OscillateMotion", "KeyframeMotion", "Keyframe", "PinGroup",
    "SphereObstacle", "PlaneObstacle", "BoxObstacle", "CapsuleObstacle", "ConstraintSpec", "RelaxationSpec",
]
