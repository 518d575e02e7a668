"""``isli bench``: the JSON's structure, the deadline, error capture. No timing is asserted."""

import json
import math

import pytest

from mjx_isli.benchmarks import profiles, suite, summary
from mjx_isli.cli import main


def _finite_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """One quick run (point-mass env only: the MJX compile alone would take half a minute here)."""
    path = tmp_path_factory.mktemp("bench") / "bench.json"
    argv = ["bench", "--quick", "--out", str(path), "--set", 'env_backends=["pointmass"]',
            "--set", "latency_calls=50"]
    assert main(argv) == 0
    with open(path) as f:
        return json.load(f)


@pytest.mark.slow
def test_header_names_the_device_versions_commit_and_arguments(quick):
    assert quick["schema"] == "isli-bench/1" and quick["complete"] is True
    assert quick["device"]["platform"] == "cpu" and quick["device"]["device_count"] >= 1
    assert quick["versions"]["jax"] and "commit" in quick["code"]
    assert quick["profile_name"] == "quick" and quick["profile"]["env_backends"] == ["pointmass"]
    args = quick["arguments"]
    assert args["quick"] is True and args["out"].endswith("bench.json") and args["max_seconds"] is None
    assert args["set"] == ['env_backends=["pointmass"]', "latency_calls=50"]
    assert quick["profile"]["latency_calls"] == 50


@pytest.mark.slow
def test_every_section_ran_without_errors(quick):
    assert list(quick["sections"]) == list(suite.DEFAULT_SECTIONS)
    for name, sec in quick["sections"].items():
        assert sec["status"] == "ok", (name, sec)
        assert sec["results"] and not any("error" in r or "skipped" in r for r in sec["results"]), name


@pytest.mark.slow
def test_section_contents(quick):
    s = quick["sections"]
    env = s["env"]["results"]
    assert {(r["backend"], r["n_agents"], r["batch"]) for r in env} == {("pointmass", 6, 16),
                                                                         ("pointmass", 6, 64)}
    assert all(_finite_number(r["env_steps_per_s"]) and len(r["times_s"]) == 3 for r in env)
    assert _finite_number(s["mjc"]["results"][0]["env_steps_per_s"])
    (train,) = s["train"]["results"]
    assert train["preset"] == "smoke" and train["metrics_finite"] is True
    assert _finite_number(train["env_steps_per_s"]) and _finite_number(train["rollout"]["median_s"])
    assert {r["prober_kind"] for r in s["eval"]["results"]} == {"baseline", "s5"}
    assert all(r["extrapolated"] and r["episodes"] == 16 for r in s["eval"]["results"])
    (lat,) = s["latency"]["results"]
    assert lat["params"] > 1_000_000 and _finite_number(lat["device_resident"]["median_ms"])  # paper-sized
    flops = {r["what"]: r for r in s["flops"]["results"]}
    assert set(flops) == {"matmul", "copy", "policy", "env_step"}
    policy = flops["policy"]
    assert policy["preset"] == "smoke"
    # the update re-runs the network forward and backward for every epoch: several times the act step
    assert policy["update"]["flops_per_env_step"] > 2 * policy["act"]["flops_per_env_step"] > 0


@pytest.mark.slow
def test_summary_lists_the_performance_targets(quick):
    headline = quick["summary"]
    assert [t["key"] for t in headline["targets"]] == [t[0] for t in summary.TARGETS]
    by_key = {t["key"]: t for t in headline["targets"]}
    assert by_key["train_pointmass_n6_fast"]["measured"] is None  # the quick run trains the smoke preset
    assert _finite_number(by_key["policy_step_cpu_ms"]["measured"])
    assert "pointmass_smoke" in headline["train"] and "float32" in headline["matmul_flop_per_s"]


@pytest.mark.slow
def test_the_physics_section_steps_mjx_and_counts_its_contacts():
    from mjx_isli.benchmarks.physics import physics_throughput

    row = physics_throughput(n=3, batch=2, steps=2, repeats=1)
    assert _finite_number(row["env_steps_per_s"]) and row["physics_steps_per_s"] == pytest.approx(
        row["env_steps_per_s"] * row["substeps"])
    assert row["candidate_contacts"] > 0 and 0 <= row["mean_active_contacts"] <= row["candidate_contacts"]


def test_no_budget_skips_every_measurement_and_still_writes_the_json(tmp_path, capsys):
    path = tmp_path / "none.json"
    assert main(["bench", "--quick", "--out", str(path), "--max-seconds", "0"]) == 0
    doc = json.loads(path.read_text())
    assert doc["complete"] is True and list(doc["sections"]) == list(suite.DEFAULT_SECTIONS)
    for sec in doc["sections"].values():
        assert sec["status"] == "partial" and all("skipped" in r for r in sec["results"])
    assert all(t["measured"] is None for t in doc["summary"]["targets"])
    assert capsys.readouterr().out.rstrip().endswith(f"wrote {path}")


def test_a_failing_measurement_is_recorded_and_the_next_still_runs():
    rows, flushes = [], []
    suite.measure([({"i": 0}, lambda: 1 / 0), ({"i": 1}, lambda: {"value": 2.0})], float("inf"), rows,
                   lambda: flushes.append(len(rows)))
    assert "ZeroDivisionError" in rows[0]["error"] and rows[1]["value"] == 2.0
    assert flushes == [1, 2] and suite.status(rows) == "partial"  # the JSON rewritten after each row
    assert suite.status(rows[:1]) == "error" and suite.status(rows[1:]) == "ok"


def test_past_the_deadline_every_measurement_is_skipped_unstarted():
    started = []
    rows = []
    suite.measure([({"i": i}, lambda i=i: started.append(i) or {}) for i in range(3)], 0.0, rows,
                   lambda: None)
    assert started == [] and [r["i"] for r in rows] == [0, 1, 2] and all("skipped" in r for r in rows)


def test_coarse_to_fine_is_a_permutation_ends_first():
    xs = [128 * 2**k for k in range(8)]
    order = profiles.coarse_to_fine(xs)
    assert sorted(order) == xs and order[:3] == [128, 16384, 1024]


def test_every_section_lists_its_measurements_without_running_them():
    p = profiles.PROFILES["quick"]
    labels = {name: [label for label, _ in measurements(p)] for name, measurements in suite.SECTIONS.items()}
    assert labels["env"] == [{"backend": "pointmass", "n_agents": 6, "batch": 16},
                             {"backend": "pointmass", "n_agents": 6, "batch": 64},
                             {"backend": "mjx", "n_agents": 6, "batch": 8}]
    assert labels["physics"] == [{"n_agents": 6, "batch": 8}]
    assert set(suite.DEFAULT_SECTIONS) == set(suite.SECTIONS) - {"physics"}


@pytest.mark.parametrize("argv, field", [
    (["--sections", "env,gpu"], "unknown bench section"),
    (["--set", "batchsize=[4]"], "unknown bench field"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, field):
    assert main(["bench", "--quick", "--out", str(tmp_path / "x.json"), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0]


def test_the_cpu_profile_measures_planar_and_wheels_as_pairs():
    labels = [label for label, _ in suite.SECTIONS["env"](profiles.PROFILES["cpu"])]
    robots = [(r["backend"], r["n_agents"], r["batch"]) for r in labels if r["backend"] != "pointmass"]
    assert robots[:3] == [("mjx+wheels", 6, 16), ("mjx+wheels", 30, 16), ("mjx+wheels", 10, 16)]
    assert len(robots) == 4 * 2  # the pair at every N and MJX batch of the profile


def test_the_summary_divides_the_wheels_cost_by_the_planar_one_and_judges_it_on_a_cpu():
    def doc(platform):
        rows = [{"backend": b, "n_agents": 6, "batch": batch, "env_steps_per_s": rate}
                for b, batch, rate in (("mjx", 16, 300.0), ("wheels", 16, 100.0), ("mjx", 64, 400.0),
                                       ("wheels", 64, 320.0))]
        return {"device": {"platform": platform, "device_kind": "x", "device_count": 1},
                "profile_name": "cpu", "sections": {"env": {"status": "ok", "results": rows}}}

    cpu = summary.headline(doc("cpu"))
    assert cpu["wheels_cost_over_planar"] == pytest.approx({"n6_b16": 3.0, "n6_b64": 1.25})
    (target,) = cpu["cpu_targets"]
    assert target["measured"] == pytest.approx(3.0) and target["met"] is False  # the worst batch
    paired = doc("cpu")
    rows = paired["sections"]["env"]["results"]
    paired["sections"]["env"]["results"] = [{"backend": "mjx+wheels", "n_agents": 6, "batch": 16,
                                             "models": {"mjx": rows[0], "wheels": rows[1]},
                                             "wheels_cost_over_planar": 2.5}]
    both = summary.headline(paired)  # a pair's rows count as the models' own; its ratio is its own
    assert both["env_best"]["wheels_n6"]["env_steps_per_s"] == 100.0
    assert both["wheels_cost_over_planar"] == {"n6_b16": 2.5} and both["cpu_targets"][0]["met"] is False
    assert summary.headline(doc("gpu"))["cpu_targets"][0]["measured"] is None
    assert "wheels / planar cost per env step n6_b16: 3" in summary.table({**doc("cpu"), "summary": cpu})
