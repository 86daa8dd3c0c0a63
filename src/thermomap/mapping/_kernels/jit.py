"""The numba decorators of the kernels, and what happens without numba.

With numba installed the kernels are compiled (``numba.njit``, cached on disk, no GIL, NumPy's error
model); without it they stay plain Python functions, far too slow for real clouds but still runnable,
which is how the tests check them against the NumPy path on small inputs. :data:`HAVE_NUMBA` says which
is the case.

numba's disk cache checks only the source file of the function it compiled: a kernel that inlines a
function of another module (:mod:`.lens` into :mod:`.per_point` and :mod:`.lean`) keeps its cached
machine code when only that other module changes. After editing :mod:`.lens`, delete the kernels'
``__pycache__/*.nbi`` and ``*.nbc`` files (a fresh checkout has none).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

__all__ = ["FASTMATH", "HAVE_NUMBA", "jit", "jit_fast", "jit_inline"]

try:  # pragma: no cover - depends on the environment
    import numba
except ImportError:  # pragma: no cover
    numba = None  # type: ignore[assignment]
HAVE_NUMBA = numba is not None

F = TypeVar("F", bound=Callable[..., Any])

# fastmath without "nnan" / "ninf": NaN and infinity keep their meaning (invalid points, the status
# tests); what is left allows fused multiply-adds and reassociation, which moves projections by
# ~1e-13 px (measured; tests bound it at 1e-9 px).
FASTMATH = {"nsz", "arcp", "contract", "reassoc"}


def jit(fn: F) -> F:
    """Compile ``fn`` with numba (cached, no GIL, NumPy's error model); ``fn`` itself without numba."""
    if numba is None:
        return fn
    return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)  # type: ignore[return-value]


def jit_fast(fn: F) -> F:
    """As :func:`jit` with the :data:`FASTMATH` flags, for the SIMD loops."""
    if numba is None:
        return fn
    return numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)(fn)  # type: ignore[return-value]


def jit_inline(fn: F) -> F:
    """As :func:`jit`, inlined into its callers' loops (so that they stay SIMD loops).

    An inlined function takes its caller's ``fastmath`` flags.
    """
    if numba is None:
        return fn
    return numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")(fn)  # type: ignore[return-value]
