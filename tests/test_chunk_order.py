"""The chunk order of spec 3.1, as the decoder, inspect and the reader's random access see it.

Each case edits the chunk sequence of a reference vector (FIDX and END rebuilt to match) and checks
that the three consumers agree: the same error class and message, or the same frames.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

import rtcodec
from rtcodec.errors import CorruptDataError, RtbFormatError, TruncatedError, UnsupportedVersionError
from rtcodec.format.chunks import EndRecord, FrameIndex
from rtcodec.format.constants import FILE_HEADER_SIZE, LABEL_TAGS, TAG_END, TAG_FIDX
from rtcodec.format.framing import Chunk, ChunkHeader, ChunkParser, build_chunk, build_file_header
from rtcodec.stream.grammar import ChunkGrammar, Position

VECTORS = Path(__file__).resolve().parent.parent / "spec" / "vectors"
UNKNOWN_ANCILLARY = (b"zzZZ", build_chunk(b"zzZZ", b"private data", critical=False))
UNKNOWN_CRITICAL = (b"ZZZZ", build_chunk(b"ZZZZ", b"must understand", critical=True))


def _chunks(name: str) -> tuple[bytes, list[tuple[bytes, bytes]]]:
    """The file header and ``(tag, chunk bytes)`` of every chunk of vector ``name``."""
    data = (VECTORS / name).read_bytes()
    parser = ChunkParser()
    parser.feed(data)
    chunks = []
    while (chunk := parser.next_chunk()) is not None:
        chunks.append((chunk.tag, data[chunk.header.offset : chunk.header.offset + chunk.header.total_size]))
    return data[:FILE_HEADER_SIZE], chunks


def _chunk(name: str, tag: bytes) -> tuple[bytes, bytes]:
    return next(c for c in _chunks(name)[1] if c[0] == tag)


def _build(name: str, edit) -> bytes:
    """Vector ``name`` with its chunk list edited by ``edit(tags, chunks)``; the last FIDX and END rebuilt."""
    file_header, chunks = _chunks(name)
    tags = [tag for tag, _ in chunks]
    end = EndRecord.from_payload(_payload(chunks[tags.index(TAG_END)][1]))
    chunks = edit(tags, chunks) or chunks
    out, labels, index = bytearray(file_header), [], 0
    last_index = max((i for i, (tag, _) in enumerate(chunks) if tag == TAG_FIDX), default=None)
    for i, (tag, raw) in enumerate(chunks):
        if tag in LABEL_TAGS:
            labels.append(len(out))
        if i == last_index:
            old = FrameIndex.from_payload(_payload(raw), end.frame_count, None)
            index = len(out)
            raw = build_chunk(
                TAG_FIDX,
                FrameIndex.build(old.entries["first_frame"], old.entries["frame_count"], labels).to_payload(),
                critical=False,
            )
        elif tag == TAG_END:
            raw = build_chunk(
                TAG_END,
                EndRecord(end.frame_count, end.window_count, index).to_payload(),
                critical=True,
                zstd_level=None,
            )
        out += raw
    return bytes(out)


def _payload(raw: bytes) -> bytes:
    parser = ChunkParser()
    parser.feed(build_file_header() + raw)
    return parser.next_chunk().data()


def _at(tag: bytes, nth: int = 0):
    """Index of the ``nth`` chunk tagged ``tag``."""

    def find(tags: list[bytes]) -> int:
        return [i for i, t in enumerate(tags) if t == tag][nth]

    return find


def insert(chunk: tuple[bytes, bytes], before):
    def edit(tags, chunks):
        chunks.insert(before(tags), chunk)

    return edit


def drop(at):
    def edit(tags, chunks):
        del chunks[at(tags)]

    return edit


def swap(a, b):
    def edit(tags, chunks):
        i, j = a(tags), b(tags)
        chunks[i], chunks[j] = chunks[j], chunks[i]

    return edit


def _decode(data: bytes) -> np.ndarray:
    return rtcodec.decode(data, smooth=False).vertices


def _inspect(data: bytes) -> None:
    rtcodec.inspect(data)


def _random_access(data: bytes) -> np.ndarray:
    """Every frame through ``reader[i]``, last window first (each window read from its label chunk)."""
    with rtcodec.open(io.BytesIO(data), smooth=False) as reader:
        frames = [reader[i] for i in reversed(range(len(reader)))]
    return np.stack(frames[::-1])


def _error(consumer, data: bytes) -> RtbFormatError:
    with pytest.raises(RtbFormatError) as caught:
        consumer(data)
    return caught.value


TIME = _chunk("start-time.rtb", b"TIME")
META = _chunk("two-windows.rtb", b"META")

# (vector, edit, error class, words of the message): every consumer raises that, word for word alike
OUT_OF_ORDER = {
    "no HEAD first": ("two-windows.rtb", drop(_at(b"HEAD")), CorruptDataError, "expected 'HEAD' first, found MESH"),
    "second HEAD": (
        "two-windows.rtb",
        insert(_chunk("two-windows.rtb", b"HEAD"), _at(b"LABM")),
        CorruptDataError,
        "expected one 'HEAD', first, found HEAD",
    ),
    "labels before MESH": (
        "two-windows.rtb",
        swap(_at(b"MESH"), _at(b"LABM")),
        CorruptDataError,
        "expected 'MESH' after 'HEAD', found LABM",
    ),
    "FIDX before MESH": (
        "two-windows.rtb",
        insert((TAG_FIDX, _chunk("two-windows.rtb", TAG_FIDX)[1]), _at(b"MESH")),
        CorruptDataError,
        "expected 'MESH' after 'HEAD', found FIDX",
    ),
    "second MESH": (
        "two-windows.rtb",
        insert(_chunk("two-windows.rtb", b"MESH"), _at(b"META")),
        CorruptDataError,
        "expected one 'MESH' before the first window, found MESH",
    ),
    "TIME after MESH": (
        "two-windows.rtb",
        insert(TIME, _at(b"META")),
        CorruptDataError,
        "expected one 'TIME' between 'HEAD' and 'MESH', found TIME",
    ),
    "second TIME": (
        "start-time.rtb",
        insert(TIME, _at(b"MESH")),
        CorruptDataError,
        "expected one 'TIME' between 'HEAD' and 'MESH', found TIME",
    ),
    "table before labels": (
        "small-vertices.rtb",
        swap(_at(b"LABM"), _at(b"RTTC")),
        CorruptDataError,
        "expected a window's 'LABL' or 'LABM', 'FIDX' or 'END ', found RTTC",
    ),
    "second table": (
        "two-windows.rtb",
        insert(_chunk("two-windows.rtb", b"RTTC"), _at(b"LABM", 1)),
        CorruptDataError,
        "expected a window's 'LABL' or 'LABM', 'FIDX' or 'END ', found RTTC",
    ),
    "SMAL before the table": (
        "small-vertices.rtb",
        swap(_at(b"RTTC"), _at(b"SMAL")),
        CorruptDataError,
        "expected 'RTTB' or 'RTTC' after the window's labels, found SMAL",
    ),
    "labels twice": (
        "small-vertices.rtb",
        insert(_chunk("small-vertices.rtb", b"LABM"), _at(b"RTTC")),
        CorruptDataError,
        "expected 'RTTB' or 'RTTC' after the window's labels, found LABM",
    ),
    "SMAL without small vertices": (
        "two-windows.rtb",
        insert(_chunk("small-vertices.rtb", b"SMAL"), _at(b"LABM", 1)),
        CorruptDataError,
        "expected a window's 'LABL' or 'LABM', 'FIDX' or 'END ', found SMAL",
    ),
    "ancillary chunk after the labels": (
        "small-vertices.rtb",
        insert(UNKNOWN_ANCILLARY, _at(b"RTTC")),
        CorruptDataError,
        "expected 'RTTB' or 'RTTC' after the window's labels, found zzZZ",
    ),
    "ancillary chunk before SMAL": (
        "small-vertices.rtb",
        insert(UNKNOWN_ANCILLARY, _at(b"SMAL")),
        CorruptDataError,
        "expected 'SMAL' right after 'RTTB' or 'RTTC', found zzZZ",
    ),
    "FIDX inside a window group": (
        "two-windows.rtb",
        swap(_at(TAG_FIDX), _at(b"RTTC", 1)),
        CorruptDataError,
        "expected 'RTTB' or 'RTTC' after the window's labels, found FIDX",
    ),
    "windows swapped": (
        "two-windows.rtb",
        lambda tags, chunks: chunks[:3] + chunks[5:7] + chunks[3:5] + chunks[7:],
        CorruptDataError,
        "window does not follow the previous one",
    ),
    "critical chunk inside a window group": (
        "small-vertices.rtb",
        insert(UNKNOWN_CRITICAL, _at(b"SMAL")),
        UnsupportedVersionError,
        "unknown critical chunk",
    ),
    "critical chunk before MESH": (
        "two-windows.rtb",
        insert(UNKNOWN_CRITICAL, _at(b"MESH")),
        UnsupportedVersionError,
        "unknown critical chunk",
    ),
    "END before SMAL": ("small-vertices.rtb", drop(_at(b"SMAL")), TruncatedError, "stream ended inside a window"),
    "END before the table": (
        "small-vertices.rtb",
        lambda tags, chunks: chunks[:3] + chunks[-1:],
        TruncatedError,
        "stream ended inside a window",
    ),
}


@pytest.mark.parametrize("case", OUT_OF_ORDER)
def test_out_of_order_chunk_is_the_same_error_for_decoder_and_inspect(case):
    name, edit, error, words = OUT_OF_ORDER[case]
    data = _build(name, edit)
    errors = [_error(consumer, data) for consumer in (_decode, _inspect)]
    for caught in errors:
        assert type(caught) is error, (case, caught)
        assert words in str(caught), (case, caught)
    assert str(errors[0]) == str(errors[1])


# the cases whose defect lies inside a window group that the reader's random access reads (its
# opening reads up to the first window's labels; its index stays valid)
INSIDE_A_WINDOW = [
    "SMAL before the table",
    "ancillary chunk after the labels",
    "ancillary chunk before SMAL",
    "critical chunk inside a window group",
    "END before SMAL",
    "FIDX inside a window group",
]
# and those before the first window, which opening the reader reads
BEFORE_THE_WINDOWS = [
    "no HEAD first",
    "labels before MESH",
    "FIDX before MESH",
    "second MESH",
    "TIME after MESH",
    "second TIME",
    "critical chunk before MESH",
]


@pytest.mark.parametrize("case", INSIDE_A_WINDOW + BEFORE_THE_WINDOWS)
def test_reader_raises_as_the_decoder(case):
    name, edit, error, words = OUT_OF_ORDER[case]
    data = _build(name, edit)
    caught = _error(_random_access, data)
    assert type(caught) is error and words in str(caught), (case, caught)
    assert str(caught) == str(_error(_decode, data))


@pytest.mark.parametrize(
    "name, edit",
    [
        ("small-vertices.rtb", insert(META, _at(b"RTTC"))),  # META anywhere, inside a window group too
        ("small-vertices.rtb", insert(META, _at(b"SMAL"))),
        ("two-windows.rtb", insert(META, _at(b"MESH"))),
        ("two-windows.rtb", insert(META, _at(TAG_END))),
        ("two-windows.rtb", insert(UNKNOWN_ANCILLARY, _at(b"MESH"))),  # unknown ancillary outside window groups
        ("two-windows.rtb", insert(UNKNOWN_ANCILLARY, _at(b"LABM", 1))),
        ("two-windows.rtb", insert(UNKNOWN_ANCILLARY, _at(TAG_END))),
        ("start-time.rtb", insert(META, _at(b"TIME"))),
    ],
)
def test_allowed_chunks_decode_alike(name, edit):
    expected = _decode((VECTORS / name).read_bytes())
    data = _build(name, edit)
    np.testing.assert_array_equal(_decode(data), expected)
    np.testing.assert_array_equal(_random_access(data), expected)
    _inspect(data)


class _Recorder(ChunkGrammar):
    """Records the handler calls; each window is one frame, with small vertices when its payload is b"small"."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.calls = []
        for name in (
            "chunk_HEAD",
            "chunk_META",
            "chunk_TIME",
            "chunk_MESH",
            "chunk_table",
            "chunk_SMAL",
            "chunk_FIDX",
            "chunk_END",
            "chunk_unknown",
        ):
            setattr(self, name, lambda chunk, name=name: self.calls.append((name, chunk.tag)))

    def chunk_labels(self, chunk):
        self.calls.append(("chunk_labels", chunk.tag))
        return LabelHeadStub(self.frames_read, 1, int(chunk.stored == b"small"))

    def window_complete(self, small_chunk):
        self.calls.append(("window_complete", self.frames_read, self.windows_read, small_chunk and small_chunk.tag))


class LabelHeadStub:
    def __init__(self, first_frame: int, frame_count: int, small_count: int):
        self.first_frame, self.frame_count, self.small_count = first_frame, frame_count, small_count


def _stub_chunk(tag: bytes, payload: bytes = b"", critical: bool = True) -> Chunk:
    return Chunk(ChunkHeader(tag, 28, int(critical), 0, len(payload), len(payload), 0, 0), payload)


def test_grammar_hands_each_chunk_to_its_handler_and_counts_windows():
    grammar = _Recorder()
    for chunk in [
        _stub_chunk(b"HEAD"),
        _stub_chunk(b"TIME", critical=False),
        _stub_chunk(b"MESH"),
        _stub_chunk(b"xtra", critical=False),
        _stub_chunk(b"LABM"),
        _stub_chunk(b"META", critical=False),
        _stub_chunk(b"RTTC"),
        _stub_chunk(b"LABL", b"small"),
        _stub_chunk(b"RTTB"),
        _stub_chunk(b"SMAL"),
        _stub_chunk(b"FIDX", critical=False),
        _stub_chunk(b"END "),
    ]:
        grammar.accept(chunk)
    assert grammar.calls == [
        ("chunk_HEAD", b"HEAD"),
        ("chunk_TIME", b"TIME"),
        ("chunk_MESH", b"MESH"),
        ("chunk_unknown", b"xtra"),
        ("chunk_labels", b"LABM"),
        ("chunk_META", b"META"),
        ("chunk_table", b"RTTC"),
        ("window_complete", 0, 0, None),
        ("chunk_labels", b"LABL"),
        ("chunk_table", b"RTTB"),
        ("chunk_SMAL", b"SMAL"),
        ("window_complete", 1, 1, b"SMAL"),
        ("chunk_FIDX", b"FIDX"),
        ("chunk_END", b"END "),
    ]
    assert (grammar.frames_read, grammar.windows_read, grammar.position) == (2, 2, Position.ENDED)
    for tag, critical in ((b"META", False), (b"zzZZ", False), (b"ZZZZ", True)):
        with pytest.raises(CorruptDataError, match="expected nothing after 'END '"):
            grammar.accept(_stub_chunk(tag, critical=critical))


def test_grammar_takes_a_known_tag_whatever_its_critical_flag():
    """spec 3: a known tag with the other criticality is that tag (here: out of order, not skipped)."""
    grammar = _Recorder()
    grammar.accept(_stub_chunk(b"HEAD"))
    with pytest.raises(CorruptDataError, match="expected 'MESH' after 'HEAD', found LABM"):
        grammar.accept(_stub_chunk(b"LABM", critical=False))


def test_grammar_started_between_windows_reads_one_window_group():
    """What the reader's random access does: start at a window's labels, frames counted from its first frame."""
    grammar = _Recorder(Position.BETWEEN_WINDOWS, frames_read=7)
    grammar.accept(_stub_chunk(b"LABM", b"small"))
    assert grammar.in_window_group
    with pytest.raises(CorruptDataError, match="expected 'SMAL' right after 'RTTB' or 'RTTC', found LABM"):
        grammar.accept(_stub_chunk(b"RTTC"))
        grammar.accept(_stub_chunk(b"LABM"))
    assert grammar.calls[-1] == ("chunk_table", b"RTTC")
