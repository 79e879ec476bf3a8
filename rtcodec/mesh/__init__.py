"""Base-mesh payload codec: Touma-Gotsman valence connectivity, parallelogram-predicted geometry.

``encode_base_mesh`` / ``decode_base_mesh`` turn one triangle list (any: non-manifold, soups,
unreferenced vertices) and its positions into self-contained bytes and back; the byte layout is
``spec/base-mesh.md``. Arrays only: this package knows nothing of files or chunks.
"""

from rtcodec.mesh.codec import ORDERS, EncodedBaseMesh, decode_base_mesh, encode_base_mesh

__all__ = ["ORDERS", "EncodedBaseMesh", "decode_base_mesh", "encode_base_mesh"]
