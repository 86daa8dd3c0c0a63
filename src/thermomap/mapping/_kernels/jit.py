"""The numba decorators of the kernels, and what happens without numba.

With numba installed the kernels are compiled (``numba.njit``, cached on disk, no GIL, NumPy's error
model); without it they stay plain Python functions, far too slow for real clouds but still runnable,
which is how the tests check them against the NumPy path on small inputs. :data:`HAVE_NUMBA` says which
is the case.

numba's disk cache checks only the source file of the function it compiled: a kernel that inlines or
calls a function of another module (:mod:`.lens` into :mod:`.per_point` and :mod:`.lean`) would keep its
cached machine code when only that other module changed (an edit, an upgrade over an old install). So on
import the package's sources are fingerprinted, and the cached kernels in its ``__pycache__`` are dropped
whenever the fingerprint differs from the one they were compiled with (:func:`drop_stale_cache`).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from thermomap._numba_cache import CACHE

__all__ = ["FASTMATH", "HAVE_NUMBA", "drop_stale_cache", "jit", "jit_fast", "jit_inline"]

try:  # pragma: no cover - depends on the environment
    import numba
except ImportError:  # pragma: no cover
    numba = None  # type: ignore[assignment]
HAVE_NUMBA = numba is not None

F = TypeVar("F", bound=Callable[..., Any])

_STAMP = "kernel-sources.sha256"


def drop_stale_cache(package_dir: Path = Path(__file__).parent) -> bool:
    """Delete the numba cache files of ``package_dir`` compiled from other sources than the present ones.

    The fingerprint is the SHA-256 of every ``*.py`` file of the package; it is kept beside the cache
    (``__pycache__/kernel-sources.sha256``). A folder that cannot be written (a read-only install) is left
    alone: numba then caches elsewhere. Returns whether stale files were dropped.
    """
    digest = hashlib.sha256()
    for source in sorted(package_dir.glob("*.py")):
        digest.update(source.name.encode())
        digest.update(source.read_bytes())
    fingerprint = digest.hexdigest()
    cache = package_dir / "__pycache__"
    stamp = cache / _STAMP
    try:
        if stamp.read_text(encoding="ascii") == fingerprint:
            return False
    except OSError:
        pass
    try:
        stale = [*cache.glob("*.nbi"), *cache.glob("*.nbc")]
        for path in stale:
            path.unlink(missing_ok=True)
        cache.mkdir(exist_ok=True)
        handle, temporary = tempfile.mkstemp(dir=cache, prefix=".stamp-")
        with os.fdopen(handle, "w", encoding="ascii") as stream:
            stream.write(fingerprint)
        Path(temporary).replace(stamp)
    except OSError:
        return False
    return bool(stale)


if HAVE_NUMBA:
    drop_stale_cache()

# fastmath without "nnan" / "ninf": NaN and infinity keep their meaning (invalid points, the status
# tests); what is left allows fused multiply-adds and reassociation, which moves projections by
# ~1e-13 px (measured; tests bound it at 1e-9 px).
FASTMATH = {"nsz", "arcp", "contract", "reassoc"}


def jit(fn: F) -> F:
    """Compile ``fn`` with numba (cached, no GIL, NumPy's error model); ``fn`` itself without numba."""
    if numba is None:
        return fn
    return numba.njit(cache=CACHE, nogil=True, error_model="numpy")(fn)  # type: ignore[return-value]


def jit_fast(fn: F) -> F:
    """As :func:`jit` with the :data:`FASTMATH` flags, for the SIMD loops."""
    if numba is None:
        return fn
    return numba.njit(cache=CACHE, nogil=True, error_model="numpy", fastmath=FASTMATH)(fn)  # type: ignore[return-value]


def jit_inline(fn: F) -> F:
    """As :func:`jit`, inlined into its callers' loops (so that they stay SIMD loops).

    An inlined function takes its caller's ``fastmath`` flags.
    """
    if numba is None:
        return fn
    return numba.njit(cache=CACHE, nogil=True, error_model="numpy", inline="always")(fn)  # type: ignore[return-value]
