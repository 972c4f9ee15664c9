"""casadi functions compiled to C once and cached on disk, with the virtual machine as fallback.

casadi evaluates an ``SX`` function in its virtual machine; the MPC's per-iteration derivative
evaluation (all nodes, one mapped call) took 5.1 ms that way and 0.56 ms as compiled C (gcc
-O1; the same numbers). :func:`compiled` generates the C source, compiles it with
the system's C compiler into a shared library named by a hash of the function, and loads it
with ``casadi.external``. A later process finds the library in the cache and loads it at once.

Cache folder: ``$LEGOWHEEL_CACHE`` or ``~/.cache/legowheel``, subfolder ``casadi``. Without a
working compiler (``$CC``, else ``cc``) it warns once and returns the function unchanged: the
results are the same, about 9 times slower.

:class:`BufferedFunction` calls a (compiled or not) function on arrays allocated once: casadi's
ordinary call converts every argument and result to and from its own matrices, 0.1 ms for the
anti-slip's per-tick slip velocities, against a few µs for the evaluation itself.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shlex
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import casadi as ca
import numpy as np

__all__ = ["compiled", "cache_dir", "cache_root", "BufferedFunction"]

_FLAGS = ("-O1", "-shared", "-fPIC")
_warned = False


def cache_root() -> Path:
    """The package's cache folder: ``$LEGOWHEEL_CACHE`` or ``~/.cache/legowheel``."""
    return Path(os.environ.get("LEGOWHEEL_CACHE") or Path.home() / ".cache" / "legowheel")


def cache_dir() -> Path:
    """Where the compiled libraries live."""
    return cache_root() / "casadi"


def _compiler() -> list[str]:
    """The C compiler's command (``$CC`` may carry arguments), or an empty list."""
    cc = os.environ.get("CC")
    if cc:
        return shlex.split(cc)
    found = shutil.which("cc") or shutil.which("gcc")
    return [found] if found else []


def _library_path(fun: ca.Function) -> Path:
    """Named by the function, casadi's version, the flags, the compiler and the machine, so that
    a cache shared across them never loads a library built for another."""
    stamp = " ".join([ca.__version__, *_FLAGS, *_compiler(), platform.machine(), platform.system()])
    key = hashlib.sha1((fun.serialize() + stamp).encode()).hexdigest()[:20]
    return cache_dir() / f"{fun.name()}_{key}.so"


def _build(fun: ca.Function, target: Path) -> None:
    """Generate and compile ``fun`` into ``target`` (written under a temporary name, then moved,
    so that processes building the same library at once do not see a half-written file)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    compiler = _compiler()
    if not compiler:
        raise RuntimeError("no C compiler (set CC, or install gcc)")
    with tempfile.TemporaryDirectory() as tmp:
        generator = ca.CodeGenerator(f"{fun.name()}.c", {"with_header": False})
        generator.add(fun)
        generator.generate(tmp + os.sep)
        handle, partial = tempfile.mkstemp(suffix=".tmp", dir=target.parent)
        os.close(handle)
        try:
            subprocess.run([*compiler, *_FLAGS, "-o", partial, str(Path(tmp) / f"{fun.name()}.c"), "-lm"],
                           check=True, capture_output=True, timeout=600)
            os.replace(partial, target)
        finally:
            if os.path.exists(partial):
                os.remove(partial)


def compiled(fun: ca.Function) -> ca.Function:
    """``fun`` as compiled C (built on first use, then cached), or ``fun`` itself with a warning
    when no library can be built or loaded."""
    global _warned
    target = _library_path(fun)
    try:
        if not target.exists():
            _build(fun, target)
        return ca.external(fun.name(), str(target))
    except (OSError, RuntimeError, subprocess.SubprocessError) as err:
        if not _warned:
            warnings.warn(f"mpc_expert: could not compile {fun.name()} ({err}); using casadi's virtual machine, "
                          "about 9x slower", stacklevel=3)
            _warned = True
        return fun


class BufferedFunction:
    """``fun`` evaluated in place on arrays allocated once (casadi's zero-copy buffer call).

    Calling it copies the arguments into the input buffers, evaluates, and returns the outputs
    as ``(rows, cols)`` arrays (column vectors as ``(rows,)``): views of the output buffers,
    overwritten by the next call. casadi stores matrices column-major, so an output buffer is
    the C-order transpose of its matrix.
    """

    def __init__(self, fun: ca.Function) -> None:
        self._buffer, self._evaluate = fun.buffer()
        self._inputs = [np.zeros(fun.nnz_in(i)) for i in range(fun.n_in())]
        buffers = [np.zeros((fun.size2_out(j), fun.size1_out(j))) for j in range(fun.n_out())]
        for i, a in enumerate(self._inputs):
            self._buffer.set_arg(i, memoryview(a))
        for j, a in enumerate(buffers):
            self._buffer.set_res(j, memoryview(a))
        self._outputs = [a[0] if a.shape[0] == 1 else a.T for a in buffers]

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        for buffer, a in zip(self._inputs, args):
            buffer[:] = a
        self._evaluate()
        return self._outputs
