"""The stream layer: encoder, push decoder and reader agree with each other and with tol."""

import io
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from synthetic import rigid_bodies

import rtcodec
from rtcodec import metrics
from rtcodec.errors import InvalidAnimationError, InvalidArgumentError
from rtcodec.stream.encoder import Encoder, EncoderOptions


@pytest.fixture(scope="module")
def animation():
    return rigid_bodies(3, 14, noise=0.002, seed=1)


@pytest.fixture(scope="module")
def encoded(animation):
    return rtcodec.encode(animation, tol=0.05, window=5, mesh_codec="raw")


def test_max_error_within_tol_unsmoothed(animation, encoded):
    decoded = rtcodec.decode(encoded, smooth=False)
    assert decoded.vertices.dtype == np.float32
    assert decoded.vertices.shape == animation.vertices.shape
    assert metrics.max_error(animation.vertices, decoded.vertices) <= 0.05
    np.testing.assert_array_equal(decoded.faces, animation.faces)
    assert decoded.fps == animation.fps


def test_l2_metric_bound(animation):
    data = rtcodec.encode(animation, tol=0.05, metric="l2", mesh_codec="raw")
    decoded = rtcodec.decode(data, smooth=False)
    assert metrics.e2_error(animation.vertices, decoded.vertices) <= 0.05


def test_l2_windows_use_their_room():
    """Metric l2 bounds each window's e2, not each vertex: its windows are max windows at several
    times tol (encode_window), so some vertex goes past tol, every window keeps e2 within it, and
    the file is smaller than the max metric's at the same tol."""
    noisy = rigid_bodies(3, 14, noise=0.02, seed=1)
    tol, window = 0.05, 5
    by_l2 = rtcodec.encode(noisy, tol=tol, metric="l2", window=window, mesh_codec="raw")
    by_max = rtcodec.encode(noisy, tol=tol, window=window, mesh_codec="raw")
    decoded = rtcodec.decode(by_l2, smooth=False).vertices
    for first in range(0, len(decoded), window):
        assert metrics.e2_error(noisy.vertices[first : first + window], decoded[first : first + window]) <= tol
    assert metrics.max_error(noisy.vertices, decoded) > 1.5 * tol
    assert len(by_l2) < 0.7 * len(by_max)


def test_l2_recommended_smoothing_keeps_each_window():
    """HEAD's smoothing, which decoders apply by default, keeps l2's promise window by window, not
    only over the whole stream. 200 noisy frames, where temporal smoothing brings the frames
    nearer, then a last window of one frame after a jump of 3 tol, which every candidate blurs past
    tol: over the stream their e2 stays near 0.1 tol, so a stream-wide check would recommend one."""
    from synthetic import grid_mesh

    from rtcodec.rt.smooth import StreamingSmoother
    from rtcodec.stream.smoothing_check import SmoothingCheck

    base, faces = grid_mesh(3, 3)
    tol = 0.1
    rng = np.random.default_rng(5)
    originals = np.repeat(base[None], 201, axis=0)
    originals[200] += [3 * tol, 0.0, 0.0]
    decoded = (originals + rng.normal(scale=0.3 * tol / np.sqrt(3), size=originals.shape)).astype(np.float32)
    windows = [0] * 200 + [1]
    check = SmoothingCheck(base, faces, tol, "l2")
    for frame, original, window in zip(decoded, originals, windows, strict=False):
        check.push(frame, original, window)
    sigma, tau = check.finish()
    smoother = StreamingSmoother(base, faces, sigma=sigma, tau=tau, frame_count=None)
    smoothed = np.stack([*(f for frame in decoded for f in smoother.push(frame)), *smoother.finish()])
    assert metrics.e2_error(originals[:200], smoothed[:200]) <= tol
    assert metrics.e2_error(originals[200:], smoothed[200:]) <= tol


@pytest.mark.parametrize("mesh_codec", ["raw", "valence"])
def test_l2_exact_windows(mesh_codec):
    """A window that decodes exactly (e2 = 0) ends the l2 search instead of aiming at an unbounded
    tolerance; static frames round-trip."""
    from synthetic import grid_mesh

    base, faces = grid_mesh(4, 5)
    still = rtcodec.Animation(np.repeat(base[None].astype(np.float32), 6, axis=0), faces)
    rising = np.concatenate([still.vertices, rigid_bodies(2, 6, seed=3).vertices[:, : len(base)]])
    for frames in (still.vertices, rising):
        animation = rtcodec.Animation(frames, faces)
        data = rtcodec.encode(animation, tol=0.01, metric="l2", window=6, mesh_codec=mesh_codec)
        assert metrics.e2_error(animation.vertices, rtcodec.decode(data, smooth=False).vertices) <= 0.01


@pytest.mark.parametrize("smooth", [False, True])
def test_random_access_equals_sequential(encoded, smooth, tmp_path):
    path = tmp_path / "a.rtb"
    path.write_bytes(encoded)
    with rtcodec.open(path, smooth=smooth, sigma=1, tau=2) as reader:
        sequential = list(reader)
        assert len(sequential) == len(reader) == 14
        for i in [13, 0, 7, 4, 5, 9, 1, 12]:  # crosses window borders in both directions
            np.testing.assert_array_equal(reader.frame(i), sequential[i])
        np.testing.assert_array_equal(reader.frame(-1), sequential[-1])
    one_shot = rtcodec.decode(encoded, smooth=smooth, sigma=1, tau=2).vertices
    np.testing.assert_array_equal(np.stack(sequential), one_shot)


def test_smoothing_changes_frames_and_off_is_identity(encoded):
    plain = rtcodec.decode(encoded, smooth=False).vertices
    zero = rtcodec.decode(encoded, sigma=0, tau=0).vertices
    smoothed = rtcodec.decode(encoded, sigma=1, tau=3).vertices
    np.testing.assert_array_equal(plain, zero)
    assert not np.array_equal(plain, smoothed)


def test_push_decoder_one_byte_at_a_time(encoded):
    decoder = rtcodec.Decoder(smooth=False)
    frames = []
    for i in range(len(encoded)):
        decoder.feed(encoded[i : i + 1])
        frames.extend(decoder)
    decoder.close()
    assert decoder.eof
    np.testing.assert_array_equal(np.stack(frames), rtcodec.decode(encoded, smooth=False).vertices)


def test_reader_over_unseekable_stream(encoded):
    class Pipe(io.RawIOBase):
        def __init__(self, data):
            self._data = io.BytesIO(data)

        def readable(self):
            return True

        def readinto(self, buffer):
            chunk = self._data.read(min(len(buffer), 3))
            buffer[: len(chunk)] = chunk
            return len(chunk)

    with rtcodec.open(Pipe(encoded), smooth=False) as reader:
        frames = np.stack(list(reader))
        with pytest.raises(InvalidArgumentError):
            reader.frame(0)
    np.testing.assert_array_equal(frames, rtcodec.decode(encoded, smooth=False).vertices)


def test_push_encoder_equals_one_shot(animation, encoded):
    encoder = Encoder(
        animation.faces,
        animation.vertex_count,
        tol=0.05,
        window=5,
        fps=animation.fps,
        frame_count=animation.frame_count,
        options=EncoderOptions(mesh_codec="raw"),
    )
    parts = [encoder.push(frame) for frame in animation]
    parts.append(encoder.finish())
    pushed = b"".join(parts)
    head_end = 12 + len(encoder.header_chunk((0, 0)))
    # encode() rewrites HEAD with the smoothing measured on the whole stream; the rest is identical
    assert pushed[:12] + encoder.header_chunk(encoder.final_smoothing) + pushed[head_end:] == encoded
    assert [w.frame_count for w in encoder.stats.windows] == [5, 5, 4]
    assert encoder.stats.total_size == len(encoded)


def test_process_pool_gives_identical_bytes(animation, encoded):
    with ProcessPoolExecutor(2) as pool:
        parallel = rtcodec.encode(animation, tol=0.05, window=5, mesh_codec="raw", executor=pool, jobs=2)
    assert parallel == encoded


def test_windows_all_meet_tol(animation):
    for window in (1, 3, 14):
        data = rtcodec.encode(animation, tol=0.05, window=window, mesh_codec="raw")
        assert metrics.max_error(animation.vertices, rtcodec.decode(data, smooth=False).vertices) <= 0.05


def test_lossless_is_bit_exact(animation):
    data = rtcodec.encode(animation, tol=0, mesh_codec="raw")
    np.testing.assert_array_equal(rtcodec.decode(data, smooth=False).vertices, animation.vertices)


def test_base_frame_index(animation):
    data = rtcodec.encode(animation, tol=0.05, base_frame_index=3, mesh_codec="raw")
    decoded = rtcodec.decode(data, smooth=False)
    assert metrics.max_error(animation.vertices, decoded.vertices) <= 0.05


def test_encoder_rejects_bad_arguments(animation):
    faces, n = animation.faces, animation.vertex_count
    for kwargs, message in [
        (dict(tol=-1), "tol"),
        (dict(tol=float("nan")), "tol"),
        (dict(tol=1e160), "tol is too large"),
        (dict(tol=0.1, metric="l3"), "metric"),
        (dict(tol=0.1, order="faces"), "order"),
        (dict(tol=0.1, window=0), "window"),
        (dict(tol=0.1, window=4, options=EncoderOptions(base_frame_index=6)), "base frame"),
        (dict(tol=0.1, options={"segmenter": "grow"}), "EncoderOptions"),
        (dict(tol=0.1, segmenter="grow"), "segmenter"),  # tuning goes in options=
    ]:
        with pytest.raises((InvalidArgumentError, TypeError), match=message):
            Encoder(faces, n, **kwargs)
    for options, message in [
        (dict(segmenter="magic"), "segmenter"),
        (dict(smoothing=(1, 300)), "smoothing"),
        (dict(base_frame_index=-1), "base_frame_index"),
    ]:
        with pytest.raises(InvalidArgumentError, match=message):
            EncoderOptions(**options)
    encoder = Encoder(faces, n, tol=0.1, frame_count=2, options=EncoderOptions(mesh_codec="raw"))
    encoder.push(animation.vertices[0])
    with pytest.raises(InvalidAnimationError, match="fewer frames than declared"):
        encoder.finish()
    with pytest.raises(InvalidAnimationError, match="wrong shape"):
        Encoder(faces, n, tol=0.1).push(animation.vertices[0, :-1])


def _triangles(faces):
    """Faces as a sorted set of oriented triangles (each rotated to start at its smallest id)."""
    faces = np.asarray(faces)
    rolled = np.stack([np.roll(faces, -k, axis=1) for k in range(3)], axis=1)
    best = rolled[np.arange(len(faces)), np.argmin(rolled[:, :, 0], axis=1)]
    return sorted(map(tuple, best.tolist()))


@pytest.mark.parametrize("order", ["input", "vertices", "canonical"])
def test_order_modes_decode_the_same_triangles(order):
    animation = rigid_bodies(3, 6, noise=0.002, seed=4)
    shuffled = animation.faces[np.random.default_rng(0).permutation(len(animation.faces))]
    animation = rtcodec.Animation(animation.vertices, shuffled, animation.fps)
    data = rtcodec.encode(animation, tol=0.05, order=order)
    decoded = rtcodec.decode(data, smooth=False)
    if order == "canonical":
        # The stream's vertices are the coder's: match them back through the base frame.
        permutation = [int(np.argmin(np.abs(animation.vertices[0] - v).sum(axis=1))) for v in decoded.vertices[0]]
        assert sorted(permutation) == list(range(animation.vertex_count))
        vertices = animation.vertices[:, permutation]
        faces = np.asarray(permutation)[decoded.faces]
    else:
        vertices, faces = animation.vertices, decoded.faces
    assert metrics.max_error(vertices, decoded.vertices) <= 0.05
    assert _triangles(faces) == _triangles(animation.faces)
    if order == "input":
        np.testing.assert_array_equal(decoded.faces, animation.faces)
    else:
        assert not np.array_equal(decoded.faces, animation.faces)


def test_metadata_round_trips(animation):
    data = rtcodec.encode(animation, tol=0.05, metadata={"name": "bodies"}, mesh_codec="raw")
    assert rtcodec.decode(data).metadata["name"] == "bodies"


def _recommendation_checked(animation, data, tol, metric="max"):
    """HEAD's (sigma, tau), checked against every candidate decoded here: within tol (for
    ``metric``), and the least squared error of those within tol (no smoothing among them)."""
    from rtcodec.stream.smoothing_check import SMOOTHING_CANDIDATES

    error_of = metrics.max_error if metric == "max" else metrics.e2_error
    header = rtcodec.open(io.BytesIO(data)).info.header
    errors = {}
    for sigma, tau in ((0, 0),) + SMOOTHING_CANDIDATES:
        decoded = rtcodec.decode(data, sigma=sigma, tau=tau) if tau or sigma else rtcodec.decode(data, smooth=False)
        diff = decoded.vertices.astype(np.float64) - animation.vertices
        if error_of(animation.vertices, decoded.vertices) <= tol:
            errors[(sigma, tau)] = float(np.sum(diff * diff))
    chosen = (header.sigma, header.tau)
    assert chosen in errors  # within tol
    assert errors[chosen] <= min(errors.values()) * (1 + 1e-9)
    assert error_of(animation.vertices, rtcodec.decode(data).vertices) <= tol  # the default decode
    return chosen


def test_recommended_smoothing_keeps_tol_and_is_the_closest(animation):
    """HEAD's recommendation is measured over every frame: default decoding stays within tol, and
    no other candidate that keeps tol is nearer the input."""
    for tol in (0.05, 0.5):
        data = rtcodec.encode(animation, tol=tol, mesh_codec="raw", window=4)  # several windows
        _recommendation_checked(animation, data, tol)


@pytest.mark.slow
@pytest.mark.parametrize("metric", ["max", "l2"])
def test_recommended_smoothing_is_chosen_where_it_brings_frames_nearer(metric):
    from rtcodec.samples import sample_animation

    sample = sample_animation()
    tol = 0.1 * metrics.bbox_diagonal(sample.vertices[0])
    data = rtcodec.encode(sample, tol=tol, metric=metric, window=64)  # two windows: smoothed across their border
    assert _recommendation_checked(sample, data, tol, metric) != (0, 0)


def test_small_vertices_predicted_by_reference_pieces():
    """A hand-built basis: one piece moving far, its neighbours left small; they must follow it."""
    from synthetic import grid_mesh

    from rtcodec.rt.basis import RigidBasis
    from rtcodec.rt.quantize import quantise_basis, split_budget
    from rtcodec.stream.window_search import decode_window_chunks, window_chunks

    base, faces = grid_mesh(4, 6)
    frame_count = 8
    lift = np.linspace(0, 5, frame_count)[:, None, None] * np.array([0.0, 0.0, 1.0])
    wobble = 0.003 * np.sin(np.arange(frame_count))[:, None, None] * (base[None, :, :1] > 3)
    frames = base[None] + lift + wobble  # everything rises; the right columns wobble a little
    small = np.flatnonzero(base[:, 0] > 3).astype(np.int32)
    labels = np.zeros(len(base), dtype=np.int32)
    labels[small] = -1
    basis = RigidBasis(
        base=base,
        frame_count=frame_count,
        labels=labels,
        pivots=base[labels == 0].mean(axis=0, keepdims=True),
        key_offsets=np.array([0, frame_count]),
        key_frames=np.arange(frame_count, dtype=np.int32),
        rotvecs=np.zeros((frame_count, 3)),
        translations=lift[:, 0, :].copy(),
        small_vertices=small,
        small_displacements=frames[:, small] - base[small],
    )
    basis.check()
    budget = split_budget(0.01, "max", float(np.abs(frames).max()))
    q = quantise_basis(basis, frames, budget, faces)
    touching = np.ones(small.size, dtype=bool)  # every small vertex lies within 2 edges of the piece
    assert np.all(q.small_references == 0) and np.all(q.small_second_references == -1)
    chunks = window_chunks(q, 0, 19)
    decoded = decode_window_chunks(chunks, base, len(base))
    assert metrics.max_error(frames, decoded) <= 0.01
    q_plain = quantise_basis(basis, frames, budget, faces=None)
    assert np.all(q_plain.small_references == -1)
    # following the piece, the residuals hold still; plain displacements change every frame
    variation = lambda ints: np.abs(np.diff(ints[:, touching], axis=0)).sum()  # noqa: E731
    assert variation(q.small_ints) < variation(q_plain.small_ints) / 10


def test_automatic_windows_tile_the_frames_and_never_grow_the_file():
    from rtcodec.stream.window_search import MIN_AUTO_WINDOW

    animation = rigid_bodies(3, 48, noise=0.001, seed=3)
    fixed = rtcodec.encode(animation, tol=0.01, window=48, mesh_codec="raw")
    sink = io.BytesIO()
    encoder = rtcodec.encode_to(animation, sink, tol=0.01, window="auto", mesh_codec="raw")
    windows = encoder.stats.windows
    assert [w.first_frame for w in windows] == list(np.cumsum([0] + [w.frame_count for w in windows[:-1]]))
    assert sum(w.frame_count for w in windows) == 48 and min(w.frame_count for w in windows) >= MIN_AUTO_WINDOW
    assert len(sink.getvalue()) <= len(fixed)  # the split is taken only when smaller
    decoded = rtcodec.decode(sink.getvalue(), smooth=False).vertices
    assert metrics.max_error(animation.vertices, decoded) <= 0.01
    with pytest.raises(InvalidArgumentError, match="window"):
        Encoder(animation.faces, animation.vertex_count, tol=0.01, window="sometimes")


def test_automatic_split_recursion(monkeypatch):
    """encode_block halves a block only where the halves are smaller, and tiles the frames."""
    from dataclasses import replace

    import rtcodec.stream.window_search as window_search
    from rtcodec.stream.window_search import EncodedWindow, WindowSettings, encode_block

    def fake_encode_window(frames, settings, first_frame):
        # windows inside frames 0-63 are cheap when short; any window reaching past frame 64 is not
        count = len(frames)
        size = (
            count + (100 if first_frame < 64 else 0) if first_frame + count <= 64 or first_frame >= 64 else 10 * count
        )
        return EncodedWindow(b"x" * size, b"", b"", 1, 0, 1, 0.0, 0.0, first_frame, count)

    monkeypatch.setattr(window_search, "encode_window", fake_encode_window)
    adaptive = WindowSettings(base=None, faces=None, tol=0.1, adaptive=True)
    windows = encode_block(np.zeros((128, 1, 3)), adaptive)
    spans = [(w.first_frame, w.frame_count) for w in windows]
    # 0-127 costs 1280 > two halves (164 + 64): split; 0-63 costs 164 < its halves (132 + 132): kept;
    # 64-127 costs 64 < its halves (32 + 32 = 64, not smaller): kept
    assert spans == [(0, 64), (64, 64)]
    assert encode_block(np.zeros((128, 1, 3)), replace(adaptive, adaptive=False))[0].frame_count == 128


def test_windows_of_several_rttb_blocks_stream_as_random_access_does(monkeypatch):
    """40-frame windows in RTTB blocks of 16 frames (the shortest the encoder writes; it writes
    longer ones for few pieces, so the key budget is lowered here): streaming (one block of keys at
    a time), random access (the whole table) and the bound agree; noise makes keys change and some
    small vertices."""
    from rtcodec.stream import table_choice

    monkeypatch.setattr(table_choice, "BLOCK_KEY_BUDGET", 1)
    animation = rigid_bodies(3, 45, noise=0.01, seed=7)
    data = rtcodec.encode(animation, tol=0.03, window=40, mesh_codec="raw")
    block_frame_counts = [window["block_frames"] for window in rtcodec.inspect(data)["windows"]]
    assert block_frame_counts == [table_choice.MIN_BLOCK_FRAME_COUNT] * 2  # 40 frames: blocks of 16, 16, 8
    streamed = rtcodec.decode(data, smooth=False).vertices
    with rtcodec.open(io.BytesIO(data), smooth=False) as reader:
        random_order = np.random.default_rng(0).permutation(len(reader))
        picked = {int(i): reader.frame(int(i)) for i in random_order}
    np.testing.assert_array_equal(np.stack([picked[i] for i in range(len(streamed))]), streamed)
    assert metrics.max_error(animation.vertices, streamed) <= 0.03
    first = rtcodec.inspect(data)["windows"][0]
    assert first["keys"] > 3 * first["pieces"] and first["small_vertices"] > 0  # keys in every block, a SMAL too


def test_decoder_state_per_vertex_is_small(animation, encoded):
    """A window's per-frame product holds 4 float64 values and 4 int32 columns a moved vertex, and the
    smoother keeps its 2 tau + 1 frames in float32: what bounds the streaming decoder's memory."""
    from rtcodec.stream.decoder import Decoder

    decoder = Decoder(smooth=True, sigma=1, tau=2)
    decoder.feed(encoded)
    decoder._pump()  # up to the first complete window
    window = decoder._windows[0]
    moved = int(np.count_nonzero(np.diff(window._moves.indptr)))
    assert moved > 0
    assert window._moves.shape == (animation.vertex_count, 4 * window._piece_count)
    assert window._moves.nnz == 4 * moved and window._moves.data.dtype == np.float64
    assert window._moves.indices.dtype == np.int32
    frames = list(decoder)
    assert decoder._smoother._slots.dtype == np.float32 and decoder._smoother._slots.shape[0] == 5
    decoder.close()
    assert len(frames) == animation.frame_count


def test_frame_index_only_with_two_windows_or_more(animation):
    """One window needs no FIDX (48 bytes): END says none, and the reader still seeks; two windows get one."""
    single = rtcodec.encode(animation, tol=0.05, mesh_codec="raw")
    double = rtcodec.encode(animation, tol=0.05, window=7, mesh_codec="raw")
    single_info, double_info = rtcodec.inspect(single), rtcodec.inspect(double)
    assert single_info["windows"] and len(single_info["windows"]) == 1 and "FIDX" not in single_info["bytes_per_tag"]
    assert len(double_info["windows"]) == 2 and "FIDX" in double_info["bytes_per_tag"]
    expected = rtcodec.decode(single, smooth=False).vertices
    with rtcodec.open(io.BytesIO(single), smooth=False) as reader:
        for i in (5, 0, len(reader) - 1):
            np.testing.assert_array_equal(reader.frame(i), expected[i])


def test_a_short_last_window_joins_the_one_before(animation):
    """Default windows with a known frame count: fewer than a quarter window left after a full one
    join it; a quarter or more make their own window; an explicit window or an unknown count never
    merges. (The memory budget here makes the default window 8 frames.)"""
    budget = animation.vertex_count * 3 * 8 * 8 * 8

    def window_frames(count, **options):
        encoder = Encoder(
            animation.faces,
            animation.vertex_count,
            tol=0.05,
            options=EncoderOptions(mesh_codec="raw", memory_budget_size=budget),
            **options,
        )
        data = b"".join(encoder.push(frame) for frame in animation.vertices[:count]) + encoder.finish()
        decoded = rtcodec.decode(data, smooth=False).vertices
        assert metrics.max_error(animation.vertices[:count], decoded) <= 0.05
        return [w.frame_count for w in encoder.stats.windows]

    assert window_frames(9, frame_count=9) == [9]  # 1 frame left < 8 / 4
    assert window_frames(10, frame_count=10) == [8, 2]  # 2 frames left: a quarter window
    assert window_frames(9) == [8, 1]  # frame count unknown
    assert window_frames(9, frame_count=9, window=8) == [8, 1]  # the caller's window


@pytest.mark.parametrize("seed", [6, 9])
def test_a_small_base_mesh_keeps_whichever_mesh_chunk_is_smaller_with_or_without_nearest_jumps(seed):
    # a few bytes saved by nearest jumps can be lost again by the chunk's zstd frame: with seed 9 the
    # payload with them is 2 bytes shorter and its chunk 2 bytes longer; with seed 6 they win both
    from rtcodec.format.constants import TAG_MESH
    from rtcodec.format.framing import build_chunk
    from rtcodec.mesh import encode_base_mesh
    from rtcodec.rt.quantize import split_budget
    from rtcodec.stream.inspect import inspect

    corners = np.array([[0.0, 0, 0], [0.9, 0, 0], [0.9, 0.9, 0], [0, 0.9, 0]])
    base = (np.array([[x, y, 0.0] for y in range(3) for x in range(3)])[:, None] + corners).reshape(-1, 3)
    quads = np.arange(len(base)).reshape(-1, 4)
    pairs = np.stack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=1)
    faces = pairs[np.random.default_rng(seed).permutation(len(pairs))].reshape(-1, 3)
    frames = np.stack([base + [0.1 * f, 0, 0] for f in range(3)]).astype(np.float32)
    mesh_size = inspect(rtcodec.encode(rtcodec.Animation(frames, faces), tol=0.01, order="vertices"))["bytes_per_tag"][
        "MESH"
    ]
    step = split_budget(0.01, "max", float(np.abs(frames[0]).max())).base_step

    def chunk_size(nearest_jumps):
        payload = encode_base_mesh(frames[0], faces, step=step, order="vertices", nearest_jumps=nearest_jumps).payload
        return len(build_chunk(TAG_MESH, bytes((1,)) + payload, critical=True, zstd_level=19))

    assert mesh_size == min(chunk_size(True), chunk_size(False))


def _scattered_squares(side=10, frame_count=3):
    """Squares with vertices of their own, faces in a random order: nearest jumps pay (spec base-mesh 9.4)."""
    corners = np.array([[0.0, 0, 0], [0.9, 0, 0], [0.9, 0.9, 0], [0, 0.9, 0]])
    base = (np.array([[x, y, 0.0] for y in range(side) for x in range(side)])[:, None] + corners).reshape(-1, 3)
    quads = np.arange(len(base)).reshape(-1, 4)
    pairs = np.stack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=1)
    faces = pairs[np.random.default_rng(1).permutation(len(pairs))].reshape(-1, 3)
    frames = np.stack([base + [0.1 * f, 0, 0] for f in range(frame_count)]).astype(np.float32)
    return rtcodec.Animation(frames, faces)


def test_nearest_jumps_can_be_turned_off_for_a_faster_open():
    animation = _scattered_squares()
    default = rtcodec.encode(animation, tol=0.01, order="vertices")
    ranked = rtcodec.encode(animation, tol=0.01, order="vertices", nearest_jumps=False)
    assert rtcodec.inspect(default)["mesh_version"] == 4 and rtcodec.inspect(ranked)["mesh_version"] == 2
    assert len(default) < len(ranked)
    np.testing.assert_array_equal(rtcodec.decode(default).vertices, rtcodec.decode(ranked).vertices)
