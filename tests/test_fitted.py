"""Domain randomisation centred on a fit (evaluation/fitted.py, ``isli train --fitted``)."""

import argparse
import json

import pytest

from mjx_isli.cli import main
from mjx_isli.cli import train as train_cli
from mjx_isli.evaluation import fitted

FIT = {"parameters": ["floor_friction", "motor_gain", "stall_torque", "latency"],
       "fitted": {"floor_friction": 0.6, "motor_gain": 1.1, "stall_torque": 0.12, "latency": 2},
       "standard_error": {"floor_friction": 0.05, "motor_gain": 0.001, "stall_torque": None},
       "not_excited": ["stall_torque"],
       "bounds": {"floor_friction": [0.02, 1.2], "motor_gain": [0.5, 1.5], "stall_torque": [0.02, 0.4],
                  "latency": [0, 5]},
       "robot": "wheels"}


def test_ranges_are_sigmas_of_error_at_least_five_percent_and_bounds_where_unexcited():
    out = fitted.overrides(FIT)
    assert out["randomise.floor_friction"] == pytest.approx([0.5, 0.7])  # 2 x 0.05 each side
    assert out["randomise.motor_gain"] == pytest.approx([1.045, 1.155])  # 0.002 < 5% of 1.1
    assert out["randomise.stall_torque"] == [0.02, 0.4]  # not excited: the whole search
    assert out["loop.act_latency"] == 2 and out["mjx.robot"] == "wheels"
    assert fitted.overrides(FIT, sigmas=4.0)["randomise.floor_friction"] == pytest.approx([0.4, 0.8])
    low = dict(FIT, fitted=dict(FIT["fitted"], floor_friction=0.05))
    assert fitted.overrides(low)["randomise.floor_friction"][0] == 0.0  # never below zero
    with pytest.raises(ValueError, match="--fitted-sigmas"):
        fitted.overrides(FIT, sigmas=0.0)


def test_a_deadband_becomes_its_whole_duty_and_per_robot_gains_a_spread():
    fit = dict(FIT, parameters=[*FIT["parameters"], "deadband"], fitted=dict(FIT["fitted"], deadband=9),
               per_robot={"motor_gain": [1.0, 1.1, 1.21], "standard_error": [0.01, 0.01, 0.01]})
    out = fitted.overrides(fit)
    assert out["randomise.deadband"] == [8.0, 9.0]  # every value in it switches off duties below 9
    assert out["randomise.motor_gain_spread"] == pytest.approx([0.0, 0.1])  # 1.0 and 1.21 about 1.1
    assert fitted.overrides(dict(fit, fitted=dict(fit["fitted"], deadband=0)))["randomise.deadband"] == [0, 0]
    assert "randomise.motor_gain_spread" not in fitted.overrides(FIT)


def test_a_bad_fit_file_is_named(tmp_path):
    with pytest.raises(ValueError, match="cannot be read"):
        fitted.load_fit(str(tmp_path / "absent.json"))
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(ValueError, match="not a JSON fit result"):
        fitted.load_fit(str(bad))
    bad.write_text(json.dumps({"parameters": ["mass"]}))
    with pytest.raises(ValueError, match="missing field"):
        fitted.load_fit(str(bad))
    bad.write_text(json.dumps(dict(FIT, fitted=dict(FIT["fitted"], motor_gain="x"))))
    with pytest.raises(ValueError, match="fitted.motor_gain"):
        fitted.load_fit(str(bad))


def _args(**kw):
    parser = argparse.ArgumentParser()
    train_cli.add_parser(parser.add_subparsers(dest="command"))
    argv = ["train"] + [x for k, v in kw.items() for x in (f"--{k.replace('_', '-')}", str(v))]
    return parser.parse_args(argv)


def test_train_takes_the_fit_as_its_scenario_and_set_wins(tmp_path):
    path = tmp_path / "fit.json"
    path.write_text(json.dumps(FIT))
    scenario, _, backend, _ = train_cli.resolve_configs(
        _args(out=tmp_path / "run", fitted=path, backend="mjx", set="randomise.motor_gain=[0.9,1.3]"))
    assert backend == "mjx" and scenario.mjx.robot == "wheels" and scenario.loop.act_latency == 2
    assert scenario.randomise.floor_friction == pytest.approx((0.5, 0.7))
    assert scenario.randomise.motor_gain == (0.9, 1.3)  # --set over the fit
    with pytest.raises(ValueError, match="--backend mjx"):
        train_cli.resolve_configs(_args(out=tmp_path / "run", fitted=path))
    with pytest.raises(ValueError, match="needs --fitted"):
        train_cli.resolve_configs(_args(out=tmp_path / "run", fitted_sigmas=3))


def test_the_cli_refuses_a_bad_fit_in_one_line(tmp_path, capsys):
    assert main(["train", "--backend", "mjx", "--fitted", str(tmp_path / "none.json"),
                 "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--fitted" in err[0], err
