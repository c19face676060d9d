"""Resource limits, checked before anything is allocated.

A scene file is input from anywhere (a student's mail, a web page), so what it
can make the program do is bounded: its size, how deeply its lists and mappings
nest, how much its YAML aliases expand to, the memory its particles and springs
need, and the substeps a frame of video takes. Each limit has a name; the
command line raises one with ``--limit NAME=VALUE`` and Python code with
``dataclasses.replace(sandbox.limits.LIMITS, NAME=VALUE)`` passed as
``limits=`` (or by assigning to :data:`LIMITS`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from dataclasses import dataclass, field

__all__ = ["Limits", "LIMITS", "available_memory", "scene_counts", "memory_needed", "format_bytes",
           "f32_issues", "memory_issues", "F32_MAX", "F32_TINY"]

F32_MAX = 3.4028234663852886e38   # the largest finite float32
F32_TINY = 1.1754943508222875e-38  # the smallest normal float32; below it a value loses precision or becomes 0

#: bytes of host memory per particle and per spring, measured peak RSS of a cloth built and stepped on the CPU
#: (1024 x 1024: 1.3 GB in f32, 1.5 GB in f64 with RK4) with a margin of about 1.5 for the viewer's meshes
BYTES_PER_PARTICLE, BYTES_PER_SPRING = 800, 256
#: fixed cost of a built scene beyond the Taichi runtime (kernels, the viewer's fields)
BYTES_FIXED = 64 * 2**20


def _limit(default, doc: str):
    return field(default=default, metadata={"doc": doc})


@dataclass(frozen=True)
class Limits:
    """The bounds on what a scene may ask for; each field's ``metadata["doc"]`` says what it bounds."""

    scene_bytes: int = _limit(16 * 2**20, "the size of a scene file [bytes]; 16 MiB holds about 200,000 "
                                          "listed particles with their springs")
    nesting: int = _limit(64, "how deeply lists and mappings nest (a scene needs about 8; libyaml stops "
                              "at 1000 whatever this says)")
    alias_values: int = _limit(100_000, "the values YAML aliases (`*name`) may expand to in one file")
    memory: int | None = _limit(None, "the memory [bytes] the scene's particles and springs may need, "
                                      "estimated before they are built; default: what the machine has "
                                      "available at the time")
    substeps_per_frame: int = _limit(10_000, "steps of dt in one frame of the video or the viewer")

    def with_text(self, text: str) -> Limits:
        """A copy with ``"NAME=VALUE"`` applied (``memory=40G``, ``substeps_per_frame=50000``).

        Raises:
            ValueError: for an unknown name or a value that is not a positive whole number.
        """
        name, sep, value = text.partition("=")
        name = name.strip()
        names = [f.name for f in dataclasses.fields(self)]
        if not sep or name not in names:
            raise ValueError(f"--limit '{text}': expected NAME=VALUE with NAME one of {', '.join(names)}")
        number = _parse_count(value, bytes_=name in ("scene_bytes", "memory"))
        if number is None:
            raise ValueError(f"--limit {name}: expected a positive whole number"
                             f"{' (suffix K, M, G or T for bytes)' if name in ('scene_bytes', 'memory') else ''}"
                             f", found '{value}'")
        return dataclasses.replace(self, **{name: number})


LIMITS = Limits()


def _parse_count(text: str, bytes_: bool) -> int | None:
    match = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]*)?(?:[eE][0-9]+)?)\s*([kKmMgGtT]i?[bB]?)?\s*", text)
    if not match or (match[2] and not bytes_):
        return None
    scale = 1024 ** ("kmgt".index(match[2][0].lower()) + 1) if match[2] else 1
    value = float(match[1]) * scale
    return int(value) if math.isfinite(value) and value >= 1 else None


def available_memory() -> int | None:
    """Bytes of memory this process can still take: MemAvailable, or less under a cgroup limit; None if unknown."""
    found = []
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    found.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    try:
        with open("/sys/fs/cgroup/memory.max") as f:
            top = f.read().strip()
        if top != "max":
            with open("/sys/fs/cgroup/memory.current") as f:
                found.append(max(0, int(top) - int(f.read().strip())))
    except (OSError, ValueError):
        pass
    if not found:
        try:
            found.append(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (ValueError, OSError, AttributeError):
            return None
    return min(found)


def scene_counts(body) -> tuple[int, int]:
    """``(particles, springs)`` a validated body builds into, computed without building it."""
    resolution = getattr(body, "resolution", None)
    if resolution is None:
        return len(body.particles), len(body.springs)
    nx, ny = resolution
    structural = (nx - 1) * ny + nx * (ny - 1)
    shear = 2 * (nx - 1) * (ny - 1)
    bending = max(nx - 2, 0) * ny + nx * max(ny - 2, 0)
    return nx * ny, structural + shear + bending


def memory_needed(particles: int, springs: int, precision: str = "f32") -> int:
    """An estimate of the peak host memory [bytes] a scene of this size takes once built and run."""
    scale = 1.0 if precision == "f32" else 1.25
    return int(BYTES_FIXED + scale * (BYTES_PER_PARTICLE * particles + BYTES_PER_SPRING * springs))


def format_bytes(n: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} PiB"


def f32_issues(data) -> list[tuple[tuple, str]]:
    """Every number in ``data`` (plain dicts and lists) that a 32-bit float cannot hold, with its key path."""
    found, todo = [], [(data, None)]  # (value, trail): trail = (key, parent trail), a path built on demand
    while todo:
        value, trail = todo.pop()
        kind = type(value)
        if kind is dict:
            todo.extend((v, (k, trail)) for k, v in value.items())
        elif kind is list or kind is tuple:
            todo.extend((v, (k, trail)) for k, v in enumerate(value))
        elif (kind is float or kind is int) and not 0 < abs(value) < F32_TINY and not F32_MAX < abs(value) < math.inf:
            continue
        elif kind is float or kind is int:
            path = []
            while trail is not None:
                trail, part = trail[1], trail[0]
                path.append(part)
            found.append((tuple(path[::-1]), value))
    issues = []
    for path, value in sorted(found, key=lambda item: [str(p) for p in item[0]]):
        if abs(value) > F32_MAX:
            issues.append((path, f"{value:g} is beyond the range of f32 (largest {F32_MAX:.3g}); "
                                 "use --precision f64 (precision='f64') or a smaller value"))
        else:
            issues.append((path, f"{value:g} is below the smallest normal f32 ({F32_TINY:.3g}) and would "
                                 "lose its precision or become 0; use --precision f64 (precision='f64')"))
    return issues


def memory_issues(bodies, precision: str, limits: Limits) -> list[tuple[tuple, str]]:
    """One issue if the bodies' particles and springs need more memory than ``limits.memory`` (default:
    what is available now), at the key of the largest body."""
    counts = [scene_counts(body) for body in bodies]
    particles, springs = sum(c[0] for c in counts), sum(c[1] for c in counts)
    needed = memory_needed(particles, springs, precision)
    allowed = limits.memory if limits.memory is not None else available_memory()
    if allowed is None or needed <= allowed:
        return []
    largest = max(range(len(counts)), key=lambda b: memory_needed(*counts[b], precision))
    key = "resolution" if getattr(bodies[largest], "resolution", None) is not None else "particles"
    where = "this machine has" if limits.memory is None else "the limit is"
    return [(("bodies", largest, key),
             f"the scene has {particles:,} particles and {springs:,} springs, which need about "
             f"{format_bytes(needed)} of memory in {precision}; {where} {format_bytes(allowed)} available "
             f"(limit memory; raise it with --limit memory=SIZE, e.g. {format_bytes(needed * 1.1).replace(' ', '')}, "
             "if the estimate is too cautious)")]
