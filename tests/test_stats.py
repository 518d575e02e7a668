"""mjx_isli/stats.py: the Wilson interval, the exact McNemar test and its discordant counts."""

import math

import pytest

from mjx_isli.stats import discordant, mcnemar_exact, wilson_interval


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(0.23659, abs=1e-5) and hi == pytest.approx(0.76341, abs=1e-5)
    lo, hi = wilson_interval(0, 10)  # no success: the lower bound is 0, the upper z^2 / (n + z^2)
    assert lo == 0.0 and hi == pytest.approx(1.959964 ** 2 / (10 + 1.959964 ** 2))
    with pytest.raises(ValueError, match="trials=0"):
        wilson_interval(0, 0)


def test_mcnemar_exact_known_values():
    assert mcnemar_exact(0, 0) == 1.0  # no discordant trial: no evidence either way
    assert mcnemar_exact(5, 0) == pytest.approx(2 / 32)  # 5 of 5 discordant trials one way
    assert mcnemar_exact(1, 9) == pytest.approx(2 * (1 + 10) / 1024)
    assert mcnemar_exact(9, 1) == mcnemar_exact(1, 9)  # two-sided: symmetric
    assert mcnemar_exact(4, 4) == 1.0  # the two-sided tail at the centre passes 1 and is capped
    # a large count: the normal approximation with continuity correction is close to the exact value
    b, c = 60, 90
    approx = math.erfc(((abs(b - c) - 1) / math.sqrt(b + c)) / math.sqrt(2))
    assert mcnemar_exact(b, c) == pytest.approx(approx, rel=0.05)
    assert mcnemar_exact(1500, 1500) == 1.0 and mcnemar_exact(0, 3000) == 0.0  # 2^3000 overflows a float
    with pytest.raises(ValueError, match="only_a=-1"):
        mcnemar_exact(-1, 3)


def test_discordant_counts_the_trials_only_one_gets_right():
    assert discordant([True, True, False, False, True], [True, False, True, False, False]) == (2, 1)
