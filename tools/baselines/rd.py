"""Rate-distortion curves: Pareto fronts and rate ratios at equal distortion.

A *curve* is a sequence of ``(rate, distortion)`` points (here bpvf and KG
error), both positive. :func:`pareto_front` keeps the points no other point
beats on both. :func:`rate_at` reads the rate a codec needs for a distortion
``d`` off its front by linear interpolation in ``(log d, log rate)`` between
the two front points that bracket ``d`` (no convex hull: rate-distortion
curves bend the wrong way in log-log, and a hull would join far points):

- ``d`` between two front points: interpolated;
- ``d`` at or above the coarsest point's distortion: that point's rate (the
  codec reaches ``d`` at least that cheaply; flagged ``"bound"``);
- ``d`` below the finest point's distortion: ``nan`` (not reached).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

__all__ = [
    "DEFAULT_KG_TARGETS",
    "RateRatio",
    "pareto_front",
    "rate_at",
    "rate_ratios",
]

DEFAULT_KG_TARGETS = (1.0, 2.0, 5.0, 10.0)


def pareto_front(points: Iterable[tuple[float, float]]) -> list[tuple[float, float]]:
    """Points ``(rate, distortion)`` not dominated by another, by rising rate (falling distortion).

    Points with a non-finite or non-positive coordinate are dropped (lossless
    points have distortion 0 and no place on a log axis).
    """
    usable = sorted(
        (float(r), float(d)) for r, d in points if math.isfinite(r) and math.isfinite(d) and r > 0 and d > 0
    )
    front: list[tuple[float, float]] = []
    for rate, distortion in usable:
        if not front or distortion < front[-1][1]:
            front.append((rate, distortion))
    return front


def rate_at(points: Iterable[tuple[float, float]], distortion: float) -> tuple[float, str]:
    """Rate needed for ``distortion`` and how it was found: ``"interpolated"``, ``"bound"`` or ``"unreached"``."""
    front = pareto_front(points)
    if not front or not distortion > 0:
        return math.nan, "unreached"
    coarsest_rate, coarsest = front[0]
    if distortion >= coarsest:
        return coarsest_rate, ("interpolated" if distortion == coarsest else "bound")
    for (rate_low, d_high), (rate_high, d_low) in itertools.pairwise(front):
        if d_low <= distortion <= d_high:
            t = (math.log(distortion) - math.log(d_high)) / (math.log(d_low) - math.log(d_high))
            return math.exp(math.log(rate_low) + t * (math.log(rate_high) - math.log(rate_low))), "interpolated"
    return math.nan, "unreached"


@dataclass(frozen=True)
class RateRatio:
    """``ratio = rate / best_peer_rate`` at one distortion (``nan`` when either is unreached)."""

    distortion: float
    rate: float
    rate_how: str
    best_peer: str | None
    best_peer_rate: float
    best_peer_how: str
    ratio: float


def rate_ratios(
    codec_points: Iterable[tuple[float, float]],
    peer_points: Mapping[str, Iterable[tuple[float, float]]],
    targets: Iterable[float] = DEFAULT_KG_TARGETS,
) -> list[RateRatio]:
    """For each target distortion: the codec's rate over the cheapest peer's rate there."""
    codec_points = list(codec_points)
    peers = {name: list(points) for name, points in peer_points.items()}
    rows = []
    for target in targets:
        rate, how = rate_at(codec_points, target)
        best_name, best_rate, best_how = None, math.nan, "unreached"
        for name, points in peers.items():
            peer_rate, peer_how = rate_at(points, target)
            if math.isfinite(peer_rate) and not (math.isfinite(best_rate) and best_rate <= peer_rate):
                best_name, best_rate, best_how = name, peer_rate, peer_how
        ratio = rate / best_rate if math.isfinite(rate) and math.isfinite(best_rate) else math.nan
        rows.append(RateRatio(float(target), rate, how, best_name, best_rate, best_how, ratio))
    return rows
