"""Where numba keeps the compiled kernels, chosen before numba is imported.

numba caches a kernel beside its source (``__pycache__``) or, when that folder cannot be written (a
read-only install), in the user's cache folder (``~/.cache/numba``); when neither can be written it
refuses to compile a cached kernel at all, so every command would fail with a traceback. :func:`configure`
(called when the package is imported) then points ``NUMBA_CACHE_DIR`` to a private folder in the system's
temporary folder, and when even that cannot be written, :data:`CACHE` is False and the kernels are
compiled anew in each process (slower to start, same results). A ``NUMBA_CACHE_DIR`` set by the user is
left alone.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["CACHE", "cache_dir", "configure"]

CACHE = True
"""Whether the kernels are compiled with ``cache=True`` (False: no writable cache folder anywhere)."""


def _writable(folder: Path) -> bool:
    """Whether a file can be created in ``folder`` (created if missing); tried, not guessed from modes."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError:
        return False
    return True


def cache_dir(package_dir: Path, home_cache: Path, temporary: Path) -> Path | bool:
    """Where numba can cache: True (its own choice works), a folder to set as ``NUMBA_CACHE_DIR``, or
    False (nothing is writable).

    Parameters
    ----------
    package_dir
        The kernels' folder (numba's first choice is its ``__pycache__``).
    home_cache
        The user's cache folder (numba's second choice; ``$XDG_CACHE_HOME`` or ``~/.cache``).
    temporary
        The system's temporary folder.
    """
    if _writable(package_dir / "__pycache__") or _writable(home_cache / "numba"):
        return True
    private = temporary / f"thermomap-numba-cache-{os.getuid()}"
    return private if _writable(private) else False


def configure() -> None:
    """Set ``NUMBA_CACHE_DIR`` (or :data:`CACHE` = False) when numba could not cache where it would."""
    global CACHE
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    home_cache = Path(os.environ.get("XDG_CACHE_HOME") or Path(os.environ.get("HOME", "/")) / ".cache")
    kernels = Path(__file__).parent / "mapping" / "_kernels"
    chosen = cache_dir(kernels, home_cache, Path(tempfile.gettempdir()))
    if isinstance(chosen, Path):
        os.environ["NUMBA_CACHE_DIR"] = str(chosen)
    CACHE = chosen is not False
