"""tools/rd_eval.py's face charges: what the published ratio tables rest on."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tools"))

import rd_eval  # noqa: E402  (a tool, not a package module)
from synthetic import rigid_bodies  # noqa: E402


@pytest.fixture(scope="module")
def animation():
    return rigid_bodies(3, 8, noise=0.0, seed=2)


def _point(codec, size, faces_size=0, kg=1.0):
    return rd_eval.Measured(
        codec=codec,
        parameter="p",
        size_bytes=size,
        bpvf=8.0 * size,
        kg=kg,
        snr_db=40.0,
        max_error=0.1,
        rmse=0.01,
        e2=0.01,
        encode_s=1.0,
        decode_fps=100.0,
        stats={},
        faces_size=faces_size,
    )


def test_the_face_charge_follows_the_order_mode(animation):
    shuffled = animation.faces[np.random.default_rng(0).permutation(len(animation.faces))]
    animation = rd_eval.Animation(animation.vertices, shuffled, animation.fps)
    kept = rd_eval.connectivity_size(animation, "input")
    free = rd_eval.connectivity_size(animation, "vertices")
    assert 0 < free < kept


def test_recharged_swaps_only_the_charge_of_peers_without_connectivity(animation):
    points = [_point("pca", 1000, faces_size=300), _point("draco", 900), _point("rtcodec", 800)]
    pca, draco, ours = rd_eval.recharged(points, animation, 100)
    assert (pca.size_bytes, pca.faces_size) == (800, 100)
    assert pca.bpvf == pytest.approx(8 * 800 / (animation.vertex_count * animation.frame_count))
    assert draco is points[1] and ours is points[2]


def test_the_strict_table_compares_input_order_files_with_input_order_charges(animation):
    charge = rd_eval.connectivity_size(animation, "input")
    points = [
        _point("pca", 1000 + charge, faces_size=charge, kg=2.0),
        _point("pca", 2000 + charge, faces_size=charge, kg=0.5),
        _point(rd_eval.STRICT_LABEL, 300, kg=2.0),
        _point(rd_eval.STRICT_LABEL, 600, kg=0.5),
    ]
    for p in points:  # bpvf as measure() computes it
        p.bpvf = 8.0 * p.size_bytes / (animation.vertex_count * animation.frame_count)
    rows = {row[1]: row for row in rd_eval.strict_ratio_table("bodies", animation, points)}
    assert rows[2][5] == pytest.approx(300 / (1000 + charge))
    assert rows[2][6] == "yes"


def test_floor_and_window_room_come_from_the_point_nearest_the_kg():
    near, far = _point("rtcodec", 1000, kg=2.2), _point("rtcodec", 5000, kg=0.5)
    near.stats = dict(label_size=100, table_size=250, small_size=50)  # windows 400 bytes, 600 outside
    far.stats = dict(label_size=0, table_size=4000, small_size=0)
    peer_rate = 8.0 * 1600  # the best peer's bpvf at KG 2 in _point's units: 1,600 bytes
    assert rd_eval.fixed_rate([far, near], "rtcodec", 2.0) / peer_rate == pytest.approx(600 / 1600)
    room, now = rd_eval.window_room([far, near], "rtcodec", 2.0, peer_rate)
    assert (room, now) == (pytest.approx(800 - 600), 400)  # half the peer's 1,600 minus the 600 outside
    room, _ = rd_eval.window_room([far, near], "rtcodec", 2.0, 8.0 * 1000)
    assert room == pytest.approx(-100)  # the base mesh alone is over half the peer's bytes
    assert np.isnan(rd_eval.window_room([_point("rtcodec", 1000)], "rtcodec", 2.0, peer_rate)[0])  # no chunk sizes
