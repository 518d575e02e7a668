"""Small statistics helpers for reporting."""

from __future__ import annotations

import math

import numpy as np


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95% for the default z)."""
    if trials <= 0:
        raise ValueError(f"trials={trials} is invalid: must be > 0")
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar test for two classifiers scored on the same trials: ``only_a`` trials that
    only A gets right, ``only_b`` that only B does. Under "A and B are equally accurate" each discordant
    trial is a fair coin, so the p-value is twice the binomial(only_a + only_b, 1/2) tail at the smaller
    count, at most 1 (McNemar 1947; the exact form of e.g. Fagerland, Lydersen and Laake 2013)."""
    if only_a < 0 or only_b < 0:
        raise ValueError(f"only_a={only_a}, only_b={only_b} are invalid: counts must be >= 0")
    n, k = only_a + only_b, min(only_a, only_b)
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n  # integers: exact, no overflow at large n
    return min(1.0, 2.0 * tail)


def discordant(hit_a, hit_b) -> tuple[int, int]:
    """(trials only A gets right, trials only B does) of two boolean arrays over the same trials: the
    counts ``mcnemar_exact`` takes."""
    hit_a, hit_b = np.asarray(hit_a, bool), np.asarray(hit_b, bool)
    return int((hit_a & ~hit_b).sum()), int((~hit_a & hit_b).sum())
