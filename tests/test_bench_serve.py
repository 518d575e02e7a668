"""scripts/experiments/bench_serve.py: the policy's work per step counted from the file layout, and short
measurements' fields: the node's, and the served latency over loopback DDS (domain 88). No timing is
asserted."""

import numpy as np


def test_work_per_step_counts_each_matrix_once(repo_script):
    bench = repo_script("scripts/experiments/bench_serve.py")
    meta = {"n_agents": 2, "action_mode": "discrete", "action_bins": 3,
            "network": {"memory": False, "embedding": "grid", "n_buckets": 16, "embed_dim": 2, "d_model": 4,
                        "ssm_size": 4, "n_layers": 1, "actor_hidden": [3]}}
    # embed (16, 2): 3 rows read; proj (3 x 2 = 6, 4); one block: dense (4, 4), gate (4, 4); actor (4, 3),
    # (3, 6); biases and the LayerNorm read, not multiplied
    macs = 6 * 4 + 16 + 16 + 12 + 18
    weights = 3 * 2 + (24 + 4) + (4 + 4) + (16 + 4) + (16 + 4) + (12 + 3) + (18 + 6)
    assert bench.work_per_step(meta) == {"macs": macs, "weight_bytes": 4 * weights}


def test_a_short_measurement_reports_percentiles(repo_script):
    from test_serve import FakePolicy

    bench = repo_script("scripts/experiments/bench_serve.py")
    ticks = bench.node_ticks(FakePolicy(2), 2, 5)
    assert ticks.shape == (5,) and np.all(ticks > 0)
    ms = bench.ms(np.array([0.001, 0.002, 0.003]))
    assert ms["p50"] == 2.0 and ms["max"] == 3.0


def test_a_short_served_measurement_answers_every_stamp_once(repo_script, tmp_path):
    """A tiny export served by ``isli serve --tick pose`` at 20 Hz from a stream three times as fast: ten
    commands timed after the warm-up, each answering its own poses; bounded by the script's own limits
    (60 s to start, 10 stream periods a command)."""
    from test_serve import TINY_NETWORK, _tiny_export

    bench = repo_script("scripts/experiments/bench_serve.py")
    export = _tiny_export(tmp_path, TINY_NETWORK)
    row = bench.served_latency(export, 2, "pose", 20.0, 3, 10, domain=88)
    assert (row["tick"], row["pose_rate_hz"], row["commands"]) == ("pose", 60.0, 10)
    assert set(row["latency_ms"]) == {"p50", "p90", "p99", "max"}
    assert row["node"]["policy_steps"] >= bench.SERVED_WARMUP + 10  # one step a command at least
    assert set(row["node"]["pose_age_ms"]) == {"p50", "p90", "p99", "max"}
