"""The constraint plugin contract."""


from typing import ClassVar

import taichi as ti

__all__ = ["Constraint"]


@ti.data_oriented
class Constraint:
    """Base class of constraint plugins.

    The contract for implementers:

    1. Register with ``@sandbox.register_constraint("my_id")`` (or an entry
       point in the group ``cloth_sandbox.constraints``).
    2. The constructor takes the constraint's scene parameters as keywords.
    3. ``bind(system)`` is called once: allocate fields there, and add any
       :class:`~sandbox.system.ForceTerm` (a repulsion force) to
       ``system.force_terms`` so every acceleration evaluation sees it.
    4. ``project(system, dt)`` moves ``system.x`` to satisfy the constraint,
       in a Taichi kernel, after the integrator's step. Pinned particles
       (``inv_mass == 0``) never move.
    5. ``residual(system)`` returns the largest remaining violation [m].
    """

    name: ClassVar[str] = ""

    def bind(self, system) -> None:
        self.system = system

    def project(self, system, dt: float) -> None:
        """Move positions onto the constraint; the default does nothing."""

    def residual(self, system) -> float:
        return 0.0

    @classmethod
    def describe(cls) -> str:
        doc = (cls.__doc__ or "").strip()
        return doc.splitlines()[0] if doc else cls.__name__
