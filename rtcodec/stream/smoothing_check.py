"""Which smoothing to recommend: checked on the decoded stream as it is written.

The encoder pushes every decoded frame (exactly what a decoder outputs, unsmoothed)
and the matching original frame. One :class:`~rtcodec.rt.smooth.StreamingSmoother`
per candidate (sigma, tau) smooths the decoded stream as a decoder would, across
window borders, and each smoothed frame is compared with its original. A
candidate fails at the first frame beyond ``tol`` (metric max) or, for l2, at the
first encoder window (:meth:`SmoothingCheck.push`'s ``window_index``) whose mean over
its frames of the per-frame RMSE exceeds ``tol``, the promise l2 makes unsmoothed. Of the candidates
that keep ``tol``, and no smoothing (0, 0), which the encoder's bound already
keeps, the recommendation is the one whose output is closest to the original: the
least sum over frames and vertices of the squared error (the quantity behind the
KG error and the SNR). Stronger smoothing hides piece seams but shrinks the mesh
and lags its motion; it is chosen only where it also brings the frames nearer the
input. Memory: each candidate keeps ``2 tau + 1`` frames; originals are kept for
the largest tau.
"""

from __future__ import annotations

import numpy as np

from ..rt.smooth import StreamingSmoother

__all__ = ["SMOOTHING_CANDIDATES", "SmoothingCheck"]

SMOOTHING_CANDIDATES = ((1, 7), (1, 5), (1, 3), (1, 2), (1, 1), (0, 3), (0, 1))
"""(sigma, tau) pairs tried for HEAD's recommendation besides none, strongest first."""

NO_SMOOTHING = (0, 0)


class SmoothingCheck:
    def __init__(self, base: np.ndarray, faces: np.ndarray, tol: float, metric: str):
        self.tol = tol
        self.metric = metric
        enabled = tol > 0
        self._candidates = (
            [
                dict(
                    smoothing=pair,
                    smoother=StreamingSmoother(base, faces, sigma=pair[0], tau=pair[1], frame_count=None),
                    ok=enabled,
                    emitted=0,
                    window=0,
                    window_rmse_sum=0.0,
                    window_frames=0,
                    squared_sum=0.0,
                )
                for pair in SMOOTHING_CANDIDATES
            ]
            if enabled
            else []
        )
        self._unsmoothed_squared_sum = 0.0
        self._originals: dict[int, np.ndarray] = {}
        self._windows: dict[int, int] = {}  # frame index -> its encoder window, while its original is kept
        self._pushed = 0

    def _compare(self, candidate: dict, smoothed: list[np.ndarray]) -> None:
        for frame in smoothed:
            original = self._originals[candidate["emitted"]]
            squared = np.sum((frame.astype(np.float64) - original) ** 2, axis=1)
            candidate["emitted"] += 1
            candidate["squared_sum"] += float(squared.sum())
            if self.metric == "max":
                if np.sqrt(squared.max()) > self.tol:
                    candidate["ok"] = False
                    return
            else:
                window = self._windows[candidate["emitted"] - 1]
                if window != candidate["window"]:
                    if not self._window_kept(candidate):
                        return
                    candidate.update(window=window, window_rmse_sum=0.0, window_frames=0)
                candidate["window_rmse_sum"] += float(np.sqrt(np.mean(squared)))
                candidate["window_frames"] += 1

    def _window_kept(self, candidate: dict) -> bool:
        """l2: does the candidate's current window keep e2 within tol? Fails the candidate if not."""
        if candidate["window_rmse_sum"] > self.tol * candidate["window_frames"]:
            candidate["ok"] = False
        return candidate["ok"]

    def _forget_old_originals(self) -> None:
        live = [c["emitted"] for c in self._candidates if c["ok"]]
        oldest = min(live, default=self._pushed)
        for index in [i for i in self._originals if i < oldest]:
            del self._originals[index]
            del self._windows[index]

    def push(self, decoded: np.ndarray, original: np.ndarray, window_index: int = 0) -> None:
        """The next decoded frame (float32, unsmoothed), its original, and the encoder window it
        belongs to (non-decreasing; l2 checks each window's e2)."""
        original = np.asarray(original, dtype=np.float64)
        self._originals[self._pushed] = original
        self._windows[self._pushed] = window_index
        self._pushed += 1
        if self._candidates:
            self._unsmoothed_squared_sum += float(np.sum((decoded.astype(np.float64) - original) ** 2))
        for candidate in self._candidates:
            if candidate["ok"]:
                self._compare(candidate, candidate["smoother"].push(decoded))
        self._forget_old_originals()

    def _closest(self, candidates: list[dict]) -> tuple[int, int]:
        """The smoothing with the least squared error per frame checked, no smoothing on ties."""
        best, best_error = NO_SMOOTHING, self._unsmoothed_squared_sum / max(self._pushed, 1)
        for candidate in candidates:
            error = candidate["squared_sum"] / max(candidate["emitted"], 1)
            if error < best_error:
                best, best_error = candidate["smoothing"], error
        return best

    def provisional(self) -> tuple[int, int]:
        """The closest candidate not failed by the frames pushed so far (its last tau frames unchecked)."""
        return self._closest(
            [
                c
                for c in self._candidates
                if c["ok"]
                and c["emitted"] > 0
                and (self.metric == "max" or c["window_rmse_sum"] <= self.tol * c["window_frames"])
            ]
        )

    def finish(self) -> tuple[int, int]:
        """Flush every candidate; return the closest of those that kept ``tol`` over the whole stream."""
        for candidate in self._candidates:
            if candidate["ok"]:
                self._compare(candidate, candidate["smoother"].finish())
                if self.metric == "l2" and candidate["ok"]:
                    self._window_kept(candidate)
        self._originals.clear()
        self._windows.clear()
        return self._closest([c for c in self._candidates if c["ok"]])
