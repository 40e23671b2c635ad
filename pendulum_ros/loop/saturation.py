"""The one saturation of the loop: u clipped to the input limit (NaN stays NaN for the caller to judge)."""

from __future__ import annotations


def saturate(u: float, limit: float) -> float:
    """``u`` clipped to ``[-limit, limit]`` (a float compare, no allocation: called per sample)."""
    return limit if u > limit else -limit if u < -limit else u
