"""Numbers fixed by the .rtb v1 spec (spec/rtb-v1.md). Change them only with the spec."""

from __future__ import annotations

from ..numbers import BLEND_STEPS  # noqa: F401  (SMAL's blend weight steps, defined with the maths)

MAGIC = b"\x89RTB\r\n\x1a\n"
"""8 bytes: a non-ASCII first byte, the name, CR LF, ^Z, LF (the PNG trick: text-mode damage shows)."""

VERSION_MAJOR = 1
VERSION_MINOR = 8
FILE_HEADER_SIZE = 12  # magic (8) + major u16 + minor u16

CHUNK_HEADER_SIZE = 28
"""tag 4s, header_size u16, flags u8, codec u8, payload_size u64, decoded_size u64, crc32 u32."""

FLAG_CRITICAL = 0x01
KNOWN_FLAGS = FLAG_CRITICAL

CODEC_RAW = 0
CODEC_ZSTD = 1
KNOWN_CODECS = (CODEC_RAW, CODEC_ZSTD)

# chunk tags, in the order they appear
TAG_HEAD = b"HEAD"  # stream header (critical, first)
TAG_MESH = b"MESH"  # base mesh (critical, second)
TAG_META = b"META"  # JSON metadata (ancillary, optional)
TAG_TIME = b"TIME"  # start time of frame 0 (ancillary, optional, before MESH; since 1.8)
TAG_LABL = b"LABL"  # window header + piece label per vertex, packed (critical)
TAG_LABM = b"LABM"  # window header + piece labels coded over the base mesh (critical; since 1.1)
LABEL_TAGS = (TAG_LABL, TAG_LABM)
TAG_RTTB = b"RTTB"  # the window's quantised rigid transforms (critical)
TAG_RTTC = b"RTTC"  # the same with 2-byte rotation step codes (critical; since 1.2)
TABLE_TAGS = (TAG_RTTB, TAG_RTTC)
TAG_SMAL = b"SMAL"  # the window's small-vertex displacements (critical)
TAG_FIDX = b"FIDX"  # frame index for seeking (ancillary)
TAG_END = b"END "  # end chunk (critical, last)

METRIC_CODES = {"max": 0, "l2": 1}
METRIC_NAMES = {code: name for name, code in METRIC_CODES.items()}

VERTEX_ORDER_USER = 0
VERTEX_ORDER_CANONICAL = 1

MESH_CODEC_RAW = 0  # float32 positions + int32 faces, little-endian
MESH_CODEC_VALENCE = 1  # Touma-Gotsman valence coder (spec/base-mesh.md)

SMALL_CODING_QUANTISED = 0  # integer displacements on a grid, delta over frames
SMALL_CODING_EXACT = 1  # float32 positions bit-exact (the lossless tol = 0 case)
SMALL_CODING_SECTIONS = 2  # as 0, predictors, bitmaps and deltas as three zstd frames (since 1.3)
SMALL_CODING_GRAPH = 3  # as 2, the predictors range-coded over the base mesh's graph (since 1.5)

KEYS_HELD = 0  # RTTB key_interpolation: a key holds until the piece's next key
KEYS_LINEAR = 1  # RTTB key_interpolation: linear between a piece's keys, held after its last

UNKNOWN_FRAME_COUNT = 0xFFFFFFFF
