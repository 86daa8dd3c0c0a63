"""The compiled loops of the mapping: numba kernels behind :mod:`thermomap.mapping.backends`.

Each module holds one part; none re-exports another's names:

- :mod:`.jit`: the numba decorators (plain Python functions without numba, :data:`~.jit.HAVE_NUMBA`);
- :mod:`.lens`: the camera parameter vector and the camera models (rigid transform, pinhole
  radial-tangential and fisheye distortion, pixel mapping), written once for every kernel;
- :mod:`.per_point`: the float64 per-point pass (projection, depth test, bilinear lookup) and the
  silhouette arcs;
- :mod:`.texel`: the per-frame texel table and the pass that reads it (an opt-in variant);
- :mod:`.lean`: the float32 pass that writes only a temperature and a code per point;
- :mod:`.mesh`: the rasteriser and the ring mesh's normals and edge tests.

What the fast paths do and what they were measured at: ``docs/mapping-performance.md``.
"""
