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
    return rd_eval.Measured(codec=codec, parameter="p", size_bytes=size, bpvf=8.0 * size, kg=kg, snr_db=40.0,
                            max_error=0.1, rmse=0.01, e2=0.01, encode_s=1.0, decode_fps=100.0, stats={},
                            faces_size=faces_size)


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
    points = [_point("pca", 1000 + charge, faces_size=charge, kg=2.0), _point("pca", 2000 + charge, faces_size=charge, kg=0.5),
              _point(rd_eval.STRICT_LABEL, 300, kg=2.0), _point(rd_eval.STRICT_LABEL, 600, kg=0.5)]
    for p in points:  # bpvf as measure() computes it
        p.bpvf = 8.0 * p.size_bytes / (animation.vertex_count * animation.frame_count)
    rows = {row[1]: row for row in rd_eval.strict_ratio_table("bodies", animation, points)}
    assert rows[2][5] == pytest.approx(300 / (1000 + charge))
    assert rows[2][6] == "yes"
