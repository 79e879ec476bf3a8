"""Pareto fronts and the rate ratio at equal KG error, on hand-made curves."""

from __future__ import annotations

import math

import pytest
from baselines.rd import pareto_front, rate_at, rate_ratios


def test_pareto_front_drops_dominated_and_unusable_points():
    points = [(1.0, 10.0), (2.0, 12.0), (2.0, 5.0), (4.0, 1.0), (3.0, 0.0), (math.inf, 0.5)]
    assert pareto_front(points) == [(1.0, 10.0), (2.0, 5.0), (4.0, 1.0)]


def test_rate_at_interpolates_in_log_log():
    curve = [(1.0, 10.0), (4.0, 1.0)]
    rate, how = rate_at(curve, math.sqrt(10.0))  # halfway in log distortion
    assert how == "interpolated"
    assert rate == pytest.approx(2.0)


def test_rate_at_bound_and_unreached():
    curve = [(1.0, 10.0), (4.0, 1.0)]
    assert rate_at(curve, 20.0) == (1.0, "bound")
    rate, how = rate_at(curve, 0.5)
    assert math.isnan(rate) and how == "unreached"


def test_rate_ratios_pick_cheapest_peer_per_target():
    codec = [(0.5, 10.0), (2.0, 1.0)]
    peers = {"a": [(1.0, 10.0), (4.0, 1.0)], "b": [(3.0, 10.0), (3.0, 1.0)]}
    rows = {row.distortion: row for row in rate_ratios(codec, peers, targets=(1.0, 10.0, 0.1))}
    assert rows[10.0].best_peer == "a" and rows[10.0].ratio == pytest.approx(0.5)
    assert rows[1.0].best_peer == "b" and rows[1.0].ratio == pytest.approx(2.0 / 3.0)
    assert math.isnan(rows[0.1].ratio)
