"""Small statistics shared by every layer: intervals for success rates."""

from __future__ import annotations

import math

import numpy as np

Z95 = 1.959963984540054


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """95 % Wilson score interval for a binomial rate (sane at 0 % and 100 %)."""
    if trials == 0:
        return (0.0, 1.0)
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    # exact ends at 0 % and 100 %: round-off would otherwise exclude the observed rate
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return (low, high)


def rate_with_interval(outcomes) -> dict:
    outcomes = np.asarray(outcomes, dtype=bool)
    low, high = wilson_interval(int(outcomes.sum()), len(outcomes))
    return {"rate": float(outcomes.mean()) if len(outcomes) else 0.0, "low": low, "high": high, "n": int(len(outcomes))}
