"""eval/paired.py: the paired counts of two probers on the same episodes, and a run of the shipped ones."""

import json

import numpy as np
import pytest


def test_paired_counts(repo_script):
    paired = repo_script("eval/paired.py")
    a = np.array([1, 1, 1, 1, 1, 1, 0, 1], bool)
    b = np.array([1, 0, 0, 0, 0, 0, 0, 1], bool)
    c = paired.paired_counts(a, b)
    assert (c["both"], c["only_first"], c["only_second"], c["neither"]) == (2, 5, 0, 1)
    assert c["accuracy"] == [7 / 8, 2 / 8] and c["episodes"] == 8
    assert c["mcnemar_exact_p"] == pytest.approx(2 / 32)
    with pytest.raises(ValueError, match="equal 1-D"):
        paired.paired_counts(a, b[:4])


def test_shipped_probers_on_the_same_episodes(repo_script, tmp_path):
    paired = repo_script("eval/paired.py")
    out = tmp_path / "paired.json"
    result = paired.main("models/pointmass-n6", "models/pointmass-n6-ff", 4, [0], str(out))
    assert json.loads(out.read_text()) == result
    seed = result["seeds"]["0"]
    assert seed == result["pooled"]  # one seed: the pool is that seed
    assert seed["both"] + seed["only_first"] + seed["only_second"] + seed["neither"] == 4
    hits = (seed["both"] + seed["only_first"], seed["both"] + seed["only_second"])
    assert seed["accuracy"] == [hits[0] / 4, hits[1] / 4]
    assert (result["n_agents"], result["backend"], result["device"]["platform"]) == (6, "pointmass", "cpu")
    assert (result["greedy"], result["temperature"]) == (True, None)


def test_a_prober_of_another_swarm_size_is_refused(repo_script, tmp_path):
    paired = repo_script("eval/paired.py")
    with pytest.raises(ValueError, match="n_agents=10"):  # before any episode runs
        paired.main("models/pointmass-n6", "models/pointmass-n10", 4, [0], str(tmp_path / "x.json"))
    assert not (tmp_path / "x.json").exists()
