"""Honest competitors for evaluating rtcodec, each ``encode(...) -> bytes`` / ``decode(bytes) -> (M, N, 3)``.

Used by ``tools/rd_eval.py`` (and tested by ``tests/test_baselines_*.py``); not part of the
installed package.

- :mod:`.pca`: PCA after Alexa & Mueller (motion removal, SVD, quantised, entropy coded).
- :mod:`.framewise`: raw float32 + zstd, and b-bit quantised frames + zstd.
- :mod:`.meshopt`: meshoptimizer's vertex codec on quantised frame deltas (optional package).
- :mod:`.draco`: Draco per frame plus the cost of restoring vertex order (optional package).
- :mod:`.dembones`: Dem Bones skinning decomposition, quantised (optional package).
- :mod:`.rd`: Pareto fronts and rate ratios at equal distortion.

Only :mod:`.pca`, :mod:`.framewise` and :mod:`.rd` need nothing beyond the
package's own dependencies; the others report ``available() is False`` when
their package is missing.
"""
