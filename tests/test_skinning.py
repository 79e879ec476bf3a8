"""Bone bases (rtcodec.rt.skinning): the blend fit, its mapping to pieces and small vertices, and the
encoder keeping them where they are smaller."""

from __future__ import annotations

import io
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import rtcodec
from rtcodec import metrics
from rtcodec.format.constants import BLEND_STEPS
from rtcodec.rt.basis import rotation_matrices
from rtcodec.rt.quantize import quantise_basis, split_budget
from rtcodec.rt.skinning import BoneFit, _assign, _by_vertex, bone_basis, fit_bones
from rtcodec.samples import _tube
from rtcodec.stream.window_search import WindowSettings, decode_window_chunks, window_chunks


def _soft_tube(
    frame_count: int = 40, ring_count: int = 30, side_count: int = 12, amplitude: float = 1.0, falloff: float = 0.22
):
    """A tube along z skinned to three bones whose weights fade smoothly along it (no part rigid
    but the ends), the middle and top bones swinging about x and y: soft motion everywhere."""
    base, faces = _tube(ring_count=ring_count, side_count=side_count)
    length = base[:, 2].max()
    centres = np.array([0.0, 0.5, 1.0]) * length
    weights = np.exp(-(((base[:, 2, None] - centres[None]) / (falloff * length)) ** 2))
    weights /= weights.sum(axis=1, keepdims=True)
    phase = np.linspace(0.0, 2.0 * np.pi, frame_count)
    frames = []
    for t in phase:
        moved = []
        swings = amplitude * np.array(
            [(0.0, 0.0), (0.35 * np.sin(t), 0.2 * np.cos(t)), (0.7 * np.sin(t), -0.4 * np.sin(2 * t))]
        )
        for bone, (ax, ay) in enumerate(swings):
            rotation = rotation_matrices(np.array([ax, ay, 0.0]))
            pivot = np.array([0.0, 0.0, centres[bone] - 0.25 * length * (bone > 0)])
            moved.append((base - pivot) @ rotation.T + pivot + [0.0, 0.05 * np.sin(t) * bone, 0.0])
        frames.append(np.einsum("nb,bni->ni", weights, np.array(moved)))
    return base, faces, np.array(frames)


def _brute_force_assign(frames, base, fit_rotations, fit_translations):
    """Best (first, second, steps) per vertex by trying every bone and every pair at every step."""
    moved = np.einsum("fbij,nj->fnbi", fit_rotations, base) + fit_translations[:, None]
    f, n, b, _ = moved.shape
    best = []
    for j in range(n):
        options = []
        for a in range(b):
            options.append((np.sum((moved[:, j, a] - frames[:, j]) ** 2), a, -1, BLEND_STEPS))
            for c in range(b):
                if c != a:
                    for k in range(1, BLEND_STEPS):
                        x = k / BLEND_STEPS
                        options.append(
                            (np.sum((x * moved[:, j, a] + (1 - x) * moved[:, j, c] - frames[:, j]) ** 2), a, c, k)
                        )
        best.append(min(options, key=lambda o: o[0]))
    return best


def test_closed_form_weights_match_brute_force():
    """The closed-form sums pick the blend a search over every bone pair and step picks (the
    candidates are each vertex's four best bones, all of them with four bones), at the same error."""
    rng = np.random.default_rng(5)
    base = rng.normal(size=(12, 3))
    rotations = rotation_matrices(rng.normal(scale=0.3, size=(6, 4, 3)))
    translations = rng.normal(scale=0.2, size=(6, 4, 3))
    share = rng.uniform(size=12)
    moved = np.einsum("fbij,nj->fnbi", rotations, base) + translations[:, None]
    frames = (
        share[None, :, None] * moved[:, :, 0]
        + (1 - share[None, :, None]) * moved[:, :, 2]
        + rng.normal(scale=0.01, size=(6, 12, 3))
    )
    first, second, steps, single = _assign(_by_vertex(frames), base, rotations, translations)
    fit = BoneFit(rotations, translations, first, second, steps)
    errors = np.sum((fit.predict(base) - frames) ** 2, axis=(0, 2))
    expected = _brute_force_assign(frames, base, rotations, translations)
    np.testing.assert_allclose(errors, [e[0] for e in expected], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(single, np.sum((moved - frames[:, :, None]) ** 2, axis=(0, 3)), rtol=1e-9)


def test_fit_recovers_a_soft_skin():
    """Three bones of smooth weights: a three-bone fit explains the motion far better than one rigid
    transform, and a larger fit no worse."""
    base, _, frames = _soft_tube()
    one = fit_bones(frames, base, 1)
    three = fit_bones(frames, base, 3)
    six = fit_bones(frames, base, 6)

    def error(fit):
        return float(np.sqrt(np.mean(np.sum((fit.predict(base) - frames) ** 2, axis=2))))

    assert error(three) < 0.25 * error(one)
    assert error(six) <= error(three) * 1.01
    blended = six.second >= 0
    assert blended.any()
    assert np.all((six.steps[blended] >= 1) & (six.steps[blended] < BLEND_STEPS))
    assert np.all(six.second[blended] != six.first[blended])
    assert np.all(six.steps[~blended] == BLEND_STEPS)


def test_fit_is_deterministic():
    base, _, frames = _soft_tube(12)
    a, b = fit_bones(frames, base, 4), fit_bones(frames, base, 4)
    np.testing.assert_array_equal(a.rotations, b.rotations)
    np.testing.assert_array_equal(a.first, b.first)


def test_bone_basis_makes_valid_pieces_and_predictions():
    base, faces, frames = _soft_tube()
    tol = 0.01 * metrics.bbox_diagonal(base)
    budget = split_budget(tol, "max", float(np.abs(frames).max()))
    basis, (references, second, weights) = bone_basis(fit_bones(frames, base, 6), frames, base, budget.fit)
    basis.check()
    assert basis.piece_count == 6
    assert np.all(np.bincount(basis.labels[basis.labels >= 0], minlength=6) >= 1)  # every bone keeps a member
    members = np.flatnonzero(basis.labels >= 0)
    assert np.all(np.diff([members[basis.labels[members] == p][0] for p in range(6)]) > 0)  # pieces by first member
    # members follow their piece within the fit tolerance at every frame
    moved = basis.moved(members, basis.labels[members])
    assert np.sqrt(np.sum((moved - frames[:, members]) ** 2, axis=2)).max() <= budget.fit * (1 + 1e-9)
    assert references.shape == second.shape == weights.shape == (basis.small_vertex_count,)
    assert np.all(references >= 0)
    blended = second >= 0
    assert np.all(second[blended] != references[blended])
    assert np.all((weights[blended] >= 1) & (weights[blended] < BLEND_STEPS)) and np.all(weights[~blended] == 0)
    # the written window decodes within tol (small residuals make up the rest)
    q = quantise_basis(basis, frames, budget, faces, references=(references, second, weights))
    decoded = decode_window_chunks(window_chunks(q, 0, 19, faces), base, base.shape[0])
    assert metrics.max_error(frames, decoded) <= tol


def _encode(animation, tol, skinning):
    sink = io.BytesIO()
    encoder = rtcodec.encode_to(
        animation, sink, tol=tol, skinning=skinning, fit_search=False
    )  # bones against one segmentation
    return sink.getvalue(), encoder


@pytest.mark.slow
def test_encoder_keeps_bones_where_smaller_and_stays_within_tol():
    """120 frames of the soft tube at 0.3% of its diagonal: 38 pieces keyed at 72% of their frames,
    against 8 bones whose window is 44% smaller for an e2 28% higher (a smaller size x e2), and a
    better point than the pieces at twice the tol (larger and less accurate)."""
    base, faces, frames = _soft_tube(120)
    animation = rtcodec.Animation(frames.astype(np.float32), faces)
    tol = 0.003 * metrics.bbox_diagonal(base)
    with_bones, encoder = _encode(animation, tol, True)
    pieces_only, rigid_encoder = _encode(animation, tol, False)
    coarser, _ = _encode(animation, 2 * tol, False)
    assert len(with_bones) < 0.8 * len(pieces_only)
    bones, pieces = encoder.stats.windows[0], rigid_encoder.stats.windows[0]
    assert bones.piece_count < pieces.piece_count
    assert (bones.label_size + bones.table_size + bones.small_size) * bones.e2 < (
        pieces.label_size + pieces.table_size + pieces.small_size
    ) * pieces.e2
    decoded = rtcodec.decode(with_bones, smooth=False).vertices
    assert metrics.max_error(frames, decoded) <= tol
    assert len(with_bones) < len(coarser)
    assert metrics.kg_error(frames, decoded) < metrics.kg_error(frames, rtcodec.decode(coarser, smooth=False).vertices)


@pytest.mark.parametrize("tol", [0.05, 0.2])
def test_rigid_motion_keeps_its_pieces(tol):
    """The sample animation moves in rigid parts: few keys, so no bone basis is even tried and the
    bytes are those of the pieces alone."""
    animation = rtcodec.samples.sample_animation(72, ring_count=24, side_count=8)
    assert _encode(animation, tol, True)[0] == _encode(animation, tol, False)[0]


@pytest.mark.parametrize("thorough", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_bone_counts_descend_from_the_largest_while_each_wins(monkeypatch, thorough):
    """Against a window of 200 pieces (every frame keyed) the counts allowed are those of the search
    below its share of the pieces (8 to 32, or 8 to 64 in the thorough search): the largest is tried
    first, then smaller counts while each one's window beats the window kept so far by size x e2
    (the limits come from the pieces, not from the bone window that replaced them). A count's window
    is its fit quantised at the search's scales in turn while each improves on the one before; the
    window kept has the least product of those tried but the last."""
    import rtcodec.stream.window_search as window_search
    from rtcodec.rt.quantize import coarser_transforms
    from rtcodec.stream.window_search import (
        BONE_SEARCH,
        BONE_SEARCH_THOROUGH,
        EncodedWindow,
        bone_window,
        rate_distortion,
    )

    search = BONE_SEARCH_THOROUGH if thorough else BONE_SEARCH
    base, faces, frames = _soft_tube(64)
    tried = []
    real_fit = window_search.fit_bones
    monkeypatch.setattr(
        window_search, "fit_bones", lambda f, b, count, **kw: (tried.append(count), real_fit(f, b, count, **kw))[1]
    )
    tol = 0.002 * metrics.bbox_diagonal(base)
    budget = split_budget(tol, "max", float(np.abs(frames).max()))
    window_settings = WindowSettings(base=base, faces=faces, tol=tol)
    pieces = EncodedWindow(b"x" * 10**7, b"", b"", 200, 0, 200 * len(frames), 0.0, 1.0, 0, len(frames))
    cache = {}
    chosen = bone_window(frames, budget, window_settings, pieces, pieces.key_count, search=search, tried=cache)
    allowed = [b for b in search.counts if search.pieces_per_bone * b < 200]
    assert allowed[-1] == (64 if thorough else 32)
    assert tried == allowed[::-1][: len(tried)] and len(tried) >= 2  # the largest beat the (huge) pieces
    assert sorted(cache) == sorted(tried)
    merits, scales_kept = {}, {}
    for count in tried:
        products = []
        for scale in search.scales:
            scaled = coarser_transforms(budget, scale)
            basis, references = bone_basis(real_fit(frames, base, count), frames, base, scaled.fit)
            chunks = window_chunks(quantise_basis(basis, frames, scaled, faces, references=references), 0, 19, faces)
            errors = np.sqrt(np.sum((decode_window_chunks(chunks, base, base.shape[0]) - frames) ** 2, axis=2))
            product = sum(map(len, chunks)) * float(np.mean(np.sqrt(np.mean(errors**2, axis=1))))
            if errors.max() > budget.tol or (products and product >= products[-1]):
                break
            products.append(product)
        merits[count], scales_kept[count] = products[-1], len(products)
    kept = tried if len(tried) == len(allowed) and merits[tried[-1]] < merits[tried[-2]] else tried[:-1]
    assert all(
        merits[a] > merits[b] for a, b in zip(kept, kept[1:], strict=False)
    )  # each kept count improved on the one before
    assert rate_distortion(chosen) == pytest.approx(merits[kept[-1]], rel=1e-6)
    if kept != tried:
        assert merits[tried[-1]] >= merits[kept[-1]]  # the last tried did not
    if thorough:
        assert max(scales_kept.values()) > 1  # a coarser quantisation won somewhere
    tried.clear()
    assert (
        bone_window(frames, budget, window_settings, pieces, pieces.key_count, search=search, tried=cache) is chosen
        and tried == []
    )  # reused


def test_coarser_transforms_keep_the_sum():
    """The transform quantisation grows by the scale, the fit shrinks by as much; no fit left, or the
    l2 metric, is refused."""
    from rtcodec.errors import InvalidArgumentError
    from rtcodec.rt.quantize import coarser_transforms

    budget = split_budget(1.0, "max", 10.0)
    coarse = coarser_transforms(budget, 3.0)
    assert coarse.transform_quantisation == pytest.approx(3 * budget.transform_quantisation)
    assert coarse.fit + coarse.transform_quantisation + coarse.output_rounding == pytest.approx(budget.tol)
    assert (coarse.small_threshold, coarse.small_step, coarse.base_step) == (
        budget.small_threshold,
        budget.small_step,
        budget.base_step,
    )
    with pytest.raises(InvalidArgumentError, match="fit > 0"):
        coarser_transforms(budget, 1 + budget.fit / budget.transform_quantisation)
    with pytest.raises(InvalidArgumentError, match="metric"):
        coarser_transforms(split_budget(1.0, "l2", 10.0), 2.0)


def test_closed_form_refit_matches_weighted_kabsch_on_the_targets():
    """Each bone's new transform equals the weighted Kabsch fit (rtcodec.rt.kabsch.fit_rigid) of its
    vertices' base positions to the targets y = (v - (1 - w) P_other) / w with weights w^2."""
    from rtcodec.rt.kabsch import fit_rigid
    from rtcodec.rt.skinning import _moved, _refit

    rng = np.random.default_rng(7)
    base = rng.normal(size=(30, 3))
    rotations = rotation_matrices(rng.normal(scale=0.4, size=(5, 3, 3)))
    translations = rng.normal(scale=0.3, size=(5, 3, 3))
    frames = rng.normal(size=(5, 30, 3))
    first = rng.integers(0, 3, size=30)
    second = np.where(rng.uniform(size=30) < 0.6, (first + 1 + rng.integers(0, 2, size=30)) % 3, -1)
    steps = np.where(second >= 0, rng.integers(1, BLEND_STEPS, size=30), BLEND_STEPS)
    fit = BoneFit(rotations, translations, first, second, steps)
    new_rotations, new_translations = _refit(_by_vertex(frames), base, fit)
    w_first = steps / BLEND_STEPS
    for bone in range(3):
        a, b = np.flatnonzero(first == bone), np.flatnonzero(second == bone)
        vertices = np.concatenate([a, b])
        weight = np.concatenate([w_first[a], 1 - w_first[b]])
        other = np.concatenate([second[a], first[b]])
        target = frames[:, vertices].copy()
        blended = other >= 0
        target[:, blended] = (
            target[:, blended]
            - (1 - weight[blended])[None, :, None] * _moved(fit, base, vertices[blended], other[blended])
        ) / weight[blended][None, :, None]
        r, cs, ct = fit_rigid(base[vertices], target, weight**2)
        np.testing.assert_allclose(new_rotations[:, bone], r, atol=1e-9)
        np.testing.assert_allclose(new_translations[:, bone], ct - np.einsum("fij,fj->fi", r, cs), atol=1e-9)


@pytest.mark.slow
def test_short_windows_keep_their_pieces():
    """Fewer than BONE_MIN_FRAMES frames: no bone basis is tried, whatever the motion."""
    from rtcodec.stream.window_search import BONE_MIN_FRAMES

    base, faces, frames = _soft_tube(BONE_MIN_FRAMES - 1)
    animation = rtcodec.Animation(frames.astype(np.float32), faces)
    tol = 0.003 * metrics.bbox_diagonal(base)
    assert _encode(animation, tol, True)[0] == _encode(animation, tol, False)[0]
    longer = rtcodec.Animation(_soft_tube(120)[2].astype(np.float32), faces)
    assert len(_encode(longer, tol, True)[0]) < len(_encode(longer, tol, False)[0])


@pytest.mark.slow
def test_fit_search_keeps_the_window_with_the_smaller_file_rate_distortion():
    """encode_window with a fixed size per frame also segments within FINE_FIT_SCALE of the fit: it
    keeps the fine window only where ``(fixed + size) x sqrt(e2)`` is smaller (``fixed``: the
    window's share of the fixed size), so a huge fixed size buys the lower error."""
    from rtcodec.stream.window_search import encode_window

    base, faces, frames = _soft_tube(40)
    tol = 0.003 * metrics.bbox_diagonal(base)
    plain = encode_window(frames.astype(np.float64), WindowSettings(base=base, faces=faces, tol=tol))
    for fixed in (0.0, 1e3, 1e9):
        searched = encode_window(
            frames.astype(np.float64),
            WindowSettings(base=base, faces=faces, tol=tol, fixed_size_per_frame=fixed / len(frames)),
        )
        assert searched.max_error <= tol
        assert (fixed + searched.size) * np.sqrt(searched.e2) <= (fixed + plain.size) * np.sqrt(plain.e2)
        if fixed == 1e9:
            assert searched.e2 < plain.e2  # the finer fit's error is lower, and at this price it wins
        if searched.table_chunk == plain.table_chunk:
            assert searched.size == plain.size


@pytest.mark.slow
def test_a_searched_window_may_keep_coarser_bone_transforms():
    """With a fit search (``fixed_size_per_frame``), encode_window keeps a bone window whose transforms are
    quantised at a coarser scale of BONE_SEARCH_THOROUGH where that wins (the soft tube at 0.2% of its
    diagonal); its translation step is that scale times the budget's, its decode within tol. Without
    the search the step is the budget's."""
    from rtcodec.format.framing import parse_chunk
    from rtcodec.rt.quantize import SQRT3
    from rtcodec.stream.window_search import BONE_SEARCH_THOROUGH, encode_window

    base, faces, frames = _soft_tube(64)
    tol = 0.002 * metrics.bbox_diagonal(base)
    budget = split_budget(tol, "max", float(np.abs(frames).max()))
    steps = {}
    for fixed_size in (None, 0.0):
        window = encode_window(frames, WindowSettings(base=base, faces=faces, tol=tol, fixed_size_per_frame=fixed_size))
        assert window.max_error <= tol
        qt = struct.unpack_from("<d", parse_chunk(window.table_chunk).data(), 8)[0]
        steps[fixed_size] = qt / (budget.transform_quantisation / SQRT3)
    assert steps[None] == pytest.approx(1.0)
    assert any(steps[0.0] == pytest.approx(scale) for scale in BONE_SEARCH_THOROUGH.scales[1:])


@pytest.mark.slow
@settings(max_examples=max(5, settings().max_examples // 2))
@given(
    rings=st.integers(8, 20),
    sides=st.integers(5, 10),
    frame_count=st.integers(64, 70),
    amplitude=st.floats(0.1, 1.5),
    falloff=st.floats(0.1, 0.4),
    noise=st.sampled_from([0.0, 1e-4, 3e-3]),
    relative_tol=st.sampled_from([1e-3, 3e-3, 1e-2, 3e-2]),
    seed=st.integers(0, 2**16),
)
def test_thorough_bone_windows_keep_tol(rings, sides, frame_count, amplitude, falloff, noise, relative_tol, seed):
    """Random soft bending, the thorough bone search forced (against a huge window of 400 pieces,
    so every count up to a quarter of the vertices is tried, at every scale): whatever it keeps
    decodes within tol at every vertex of every frame (recomputed here from its chunks)."""
    from rtcodec.stream.window_search import BONE_SEARCH_THOROUGH, EncodedWindow, bone_window

    base, faces, frames = _soft_tube(frame_count, rings, sides, amplitude, falloff)
    frames = frames + np.random.default_rng(seed).normal(size=frames.shape) * noise * base[:, 2].max()
    tol = relative_tol * metrics.bbox_diagonal(base)
    budget = split_budget(tol, "max", float(np.abs(frames).max()))
    pieces = EncodedWindow(b"x" * 10**7, b"", b"", 400, 0, 400 * frame_count, 0.0, 1.0, 0, frame_count)
    chosen = bone_window(
        frames,
        budget,
        WindowSettings(base=base, faces=faces, tol=tol),
        pieces,
        pieces.key_count,
        search=BONE_SEARCH_THOROUGH,
    )
    assert chosen is not pieces  # a 10 MB window always loses
    decoded = decode_window_chunks((chosen.label_chunk, chosen.table_chunk, chosen.small_chunk), base, base.shape[0])
    errors = np.sqrt(np.sum((decoded.astype(np.float64) - frames) ** 2, axis=2))
    assert errors.max() <= tol
    assert chosen.max_error == pytest.approx(float(errors.max()), rel=1e-6, abs=1e-12)
