"""The sim-to-real gap matrix (mjx_isli/evaluation/gap.py, ``isli gap``): the conditions, the paired cells,
the
table, and one tiny matrix through the command line on the point-mass backend."""

import json

import numpy as np
import pytest

from mjx_isli.cli import main
from mjx_isli.config import default_config
from mjx_isli.evaluation import gap


def test_every_condition_is_a_valid_scenario():
    for name, overrides in gap.CONDITIONS.items():
        cfg = default_config(**overrides)
        assert cfg.loop.ideal == (name == "nominal"), name


def test_conditions_run_nominal_first_once_and_unknown_ones_are_refused():
    assert gap.parse_conditions("noise1cm,nominal,10hz,noise1cm") == ["nominal", "noise1cm", "10hz"]
    assert gap.parse_conditions(None) == list(gap.CONDITIONS)
    with pytest.raises(ValueError, match=r"unknown condition\(s\) \['5hz'\]"):
        gap.parse_conditions("10hz,5hz")


def test_a_cell_is_paired_against_the_nominal_episodes():
    nominal = {"identified": np.array([1, 1, 1, 1, 0, 1, 1, 1], bool)}
    here = {"identified": np.array([1, 0, 0, 1, 1, 0, 1, 1], bool)}
    summary = {"accuracy": 5 / 8, "accuracy_ci95": [0.3, 0.9], "time_to_identification_s": 3.0,
               "time_to_identification_median_s": 4.0, "return_mean": -10.0, "episodes": 8}
    c = gap.cell(summary, here, nominal)
    assert (c["only_nominal"], c["only_here"]) == (3, 1)
    assert c["accuracy_change"] == pytest.approx(-2 / 8)
    assert c["p_value_vs_nominal"] == pytest.approx(0.625)  # two-sided exact binomial, 1 of 4 at 1/2
    assert "accuracy_change" not in gap.cell(summary, nominal, None)


@pytest.mark.slow
def test_the_command_writes_the_matrix_with_its_record(tmp_path, capsys):
    out, fitted = tmp_path / "gap", tmp_path / "fit.json"
    fitted.write_text(json.dumps({"fitted": {"latency": 2}}))  # an isli fit result of the latency alone
    rc = main(["gap", "--prober", "oracle", "--prober", "random", "--conditions", "latency2,dropout10",
               "--fitted", str(fitted), "--episodes", "6", "--set", "episode.length=64", "--out", str(out),
               "--no-progress"])
    assert rc == 0
    summary = json.loads((out / "gap.json").read_text())
    assert summary["conditions"] == ["nominal", "latency2", "dropout10", "fitted"]
    assert summary["condition_overrides"]["fitted"] == {"loop.act_latency": 2}
    assert [r["source"] for r in summary["rows"]] == ["oracle", "random"]
    assert summary["argv"][:2] == ["isli", "gap"] and "code" in summary and "device" in summary
    oracle = summary["rows"][0]["cells"]
    assert oracle["latency2"]["only_nominal"] + oracle["latency2"]["only_here"] <= 6
    arrays = np.load(out / "gap.npz")
    assert arrays["identified"].shape == (2, 4, 6)
    assert (out / "gap.png").stat().st_size > 0
    table = capsys.readouterr().out
    assert table.startswith("| prober | nominal | latency2 | dropout10 | fitted |") and "| random |" in table


def test_a_fit_result_becomes_the_fitted_condition_and_its_physics_needs_mjx():
    result = {"fitted": {"floor_friction": 0.1, "motor_gain": 0.8, "latency": 2}}
    fitted = gap.fitted_condition(result)
    assert fitted == {"randomise.floor_friction": [0.1, 0.1], "randomise.motor_gain": [0.8, 0.8],
                      "loop.act_latency": 2}
    table = {**gap.CONDITIONS, "fitted": fitted}
    with pytest.raises(ValueError, match="condition fitted: randomise.floor_friction .* --backend mjx"):
        gap.matrix(default_config(), "pointmass", ["oracle"], ["fitted"], 2, table=table)
    with pytest.raises(ValueError, match="not an isli fit result"):
        gap.fitted_condition({"parameters": []})
    with pytest.raises(ValueError, match="condition wide: swarm.n_agents is not a loop"):
        gap.matrix(default_config(), "pointmass", ["oracle"], ["wide"], 2,
                   table={**gap.CONDITIONS, "wide": {"swarm.n_agents": 3}})  # the step reads that statically


@pytest.mark.parametrize("argv, message", [
    (["--conditions", "5hz"], "unknown condition"),
    (["--set", "loop.dropout=0.2"], "--set loop.dropout: the conditions set the loop"),
])
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys):
    assert main(["gap", "--prober", "oracle", "--episodes", "2", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


@pytest.mark.slow
def test_one_runner_per_row_gives_each_conditions_own_episodes():
    """The row's one compiled runner (gap.ConditionEnv, the condition a traced index) against each
    condition's own env evaluated on its own, as every cell was before: the same per-episode results, bit
    for bit, for the nominal cell (the loop at its ideal values), a latency (widened rings), noise and a
    stopped robot; the random prober, whose actions draw from the episode keys, included."""
    from mjx_isli.env.env import make_env
    from mjx_isli.evaluation.evaluate import evaluate, make_prober

    cfg = default_config(**{"episode.length": 48})
    conditions = ["nominal", "latency3", "noise2cm", "stopped1"]
    table = {**gap.CONDITIONS, "stopped1": {"loop.stopped_robots": 1, "loop.stop_window": [0.5, 1.5]}}
    summary, arrays = gap.matrix(cfg, "pointmass", ["random"], conditions, 5, seed=3, chunk=16, table=table)
    cells = summary["rows"][0]["cells"]
    assert len({c["return_mean"] for c in cells.values()}) == len(conditions)  # each condition its own
    for j, name in enumerate(conditions):
        env = make_env(cfg.with_overrides(table[name]))
        _, alone = evaluate(env, make_prober(env, "random", None), 5, 3, 16)
        np.testing.assert_array_equal(arrays["identified"][0, j], alone["identified"], err_msg=name)
        np.testing.assert_array_equal(arrays["time_to_identification"][0, j], alone["time_to_identification"],
                                      err_msg=name)
        assert cells[name]["return_mean"] == pytest.approx(
            float(np.mean(alone["return"])), rel=1e-6), name
