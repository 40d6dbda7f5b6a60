"""The profiler's two engines: the switch between them, and loops that numba compiles on first use.

The NumPy code of ``cache``, ``reuse``, ``issue``, ``trace`` and ``report`` is the reference and the
fallback.  Beside a NumPy function that has one sits its compiled twin: a plain loop marked :func:`jit`,
which its caller runs instead where :func:`enabled` (numba installed, ``pip install "ibao_cl[bench]"``,
and not switched off).  The twins give the same arrays, the float sums bit for bit
(``tests/test_cache_model.py`` and ``tests/test_reuse.py`` compare the engines array for array).
``IBAO_CL_PROFILER_ENGINE=numpy`` (or setting :data:`ENGINE`) forces the NumPy engine.

A :func:`jit` loop is compiled by ``numba.njit(cache=True, nogil=True)`` on its first call, or loaded
from numba's cache in ``__pycache__`` (a few seconds, once), so ``import ibao_cl`` does not import numba.
The :func:`jit` loops it calls are compiled first and handed to it in their names' place.  Numba's
cache watches only the file of the loop it compiled: after editing a loop that another module's loops
call (cache.py's set lookup, reuse.py's counting sort), delete that module's ``__pycache__/*.nbi``.
"""

from __future__ import annotations

import importlib.util
import os
import threading
import types
from typing import Callable

#: Whether numba is installed (optional: the "bench" extra).
AVAILABLE = importlib.util.find_spec("numba") is not None

ENV_ENGINE = "IBAO_CL_PROFILER_ENGINE"
#: "auto" (compiled where numba is installed) or "numpy"; read from $IBAO_CL_PROFILER_ENGINE at import.
ENGINE = os.environ.get(ENV_ENGINE, "auto").strip().lower() or "auto"

_COMPILING = threading.RLock()  # re-entered: a loop compiles the loops it calls first


def enabled() -> bool:
    """Whether the compiled engine serves the profiler now (numba installed and not switched off)."""
    if ENGINE not in ("auto", "numpy"):
        raise ValueError(f"{ENV_ENGINE} / _jit.ENGINE must be 'auto' or 'numpy', got {ENGINE!r}")
    return AVAILABLE and ENGINE == "auto"


class Loop:
    """A Python function that numba compiles on its first call (see :func:`jit`)."""

    def __init__(self, function: Callable, inline: bool) -> None:
        self.function = function
        self.inline = inline
        self.__name__, self.__doc__ = function.__name__, function.__doc__
        self._dispatcher = None

    def compiled(self):
        """The numba dispatcher, compiled (or loaded from numba's cache) once."""
        if self._dispatcher is None:
            with _COMPILING:
                if self._dispatcher is None:
                    self._dispatcher = self._compile()
        return self._dispatcher

    def _compile(self):
        import numba

        f = self.function
        scope = dict(f.__globals__)  # the module's own globals stay as they are
        for name in f.__code__.co_names:
            if isinstance(scope.get(name), Loop):
                scope[name] = scope[name].compiled()
        clone = types.FunctionType(f.__code__, scope, f.__name__, f.__defaults__, f.__closure__)
        clone.__qualname__, clone.__module__, clone.__doc__ = f.__qualname__, f.__module__, f.__doc__
        options = {"inline": "always"} if self.inline else {}
        return numba.njit(cache=True, nogil=True, **options)(clone)

    def __call__(self, *args):
        return self.compiled()(*args)

    def __repr__(self) -> str:
        return f"<jit loop {self.function.__module__}.{self.function.__qualname__}>"


def jit(function: Callable | None = None, *, inline: bool = False):
    """Mark a loop for numba, compiled on first call; ``inline=True``: inlined into the loops that call it."""
    if function is None:
        return lambda f: Loop(f, inline)
    return Loop(function, inline)
