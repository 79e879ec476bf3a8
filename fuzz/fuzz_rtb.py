#!/usr/bin/env python3
"""Fuzz the .rtb decoder: every decoding path over one input, only RtcodecError allowed out.

Run (atheris, libFuzzer flags after the corpus folder)::

    .venv/bin/python fuzz/fuzz_rtb.py fuzz/corpus/rtb -rss_limit_mb=512 -timeout=2 -max_total_time=600

Replayed in ordinary CI by ``tests/test_fuzz_corpus.py`` through :func:`fuzz_one` (without atheris).

:func:`fuzz_one` runs, with small :data:`FUZZ_LIMITS` so each input stays well under 1 s and
512 MB: ``rtcodec.decode`` (smoothed as HEAD says, and unsmoothed), the push
``Decoder`` fed in pieces split where the input's bytes say, a ``Reader`` over ``BytesIO``
(iteration, then ``frame(i)`` for every i) and ``inspect`` (strict and not). Anything but an
``RtcodecError`` is a crash, and so is any disagreement between the paths: when ``decode``
accepts the input, the push decoder must return exactly its frames, and so must the reader
when it accepts the input too;
when ``decode`` rejects it, the push decoder and reader iteration must reject it too. (The
reader and ``inspect`` may reject a stream ``decode`` accepts: they check the ancillary frame
index, which the push decoder skips.)

The libFuzzer mutator breaks a CRC with nearly every change, so :func:`custom_mutator` repairs
the CRC-32 of every chunk whose header still parses after mutating (9 times in 10): the
mutations then reach the record parsers and the window decoder, not only the checksum test.
"""

from __future__ import annotations

import io
import sys
import zlib

import numpy as np


def _import_library() -> None:
    """Import every module a decode may reach (lazy imports included), so atheris instruments them."""
    global rtcodec, RtcodecError, Limits, chunk_crc32, _inspect
    import rtcodec
    import rtcodec.stream.reader
    from rtcodec.errors import RtcodecError
    from rtcodec.format.framing import chunk_crc32
    from rtcodec.format.limits import Limits

    try:
        import rtcodec.mesh
    except ImportError:
        pass
    try:
        from rtcodec.stream.inspect import inspect as _inspect
    except ImportError:  # rtinfo's inspect not written yet
        _inspect = None


if __name__ == "__main__":
    import atheris

    with atheris.instrument_imports(include=["rtcodec"]):
        _import_library()
else:
    _import_library()

FUZZ_LIMITS = Limits(
    max_vertex_count=1 << 14,
    max_face_count=1 << 15,
    max_frame_count=1 << 10,
    max_chunk_size=1 << 22,
    max_total_decoded_size=1 << 24,
    max_metadata_size=1 << 16,
)
"""Output of one decode at most 2^10 frames * 2^14 vertices * 12 bytes = 192 MiB, chunks 4 MiB."""

_MAX_RANDOM_ACCESS_FRAMES = 64


class FuzzFinding(AssertionError):
    """The decoding paths disagree about one input (a bug even though nothing crashed)."""


def _split_points(data: bytes) -> list[int]:
    """Up to 7 feed boundaries chosen by the input itself (deterministic per input)."""
    if len(data) < 2:
        return []
    seed = zlib.crc32(data)
    rng = np.random.default_rng(seed)
    count = int(rng.integers(1, 8))
    return sorted({int(x) for x in rng.integers(1, len(data), size=count)})


def _decode(data: bytes, smooth: bool) -> np.ndarray | None:
    try:
        return rtcodec.decode(data, smooth=smooth, limits=FUZZ_LIMITS).vertices
    except RtcodecError:
        return None


def _push(data: bytes, smooth: bool) -> np.ndarray | None:
    decoder = rtcodec.Decoder(smooth=smooth, limits=FUZZ_LIMITS)
    frames = []
    start = 0
    try:
        for cut in _split_points(data) + [len(data)]:
            decoder.feed(data[start:cut])
            start = cut
            frames.extend(decoder)
        decoder.close()
        frames.extend(decoder)
    except RtcodecError:
        return None
    return np.stack(frames) if frames else np.zeros((0, 0, 3), dtype=np.float32)


def _reader(data: bytes, expected: np.ndarray | None) -> None:
    """Iterate a Reader, then ``frame(i)``. It may reject more than ``decode()`` (it checks the
    ancillary frame index, which the push decoder skips) but what it returns must equal decode's."""
    try:
        with rtcodec.open(io.BytesIO(data), smooth=False, limits=FUZZ_LIMITS) as reader:
            frames = np.stack(list(reader))
            if expected is None:
                raise FuzzFinding("Reader iterates an input that decode() rejects")
            if not np.array_equal(frames, expected):
                raise FuzzFinding("Reader iteration differs from decode()")
            for i in range(min(len(reader), _MAX_RANDOM_ACCESS_FRAMES)):
                if not np.array_equal(reader.frame(i), expected[i]):
                    raise FuzzFinding(f"Reader.frame({i}) differs from decode()")
    except RtcodecError:
        return


def fuzz_one(data: bytes) -> None:
    """Run every decoding path over ``data``; raise if anything but RtcodecError escapes or the paths disagree."""
    data = bytes(data)
    plain = _decode(data, smooth=False)
    pushed = _push(data, smooth=False)
    if (plain is None) != (pushed is None):
        raise FuzzFinding(
            f"decode() {'accepts' if plain is not None else 'rejects'} an input that the push decoder "
            f"{'rejects' if plain is not None else 'accepts'}"
        )
    if plain is not None and not np.array_equal(plain, pushed):
        raise FuzzFinding("push decoder frames differ from decode()")
    smoothed = _decode(data, smooth=True)
    if (plain is None) != (smoothed is None):
        raise FuzzFinding("smoothing changes whether the input decodes")
    if smoothed is not None and smoothed.shape != plain.shape:
        raise FuzzFinding("smoothing changes the output's shape")
    _reader(data, plain)
    if _inspect is not None:
        try:
            _inspect(data, strict=False, limits=FUZZ_LIMITS)
        except RtcodecError:
            pass
        try:
            _inspect(data, strict=True, limits=FUZZ_LIMITS)
        except RtcodecError:
            pass  # inspect validates more than decode() needs (e.g. END's frame_index_offset)


# --- mutation helpers (used by the atheris entry point and by corpus seeding) ------------------

_FILE_HEADER_SIZE = 12
_CHUNK_HEADER_SIZE = 28


def fix_crcs(data: bytes) -> bytes:
    """Recompute the CRC-32 of every chunk from the first on, while the headers parse and fit."""
    out = bytearray(data)
    offset = _FILE_HEADER_SIZE
    while offset + _CHUNK_HEADER_SIZE <= len(out):
        header_size = int.from_bytes(out[offset + 4 : offset + 6], "little")
        payload_size = int.from_bytes(out[offset + 8 : offset + 16], "little")
        end = offset + header_size + payload_size
        if header_size < _CHUNK_HEADER_SIZE or end > len(out):
            break
        crc = chunk_crc32(
            bytes(out[offset : offset + 24]),
            bytes(out[offset + _CHUNK_HEADER_SIZE : offset + header_size]),
            bytes(out[offset + header_size : end]),
        )
        out[offset + 24 : offset + 28] = crc.to_bytes(4, "little")
        offset = end
    return bytes(out)


def custom_mutator(data: bytes, max_size: int, seed: int) -> bytes:
    import atheris

    mutated = atheris.Mutate(data, max_size)
    if seed % 10:
        mutated = fix_crcs(mutated)
    return mutated


def test_one_input(data: bytes) -> None:
    fuzz_one(data)


def main() -> None:
    import atheris

    atheris.Setup(sys.argv, test_one_input, custom_mutator=custom_mutator)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
