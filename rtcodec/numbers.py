"""Number formats that the codec maths and the byte layer share (this module imports nothing of
rtcodec): blend weights in steps of ``1 / BLEND_STEPS``, and RTTC's 2-byte rotation step codes
(spec/rtb-v1.md 4.5.1), which the quantiser must use so that what it measures is what is stored."""

from __future__ import annotations

import math

import numpy as np

BLEND_STEPS = 16
"""SMAL: a small vertex blended between two pieces' motions weighs the first ``k / BLEND_STEPS``
(spec 4.6)."""

STEP_CODE_EXPONENT_BIAS = 136
"""RTTC rotation step codes (spec 4.5.1): code ``c`` (u16) gives ``qr = qt * ldexp(256 + (c & 255), (c >> 8) - 136)``,
a factor ``(1 + m / 256) * 2**(e - 128)`` that float64 holds exactly, so one rounding (the product)."""


def decode_rotation_step_codes(codes: np.ndarray, translation_step: float) -> np.ndarray:
    """float64 rotation steps of RTTC step ``codes`` (spec 4.5.1)."""
    codes = np.asarray(codes, dtype=np.int64)
    factors = np.ldexp(
        (256 + (codes & 255)).astype(np.float64), ((codes >> 8) - STEP_CODE_EXPONENT_BIAS).astype(np.int32)
    )
    return np.float64(translation_step) * factors


def rotation_step_codes(steps: np.ndarray, translation_step: float) -> np.ndarray | None:
    """uint16 codes of the largest RTTC steps ``<= steps`` (each within 1/256 of its step), or None
    when a step is out of the codes' range (factor ``steps / translation_step`` outside about
    ``[2**-128, 2**128]``) or not finite and positive."""
    steps = np.asarray(steps, dtype=np.float64)
    if not (math.isfinite(translation_step) and translation_step > 0) or not np.all(np.isfinite(steps) & (steps > 0)):
        return None
    if not steps.size:
        return np.zeros(0, dtype=np.uint16)
    with np.errstate(over="ignore", under="ignore"):
        factors = steps / translation_step
    if not np.all(np.isfinite(factors)):
        return None
    # factor = mantissa * 2**exponent, mantissa in [0.5, 1), is (512 mantissa) * 2**(exponent - 9):
    # 256 + m = 512 mantissa (rounded down) and e - bias = exponent - 9
    mantissa, exponent = np.frexp(factors)
    codes = (exponent.astype(np.int64) - 9 + STEP_CODE_EXPONENT_BIAS) * 256 + np.floor(512 * mantissa - 256).astype(
        np.int64
    )
    with np.errstate(over="ignore"):  # the quotient's rounding can put the estimate one code off either way
        codes += decode_rotation_step_codes(np.clip(codes + 1, 0, 65535), translation_step) <= steps
        codes -= decode_rotation_step_codes(np.clip(codes, 0, 65535), translation_step) > steps
    if codes.min() < 0 or codes.max() > 65535:
        return None
    return codes.astype(np.uint16)


def exact_step_codes(steps: np.ndarray, translation_step: float) -> np.ndarray | None:
    """The codes of ``steps`` if they give exactly ``steps``, else None."""
    codes = rotation_step_codes(steps, translation_step)
    return (
        codes
        if codes is not None and np.array_equal(decode_rotation_step_codes(codes, translation_step), steps)
        else None
    )


def steps_have_codes(steps: np.ndarray, translation_step: float) -> bool:
    """Whether RTTC can store ``steps`` exactly (as :func:`representable_rotation_steps` makes them)."""
    return exact_step_codes(steps, translation_step) is not None


def representable_rotation_steps(steps: np.ndarray, translation_step: float) -> np.ndarray:
    """``steps`` rounded down to RTTC's codes, or unchanged where they have none (then RTTB stores them)."""
    codes = rotation_step_codes(steps, translation_step)
    return np.asarray(steps, dtype=np.float64) if codes is None else decode_rotation_step_codes(codes, translation_step)
