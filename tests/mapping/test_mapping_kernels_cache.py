"""The compiled kernels' disk cache is dropped when any kernel source changes (numba checks only one file)."""

from __future__ import annotations

import shutil
from pathlib import Path

from thermomap.mapping._kernels import jit


def test_cache_files_are_dropped_when_a_kernel_source_changes(tmp_path: Path) -> None:
    package = tmp_path / "kernels"
    shutil.copytree(Path(jit.__file__).parent, package, ignore=shutil.ignore_patterns("__pycache__"))
    cache = package / "__pycache__"
    assert not jit.drop_stale_cache(package)  # nothing cached yet: nothing dropped, the stamp written
    cached = cache / "per_point.project_block-1.py311.nbi"
    cached.write_bytes(b"index")
    (cache / "per_point.project_block-1.py311.1.nbc").write_bytes(b"code")
    assert not jit.drop_stale_cache(package)  # same sources: the cache stays
    assert cached.exists()
    lens = package / "lens.py"
    lens.write_text(lens.read_text() + "\n# changed\n")
    assert jit.drop_stale_cache(package)  # another module's source changed: every cached kernel goes
    assert not cached.exists() and not list(cache.glob("*.nbc"))
    assert not jit.drop_stale_cache(package)
