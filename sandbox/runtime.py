"""The process-wide Taichi runtime: initialised once, on first use, never at import."""

from __future__ import annotations

import contextlib
import io
import warnings

import numpy as np
import taichi as ti
from taichi.lang.util import to_numpy_type

from .kernels import check_upload, fill, memoise_function_source, memoise_source_positions

__all__ = ["ARCHS", "PRECISIONS", "BackendError", "init", "current", "float_type"]

ARCHS = ("cpu", "gpu", "cuda", "vulkan", "metal")
PRECISIONS = ("f32", "f64")


class BackendError(RuntimeError):
    """The requested Taichi backend is not available on this machine."""


#: Taichi's own IR optimisation passes, without their control-flow-graph part. A compiled step
#: is one large kernel. The full passes grow faster than its size (RK4 on a 128x128 cloth, cold
#: cache, 2-core VM: 10.5 s to compile without them, 128 s with them), almost all of it in the
#: CFG store-to-load forwarding (``CFG_OPTIMIZATION``): 13.7 s with the other passes alone. Those
#: keep the speed: each field access otherwise reloads Taichi's root pointer and redoes its address
#: after every store (LLVM cannot know the store leaves the pointer alone), which made a
#: symplectic Euler step of that cloth 445 us instead of 306, RK4's 2274 instead of 1267.
ADVANCED_OPTIMIZATION = True
CFG_OPTIMIZATION = False

_current: tuple[str, str] | None = None  # (requested arch, precision)
generation = 0  # bumped whenever the runtime is reset; fields of older generations are gone


def _arch_name(arch) -> str:
    return ti.lang.impl.current_cfg().arch.name if arch is None else str(arch)


def init(arch: str = "cpu", precision: str = "f32") -> str:
    """Initialise Taichi for ``arch`` and ``precision`` unless it already is.

    ``gpu`` tries CUDA, Vulkan and Metal in turn and falls back to the CPU with
    a warning. An explicitly named GPU backend that is missing is an error,
    found before anything is reset: the runtime in use and its simulations
    carry on. Changing arch or precision later resets Taichi, which
    invalidates every field (and so every :class:`~sandbox.Simulation`) made
    before.

    Returns:
        The backend actually in use (``"x64"``, ``"arm64"``, ``"cuda"``, ``"vulkan"``, ``"metal"``).
    """
    global _current, generation
    if arch not in ARCHS:
        raise ValueError(f"unknown arch '{arch}'; expected one of {', '.join(ARCHS)}")
    if precision not in PRECISIONS:
        raise ValueError(f"unknown precision '{precision}'; expected f32 or f64")
    if _current == (arch, precision):
        return backend()
    wanted = {"cpu": [ti.cpu], "gpu": [ti.cuda, ti.vulkan, ti.metal], "cuda": [ti.cuda],
              "vulkan": [ti.vulkan], "metal": [ti.metal]}[arch]
    # ti.init resets the running runtime first and then falls back to the CPU for a backend it cannot
    # start, so a missing backend is found out here, while the previous runtime and its fields still work
    available = [a for a in wanted if _supported(a)]
    if not available and arch != "gpu":
        raise BackendError(_missing(arch))
    if not available:
        warnings.warn("no GPU backend (CUDA, Vulkan, Metal) is available; running on the CPU",
                      RuntimeWarning, stacklevel=2)
        available = [ti.cpu]
    previous = _current
    if _current is not None:
        ti.reset()
        _current = None
        generation += 1
    memoise_source_positions()   # compiling twice as fast (see sandbox.kernels, rule 8)
    memoise_function_source()
    got = _start(available, precision)
    _current = (arch, precision)
    if arch == "gpu" and got in ("x64", "arm64") and available != [ti.cpu]:
        warnings.warn("no GPU backend (CUDA, Vulkan, Metal) could be started; running on the CPU",
                      RuntimeWarning, stacklevel=2)
    elif arch in ("cuda", "vulkan", "metal") and got != arch:
        # the driver is there but the device would not start: Taichi fell back to the CPU after the reset;
        # the earlier simulations are gone, but the runtime is put back as it was for new ones
        ti.reset()
        _current = None
        generation += 1
        if previous is not None:
            init(*previous)
        raise BackendError(_missing(arch))
    return got


def _supported(arch) -> bool:
    """Whether Taichi can find ``arch`` on this machine, asked without initialising (or resetting) it."""
    if arch == ti.cpu:
        return True
    with _quiet_stdout():
        return bool(ti.lang.misc.is_arch_supported(arch))


def _start(archs, precision: str) -> str:
    with _quiet_stdout():  # ti.init prints "[Taichi] Starting on arch=..."
        ti.init(arch=archs if len(archs) > 1 else archs[0], default_fp=getattr(ti, precision),
                default_ip=ti.i32, log_level=ti.WARN, random_seed=0,
                advanced_optimization=ADVANCED_OPTIMIZATION, cfg_optimization=CFG_OPTIMIZATION)
    return backend()


def _quiet_stdout():
    return contextlib.redirect_stdout(io.StringIO())


def _missing(arch: str) -> str:
    hint = (" Install a Vulkan driver (Debian/Ubuntu: apt-get install mesa-vulkan-drivers libvulkan1)."
            if arch == "vulkan" else "")
    return f"the {arch} backend is not available on this machine.{hint}"


def backend() -> str:
    """The name of the backend Taichi runs on (``x64``, ``cuda``, ``vulkan``, ...)."""
    return ti.lang.impl.current_cfg().arch.name


def finish() -> None:
    """End the Taichi runtime, if one runs, so that Taichi writes the kernels it compiled to its offline
    cache (2-3 ms). Its program does so when it is finalised, at :func:`ti.reset` or when Python
    collects it, which a process that ends without collecting its garbage never does: one whose
    objects were frozen (:func:`sandbox.cli.entry`) or that leaves by ``os._exit`` (a render
    process). Fields and simulations of the runtime are gone afterwards, as after a reset."""
    global _current, generation
    if _current is None:
        return
    ti.reset()
    _current = None
    generation += 1


def current() -> tuple[str, str] | None:
    """``(arch, precision)`` as requested at the last :func:`init`, or None."""
    return _current


def float_type():
    """The Taichi float type of the current precision."""
    if _current is None:
        raise RuntimeError("the Taichi runtime is not initialised; call sandbox.init() first")
    return getattr(ti, _current[1])


# -- one SNode tree per simulation ------------------------------------------------------
#
# Taichi puts the fields declared between two kernel launches into one SNode tree, and a
# process has at most 512 trees (more segfault). Writing a field (from_numpy, fill, x[i] = ...)
# is a launch, so code that declares a field, fills it, and declares the next one makes a
# tree per field. Inside ``batch()`` writes are queued and run at its end, so every field a
# simulation declares lives in one tree.

_pending: list | None = None
_uploads: list | None = None


@contextlib.contextmanager
def batch():
    """Declare first, fill later: :func:`upload` s and :func:`write` jobs inside run when the block
    ends, the uploads first (all in one kernel), then the jobs in order."""
    global _pending, _uploads
    if _pending is not None:  # nested: the outermost block runs them
        yield
        return
    _pending, _uploads = [], []
    try:
        yield
        queued, uploads = _pending, _uploads
    finally:
        _pending = _uploads = None
    if uploads:
        fill(uploads)
    for job in queued:
        job()


def upload(field, values) -> None:
    """``field.from_numpy(values)``, now or at the end of the enclosing :func:`batch`, where one kernel
    fills every field uploaded in it (:func:`sandbox.kernels.fill`)."""
    values = check_upload(field, values)   # (its shape, at once)
    if _uploads is None:
        field.from_numpy(np.ascontiguousarray(values, dtype=to_numpy_type(field.dtype)))
    else:
        _uploads.append((field, values.copy()))   # (as it is now, as a write job's copy would be)


def write(job) -> None:
    """Run ``job`` (a function that writes fields) now, or at the end of the enclosing :func:`batch`."""
    if _pending is None:
        job()
    else:
        _pending.append(job)
