"""eval/results_table.py: pooling paired evaluations of the S5 and feed-forward probers."""

import pytest

from mjx_isli.stats import mcnemar_exact

CPU = {"platform": "cpu", "device_kind": "cpu"}


def _pairing(seeds, episodes, accuracy, only_first, only_second, device=CPU):
    return {"seeds": {s: {} for s in seeds}, "device": device,
            "pooled": {"episodes": episodes, "accuracy": accuracy, "only_first": only_first,
                       "only_second": only_second}}


def test_pairings_of_disjoint_seeds_pool_their_counts(repo_script):
    table = repo_script("eval/results_table.py")
    n, a, b, hits, p = table._pooled([_pairing("01", 200, [0.99, 0.98], 5, 3),
                                      _pairing("23", 100, [0.96, 0.99], 1, 4)])
    assert (n, a, b) == (300, 6, 7)
    assert hits == pytest.approx([(198 + 96) / 300, (196 + 99) / 300])
    assert p == mcnemar_exact(6, 7)


@pytest.mark.parametrize("second", [_pairing("12", 100, [1.0, 1.0], 0, 0),  # seed 1 counted twice
                                    _pairing("23", 100, [1.0, 1.0], 0, 0, {"device_kind": "NVIDIA H200"})])
def test_overlapping_seeds_or_two_devices_are_refused(repo_script, second):
    table = repo_script("eval/results_table.py")
    with pytest.raises(ValueError, match="disjoint seeds on one device"):
        table._pooled([_pairing("01", 100, [1.0, 1.0], 0, 0), second])
