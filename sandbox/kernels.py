"""Taichi kernel helpers, and the Taichi 1.7 workarounds the project's kernels follow, stated once.

The rules (each was a bug or a measured slowdown here before it was a rule):

1. **Vector-typed kernel arguments and return types freeze their precision when the module is
   imported** (``ti.types.vector(3, float)`` is resolved then, not when ``ti.init`` chooses f32 or
   f64). Kernels therefore take scalars (``px: float, py: float, pz: float``), ndarrays
   (``ti.types.ndarray()``) or fields, and return results through an ndarray argument.
2. **Small loops run serially on the CPU.** Launching a parallel loop there costs tens of
   microseconds, more than a small system's whole loop; each particle loop is preceded by
   ``ti.loop_config(serialize=system.serial)`` (the force loops by ``system.serial_forces``). The
   call has to stand right before its loop in the kernel, so it cannot be factored into a helper.
3. **Only a kernel's outermost loops run in parallel.** A loop nested in a runtime loop is
   serial, which is why a compiled frame serialises its substep loop and why step mode unrolls
   relaxation passes at compile time (:mod:`sandbox.step`).
4. **One SNode tree per simulation.** Taichi crashes beyond about 512 trees, and every field
   allocated after the first kernel launch starts a new one: allocate inside
   :func:`sandbox.runtime.batch`.
5. **No NaN test by comparison**: ``x != x`` is not one in Taichi 1.7; use ``ti.math.isnan`` and
   ``ti.math.isinf`` (see ``ParticleSystem._measure_into``).
6. **Taichi scope knows no ``is``, no generator expressions and no data-oriented objects in
   ``ti.static``**: decide such things in Python (a list of terms, a flag) before compiling.
7. **A Python value read in a kernel is a compile-time constant**: runtime parameters live in
   fields (gravity, drag, wind) or are kernel arguments (``dt``).

8. **Compiling spends half its time formatting source positions.** Taichi's frontend writes a
   debug message with the source line and a caret underline (through ``textwrap``) for every
   name it visits, again for every inlined copy of a ``ti.func`` and every ``ti.static``
   unrolling: a cape frame with RK4 formats 130,000 of them for 3,800 distinct positions.
   :func:`memoise_source_positions` (applied by :func:`sandbox.runtime.init`) keeps each distinct
   message, keyed by everything it is made of, which made an integrator switch with a warm
   offline cache 2-3x faster (benchmarks/switch_rate.py). The frontend also reads and tokenises each
   function's source, and re-wraps each of its lines, for every inlined copy (336 times for the
   cape's first frame, for far fewer functions): :func:`memoise_function_source` reads each
   function once (0.17 -> 0.05 s of a 1.4 s first step). What is left of a message's cost was
   mostly ``textwrap`` wrapping lines that fit in 80 columns: :class:`LineWrapper` gives those
   back as textwrap would, without its regular expressions (the cape's render process formats
   3,900 messages: 75-116 ms -> about 50).

9. **Taichi's own small-matrix methods cost compile time at every call** (``@``, ``transpose``,
   ``dot``, ``norm``, ``norm_sqr``, even ``ti.Vector.zero``): each is a generic ``ti.func`` over
   the operands' shapes that the frontend transforms anew for every inlined copy, 1-9 ms a call
   on the 2-core VM, a third of the cape's frame kernel's frontend. The kernels use
   :func:`zeros`, :func:`dot3`, :func:`norm_sqr3`, :func:`norm3`, :func:`mat_vec` and
   :func:`mat_t_vec` instead, which spell out the same sums in the same order (so the same
   floating-point results). They are plain Python functions that build the expressions
   directly, not ``ti.func`` s: a ``ti.func`` costs about a millisecond of frontend a call even
   for ``a[0] * b[0] + a[1] * b[1] + a[2] * b[2]`` (parsing its body is memoised, transforming
   it is not). Their arguments are copied first, as a ``ti.func``'s are, so the IR is the one
   the ``ti.func`` s gave (a switch to RK4 on the cape: the same positions, bit for bit, 0.1 s
   less frontend).

10. **A kernel launched from Python costs far more than the launch itself**: Taichi's path checks
    and converts every argument, looks up the template instance (a data-oriented owner is a
    template, and ``isinstance`` and ``hasattr`` on it go through its ``__getattribute__``) and
    keeps autodiff's books. A call of the compiled step's frame kernel for one step of a 32 x 32
    cloth took 114 us so on the 2-core VM, of which the C++ launch (with the step) was 20.
    :class:`Launch` goes through Taichi once, to compile, and then straight to the C++ launch: 23
    us. Attribute reads on a data-oriented object cost about a microsecond each for the same
    reason, so the compiled step's driver keeps what it reads in a plain object.

11. **Every kernel a process loads costs it 10-45 ms at start, however small** (2-core VM, warm
    offline cache): Taichi's frontend transforms it, and it links what it loads from the cache
    with a copy of its whole runtime module before LLVM compiles it; ``field.from_numpy`` is
    such a kernel for every field it fills. A simulation's set-up therefore fills its small
    fields through :func:`sandbox.runtime.upload`, and :func:`fill` fills every upload of the
    batch in one kernel, one serial task on the CPU (the cape's seven set-up kernels, about
    180 ms, became one of 70-100 ms).

Poses (of pins' and obstacles' motions) travel to kernels as rows of :data:`POSE_SIZE` numbers:
the rotation ``R`` row-major, then the offset (:func:`pack_pose`).
"""

import textwrap
import types

import numpy as np
import taichi as ti
from taichi.lang import impl
from taichi.lang.exception import handle_exception_from_cpp
from taichi.lang.matrix import make_matrix
from taichi.lang.util import cook_dtype
from taichi.types import ndarray_type, primitive_types
from taichi.types.utils import is_real, is_signed

__all__ = ["POSE_SIZE", "pack_pose", "copy", "copy_fields", "fill", "check_upload", "memoise_source_positions",
           "memoise_function_source", "LineWrapper", "zeros", "dot3", "norm_sqr3", "norm3", "mat_vec", "mat_t_vec", "Launch"]

#: numbers in a packed pose: R (3 x 3, row-major) then the offset
POSE_SIZE = 12


def pack_pose(rotation, offset) -> np.ndarray:
    """``(R, d)`` as one row of :data:`POSE_SIZE` numbers (R row-major, then ``d``)."""
    return np.concatenate([np.asarray(rotation, dtype=np.float64).reshape(9), np.asarray(offset, dtype=np.float64)])


# (rule 9: plain functions that Taichi's frontend calls directly; each copies its arguments, as a ti.func
# does)

def _in_kernels(function):
    # marked as Taichi's own functions are, so that the frontend calls it without its warning about a
    # "non-taichi function" (it reads has_print of what it calls so)
    function._is_taichi_function = True
    function.func = types.SimpleNamespace(has_print=False)
    return function


def _value(a):
    return impl.expr_init_func(a)


def _at(a, *index):
    return impl.subscript(None, a, *index)


@_in_kernels
def zeros(dtype, n: int, m: int | None = None):
    """``ti.Vector.zero(dtype, n)`` (or ``ti.Matrix.zero(dtype, n, m)``) in a kernel (rule 9)."""
    return make_matrix([0] * n if m is None else [[0] * m for _ in range(n)], dtype)


@_in_kernels
def dot3(a, b):
    """``a . b`` of two 3-vectors, in a kernel (rule 9)."""
    a, b = _value(a), _value(b)
    return _at(a, 0) * _at(b, 0) + _at(a, 1) * _at(b, 1) + _at(a, 2) * _at(b, 2)


@_in_kernels
def norm_sqr3(a):
    """``|a|^2`` of a 3-vector, in a kernel (rule 9)."""
    a = _value(a)
    return _at(a, 0) * _at(a, 0) + _at(a, 1) * _at(a, 1) + _at(a, 2) * _at(a, 2)


@_in_kernels
def norm3(a):
    """``|a|`` of a 3-vector, in a kernel (rule 9)."""
    a = _value(a)
    return ti.sqrt(_at(a, 0) * _at(a, 0) + _at(a, 1) * _at(a, 1) + _at(a, 2) * _at(a, 2))


@_in_kernels
def mat_vec(m, x):
    """``m x`` for a 3 x 3 matrix and a 3-vector, in a kernel (rule 9)."""
    m, x = _value(m), _value(x)
    return make_matrix([_at(m, r, 0) * _at(x, 0) + _at(m, r, 1) * _at(x, 1) + _at(m, r, 2) * _at(x, 2)
                        for r in range(3)])


@_in_kernels
def mat_t_vec(m, x):
    """``m^T x`` for a 3 x 3 matrix and a 3-vector, in a kernel (rule 9)."""
    m, x = _value(m), _value(x)
    return make_matrix([_at(m, 0, c) * _at(x, 0) + _at(m, 1, c) * _at(x, 1) + _at(m, 2, c) * _at(x, 2)
                        for c in range(3)])


@ti.func
def copy(source: ti.template(), target: ti.template(), serial: ti.template()):
    """``target[p] = source[p]`` for every element (fields of the same shape)."""
    ti.loop_config(serialize=serial)
    for p in range(source.shape[0]):
        target[p] = source[p]


@ti.kernel
def copy_fields(source: ti.template(), target: ti.template(), serial: ti.template()):
    """:func:`copy` as a kernel of its own (from Python)."""
    copy(source, target, serial)


def fill(uploads) -> None:
    """Fill each field of ``uploads``, a list of ``(field, values)``, with its values in one kernel.

    What ``field.from_numpy(values)`` does for each (``values`` of the field's shape, then its
    elements' for vector and matrix fields), in one launch and one compile: where a set-up fills
    ten small fields, ten kernels cost a process's start 10-45 ms each on the 2-core VM (Taichi
    links every kernel it loads with a copy of its runtime module), this one about as much as one
    of them. Floats travel in the runtime's precision (in f64 if a field is), integers as 32-bit
    ones; fields of one or two dimensions.
    """
    from . import runtime

    parts: dict[bool, list] = {False: [], True: []}   # (integral) the values, flat, in the specs' order
    specs, sizes = [], {False: 0, True: 0}
    for field, values in uploads:
        values, (kind, element) = check_upload(field, values), _element(field)
        shape, integral = tuple(field.shape), not is_real(field.dtype)
        parts[integral].append(values.reshape(-1))
        specs.append(types.SimpleNamespace(field=field, integral=integral, offset=sizes[integral], shape=shape,
                                           kind=kind, element=element, width=max(int(np.prod(element)), 1),
                                           count=int(np.prod(shape))))
        sizes[integral] += values.size
    wide = (runtime.current() or ("", "f32"))[1] == "f64" or any(
        s.field.dtype == ti.f64 for s in specs if not s.integral)
    float_type = np.float64 if wide else np.float32
    floats = np.concatenate(parts[False]).astype(float_type) if parts[False] else np.zeros(1, float_type)
    ints = np.concatenate(parts[True]).astype(np.int32) if parts[True] else np.zeros(1, np.int32)
    _fill_kernel(tuple(specs), runtime.backend() in ("x64", "arm64"))(floats, ints)


def check_upload(field, values) -> np.ndarray:
    """``values`` as an array for :func:`fill` to put in ``field``; a ValueError if it cannot."""
    values, shape, (_, element) = np.asarray(values), tuple(field.shape), _element(field)
    if values.shape != shape + element or len(shape) not in (1, 2):
        raise ValueError(f"values of shape {values.shape} for a field of shape {shape} with elements "
                         f"of shape {element} (fields of one or two dimensions)")
    return values


def _element(field) -> tuple[int, tuple]:
    """(0, ()) for a scalar field, (1, (n,)) for a vector field, (2, (n, m)) for a matrix field."""
    if not hasattr(field, "m"):
        return 0, ()
    return (1, (field.n,)) if getattr(field, "ndim", None) == 1 and field.m == 1 else (2, (field.n, field.m))


def _fill_kernel(specs, serial: bool):
    @ti.kernel
    def fill_fields(floats: ti.types.ndarray(), ints: ti.types.ndarray()):
        # on the CPU one serial task, its code inline (a parallel loop a field, a task each, with a
        # ti.func a field took 4x as long to load from the offline cache: the cape, 106 against 21-29 ms);
        # on a GPU a parallel loop a field, not millions of elements on one thread
        if ti.static(serial):
            ti.loop_config(serialize=True)
            for _ in range(1):
                _fill_fields(specs, floats, ints)
        else:
            _fill_fields(specs, floats, ints)

    return fill_fields


@ti.func
def _fill_fields(specs: ti.template(), floats: ti.template(), ints: ti.template()):
    for s in ti.static(specs):
        source, field = ti.static(ints if s.integral else floats, s.field)
        for k in range(s.count):
            at = s.offset + k * s.width
            if ti.static(len(s.shape) == 1 and s.kind == 0):
                field[k] = ti.cast(source[at], field.dtype)
            elif ti.static(len(s.shape) == 1 and s.kind == 1):
                for c in ti.static(range(s.element[0])):
                    field[k][c] = ti.cast(source[at + c], field.dtype)
            elif ti.static(len(s.shape) == 1):
                for i, j in ti.static(ti.ndrange(s.element[0], s.element[1])):
                    field[k][i, j] = ti.cast(source[at + i * s.element[1] + j], field.dtype)
            elif ti.static(s.kind == 0):
                field[k // s.shape[1], k % s.shape[1]] = ti.cast(source[at], field.dtype)
            elif ti.static(s.kind == 1):
                for c in ti.static(range(s.element[0])):
                    field[k // s.shape[1], k % s.shape[1]][c] = ti.cast(source[at + c], field.dtype)
            else:
                for i, j in ti.static(ti.ndrange(s.element[0], s.element[1])):
                    field[k // s.shape[1], k % s.shape[1]][i, j] = ti.cast(
                        source[at + i * s.element[1] + j], field.dtype)


def memoise_source_positions() -> bool:
    """Make Taichi's frontend format each source position's debug message once (rule 8).

    The message is a function of the file, the function, its line offset and indentation, the
    node's kind and span and the source lines it covers; those are the cache key, so the text is
    the same as Taichi's own (an edited and reloaded plugin gets new messages). Returns False where
    this Taichi has no such method (another version), which is then left alone.
    """
    try:
        from taichi.lang.ast.ast_transformer_utils import ASTTransformerContext
    except ImportError:
        return False
    original = getattr(ASTTransformerContext, "get_pos_info", None)
    if original is None:
        return False
    if getattr(original, "_memoised", False):
        return True
    cache: dict = {}

    def get_pos_info(self, node):
        first, last = node.lineno, getattr(node, "end_lineno", None) or node.lineno
        key = (self.file, self.func.func.__name__, self.lineno_offset, self.indent, type(node).__name__,
               first, last, node.col_offset, getattr(node, "end_col_offset", None),
               tuple(self.src[first - 1:last]))
        text = cache.get(key)
        if text is None:
            text = cache[key] = original(self, node)
        return text

    get_pos_info._memoised = True
    ASTTransformerContext.get_pos_info = get_pos_info
    from taichi.lang.ast import ast_transformer_utils

    if getattr(ast_transformer_utils, "TextWrapper", None) is textwrap.TextWrapper:
        ast_transformer_utils.TextWrapper = LineWrapper  # (what the original formats each message with)
    return True


class LineWrapper(textwrap.TextWrapper):
    """``textwrap.TextWrapper`` with a short cut for lines that fit (rule 8).

    Taichi's message for a source position wraps its source line and its caret underline at 80
    columns. Almost every line fits, and for a line of printable ASCII that fits textwrap's answer
    is the line itself without its trailing spaces (nothing to expand, replace or break; leading
    spaces stay on a first line), or nothing for a blank line: given so, without textwrap's
    regular expressions. Any other line, or a wrapper with options that would change that answer,
    goes through textwrap.
    """

    def wrap(self, text: str) -> list[str]:
        if (len(text) <= self.width and text.isascii() and text.isprintable() and self.drop_whitespace
                and not (self.initial_indent or self.fix_sentence_endings) and self.max_lines is None):
            text = text.rstrip(" ")
            return [text] if text else []
        return super().wrap(text)


def memoise_function_source() -> bool:
    """Make Taichi's frontend read each function's source lines once (rule 8).

    Keyed by the function's code object: a plugin edited and reloaded is a new one, so its new
    source is read; the lines are the same text as Taichi's own reading. Returns False where this
    Taichi reads sources some other way (another version), which is then left alone.
    """
    try:
        from taichi.lang import kernel_impl
    except ImportError:
        return False
    read, wrap = getattr(kernel_impl, "getsourcelines", None), getattr(kernel_impl, "textwrap", None)
    if read is None or wrap is not textwrap and not getattr(wrap, "_memoised", False):
        return False
    if getattr(read, "_memoised", False):
        return True
    sources: dict = {}

    def getsourcelines(func):
        key = getattr(func, "__code__", func)
        lines = sources.get(key)
        if lines is None:
            lines = sources[key] = read(func)
        return list(lines[0]), lines[1]

    wrapped: dict = {}

    def fill(text, **options):  # Taichi re-wraps every source line (width 9999: expands its tabs)
        key = (text, tuple(sorted(options.items())))
        out = wrapped.get(key)
        if out is None:
            out = wrapped[key] = textwrap.fill(text, **options)
        return out

    shim = types.SimpleNamespace(**{name: getattr(textwrap, name) for name in textwrap.__all__})
    shim.fill, shim._memoised, getsourcelines._memoised = fill, True, True
    kernel_impl.getsourcelines, kernel_impl.textwrap = getsourcelines, shim
    return True


class Launch:
    """A kernel method of a data-oriented object, called as the method is, launched straight
    through Taichi's C++ launch once compiled (rule 10).

    The first call goes through Taichi's own path (which compiles the kernel and checks the
    arguments); later calls set the arguments on a launch context and launch the compiled kernel
    (a few microseconds besides the launch, against 90 through Taichi's path). A call goes through
    Taichi's path again after Taichi was reset, the first time its numpy arrays have a dtype or a
    number of dimensions (Taichi compiles an instance of the kernel for each), and whenever an
    array is not C-contiguous (Taichi copies it) or not a numpy array.

    For kernels whose arguments are scalars (``float``, integer types) and ``ti.types.ndarray()``
    s passed as numpy arrays, whose only template is the owner, without a return value or
    ``print``: a kernel with other arguments is refused here.
    """

    def __init__(self, owner, name: str):
        self._method = getattr(owner, name)   # Taichi's bound method
        if not hasattr(self._method, "_primal") or self._method._is_staticmethod:
            raise TypeError(f"Launch: {name} is not a kernel method of a data-oriented object")
        kernel = self._method._primal
        arguments = kernel.arguments[1:]   # (the first is the owner)
        kinds = []
        for argument in arguments:
            annotation = argument.annotation
            if id(annotation) in primitive_types.real_type_ids:
                kinds.append(float)
            elif id(annotation) in primitive_types.integer_type_ids and is_signed(cook_dtype(annotation)):
                kinds.append(int)
            elif isinstance(annotation, ndarray_type.NdarrayType) and annotation.dtype is None and not annotation.needs_grad:
                kinds.append(np.ndarray)
            else:
                raise TypeError(f"Launch: {name}'s argument {argument.name} is neither a float, a signed integer "
                                f"nor an ndarray without a dtype")
        if kernel.return_type is not None or kernel.has_print:
            raise TypeError(f"Launch: {name} returns a value or prints")
        self._kernel, self._owner, self._kinds, self._name = kernel, owner, tuple(kinds), name
        self._has_arrays = np.ndarray in kinds
        # Taichi's program, and its compiled instances of the kernel by the arrays' (dtype, ndim)
        self._prog, self._compiled = None, {}

    def __call__(self, *args):
        prog = impl.get_runtime().prog
        kinds = self._kinds
        arrays = tuple((a.dtype, a.ndim) if type(a) is np.ndarray and a.flags.c_contiguous else None
                       for a, kind in zip(args, kinds) if kind is np.ndarray) if self._has_arrays else ()
        t_kernel = self._compiled.get(arrays) if prog is self._prog else None
        if t_kernel is None or len(args) != len(kinds):
            return self._through_taichi(args, prog, arrays)
        context = t_kernel.make_launch_context()
        for i, (kind, value) in enumerate(zip(kinds, args)):
            if kind is float:
                context.set_arg_float((i,), float(value))
            elif kind is int:
                context.set_arg_int((i,), int(value))
            else:
                context.set_arg_external_array_with_shape((i,), value.ctypes.data, value.nbytes, value.shape, 0)
        try:
            prog.launch_kernel(prog.compile_kernel(prog.config(), prog.get_device_caps(), t_kernel), context)
        except Exception as e:   # (as Taichi's path reports it)
            raise handle_exception_from_cpp(e) from None

    def _through_taichi(self, args, prog, arrays) -> None:
        if len(args) != len(self._kinds):
            raise TypeError(f"{self._name} takes {len(self._kinds)} arguments, got {len(args)}")
        self._method(*args)
        if prog is not self._prog:
            self._prog, self._compiled = prog, {}
        if None not in arrays:   # (each of Taichi's instances by the arrays' dtypes and dimensions)
            key = self._kernel.ensure_compiled(self._owner, *args)   # (compiled now: the key of that instance)
            self._compiled[arrays] = self._kernel.compiled_kernels[key]
