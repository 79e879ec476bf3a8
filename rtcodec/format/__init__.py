"""Bytes: the .rtb container's framing, limits and chunk records (see spec/rtb-v1.md)."""
