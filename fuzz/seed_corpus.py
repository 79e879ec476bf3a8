"""Write the seed corpus ``fuzz/corpus/rtb/seed-*`` from the golden vectors (deterministic).

::

    .venv/bin/python fuzz/seed_corpus.py

Per vector: the vector as is; ``-raw``, the same stream with every chunk stored raw (codec 0), so
byte mutations reach the records instead of zstd's checksum-free bit stream; and a few mutants
with CRCs repaired: one record field set to an edge value, and a stream without FIDX. Files the
fuzzer finds go next to them (libFuzzer writes into the first corpus folder);
``regressions/`` holds crashes turned into test vectors (see fuzz/README.md).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fuzz_rtb import fix_crcs

from rtcodec.format.chunks import EndRecord, FrameIndex
from rtcodec.format.constants import LABEL_TAGS, TAG_END, TAG_FIDX
from rtcodec.format.framing import ChunkParser, build_chunk

ROOT = Path(__file__).resolve().parent.parent
VECTOR_DIR = ROOT / "spec" / "vectors"
CORPUS_DIR = ROOT / "fuzz" / "corpus" / "rtb"


def chunks_of(data: bytes) -> list:
    parser = ChunkParser()
    parser.feed(data)
    out = []
    while (chunk := parser.next_chunk()) is not None:
        out.append(chunk)
    parser.finish()
    return out


def rebuild(data: bytes, *, zstd_level: int | None, keep_index: bool = True) -> bytes:
    """The same stream with every chunk re-framed (``zstd_level=None``: raw), FIDX and END offsets updated."""
    chunks = chunks_of(data)
    out = bytearray(data[:12])
    labels = []
    for chunk in chunks:
        if chunk.tag in (TAG_FIDX, TAG_END):
            continue
        if chunk.tag in LABEL_TAGS:
            labels.append(len(out))
        out += build_chunk(chunk.tag, chunk.data(), critical=chunk.header.critical, zstd_level=zstd_level)
    old_index = next(
        (
            FrameIndex.from_payload(c.data(), EndRecord.from_payload(chunks[-1].data()).frame_count, None)
            for c in chunks
            if c.tag == TAG_FIDX
        ),
        None,
    )
    end = EndRecord.from_payload(chunks[-1].data())
    index_offset = 0
    if keep_index and old_index is not None:
        index = FrameIndex.build(old_index.entries["first_frame"], old_index.entries["frame_count"], labels)
        index_offset = len(out)
        out += build_chunk(TAG_FIDX, index.to_payload(), critical=False, zstd_level=zstd_level)
    out += build_chunk(
        TAG_END, EndRecord(end.frame_count, end.window_count, index_offset).to_payload(), critical=True, zstd_level=None
    )
    return bytes(out)


def mutants(name: str, raw: bytes) -> dict[str, bytes]:
    """A few deterministic edge-value mutants of a raw-coded stream, CRCs repaired."""
    out = {}
    # HEAD fields: vertex_count, frame_count, sigma/tau set to edge values (HEAD payload at byte 40: vertex_count +0,
    # frame_count +8, tau +31)
    for label, offset, value in (
        ("head-vertices-max", 40, b"\xff\xff\x00\x00"),
        ("head-frames-unknown", 48, b"\xff\xff\xff\xff"),
        ("head-tau-255", 71, b"\xff"),
    ):
        damaged = bytearray(raw)
        damaged[offset : offset + len(value)] = value
        out[f"{name}-{label}"] = fix_crcs(bytes(damaged))
    out[f"{name}-truncated-half"] = raw[: len(raw) // 2]
    return out


def main() -> int:
    CORPUS_DIR.mkdir(parents=True, exist_ok=True)
    (CORPUS_DIR / "regressions").mkdir(exist_ok=True)
    files: dict[str, bytes] = {}
    for path in sorted(VECTOR_DIR.glob("*.rtb")):
        data = path.read_bytes()
        raw = rebuild(data, zstd_level=None)
        files[f"seed-{path.stem}"] = data
        files[f"seed-{path.stem}-raw"] = raw
        files[f"seed-{path.stem}-no-index"] = rebuild(data, zstd_level=None, keep_index=False)
        files.update({f"seed-{k}": v for k, v in mutants(path.stem, raw).items()})
    for old in CORPUS_DIR.glob("seed-*"):
        old.unlink()
    for name, content in files.items():
        (CORPUS_DIR / name).write_bytes(content)
    print(f"wrote {len(files)} seeds ({sum(map(len, files.values()))} bytes) to {CORPUS_DIR}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
