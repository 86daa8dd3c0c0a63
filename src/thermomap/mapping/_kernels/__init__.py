"""The compiled loops of the mapping: numba kernels behind :mod:`thermomap.mapping.backends`.

Each module holds one part; none re-exports another's names:

- :mod:`.jit`: the numba decorators (plain Python functions without numba, :data:`~.jit.HAVE_NUMBA`);
- :mod:`.lens`: the camera parameter vector and the camera models (rigid transform, pinhole
  radial-tangential and fisheye distortion, pixel mapping), written once for every kernel;
- :mod:`.bilinear`: the bilinear reading and the depth test the passes share;
- :mod:`.per_point`: the float64 per-point pass (projection, depth test, bilinear lookup);
- :mod:`.texel`: the per-frame texel table and the pass that reads it (an opt-in variant);
- :mod:`.lean`: the float32 pass that writes only a temperature and a code per point;
- :mod:`.surfaces`: the loops that build the depth test's surfaces (ring-mesh normals and edges,
  silhouette arcs, the z-buffer rasteriser).

What the fast paths do and what they were measured at: ``docs/mapping-performance.md``.
"""
