"""The reference robot's system-identification run (evaluation/sysid_run.py): its program, its hidden truth,
and its bag as isli fit reads it."""

import numpy as np
import pytest

from mjx_isli.config import default_config
from mjx_isli.evaluation import sysid, sysid_run


def test_the_program_reverses_each_block_then_rests_within_the_speed():
    rc = sysid_run.RunConfig(robots=3, steps=95, hold_steps=5, rest_steps=9)
    v = sysid_run.velocity_program(rc)
    assert v.shape == (95, 3, 2)
    moving = np.r_[0:10, 19:29, 38:48, 57:67, 76:86]
    speed = np.linalg.norm(v[moving], axis=-1)
    assert np.all(speed <= rc.max_speed + 1e-12) and np.all(speed >= 0.3 * rc.max_speed - 1e-12)
    assert np.array_equal(v[5:10], -v[0:5]) and np.array_equal(v[0], v[4])  # held, then reversed
    assert np.all(v[10:19] == 0) and not np.array_equal(v[19], v[0])  # a rest, then a new velocity
    assert np.array_equal(v, sysid_run.velocity_program(rc))  # the seed decides it
    accel = np.diff(v, axis=0, prepend=0.0) / 0.05
    assert sysid.rest_segments(accel, 0.05) == [(0, 19), (19, 38), (38, 57), (57, 76), (76, 95)]


def test_the_hidden_latency_is_the_seeds_and_in_range():
    drawn = [sysid_run.hidden_latency(s) for s in range(200)]
    assert drawn == [sysid_run.hidden_latency(s) for s in range(200)]
    assert set(drawn) == set(range(sysid_run.MAX_LATENCY + 1))


def test_starts_are_apart_and_centred():
    s = sysid_run.starts(4)
    gaps = np.linalg.norm(s[:, None] - s[None], axis=-1)[np.triu_indices(4, 1)]
    assert np.all(gaps >= sysid_run.SPACING - 1e-12) and np.allclose(s.mean(axis=0), 0.0)


def test_too_few_robots_is_refused_naming_the_field():
    with pytest.raises(ValueError, match="robots=2"):
        sysid_run.run_config(default_config(), sysid_run.RunConfig(robots=2), 0)


def test_the_truth_is_the_hidden_draw_and_the_score_its_error():
    cfg, rc = default_config(), sysid_run.RunConfig(robots=3)
    truth = sysid_run.truth(cfg, rc, 7)
    assert truth == sysid_run.truth(cfg, rc, 7) and truth != sysid_run.truth(cfg, rc, 8)
    lo, hi = cfg.reference.floor_friction_range
    assert lo <= truth["floor_friction"] <= hi and len(truth["motor_gain_per_robot"]) == 3
    assert truth["motor_gain"] == pytest.approx(np.mean(truth["motor_gain_per_robot"]))
    fit = {"fitted": {"floor_friction": truth["floor_friction"] * 1.1, "latency": truth["latency"] + 1},
           "standard_error": {"floor_friction": 0.01}}
    score = sysid_run.score(fit, truth)
    assert score["floor_friction"]["relative_error"] == pytest.approx(0.1)
    assert score["latency"]["error_steps"] == 1


def test_a_recorded_run_reads_back_as_setpoint_steps_and_delayed_motion(tmp_path):
    """20 control steps of 3 reference robots: the bag reads back to the captured positions, its commands
    are the setpoints' steps over ctrl_dt, and no robot moves before its first command arrives."""
    cfg = default_config()
    rc = sysid_run.RunConfig(robots=3, steps=20, hold_steps=5, noise=0.0)
    seed = next(s for s in range(50) if sysid_run.hidden_latency(s) == 2)
    run = sysid_run.record(cfg, rc, seed)
    assert run["positions"].shape == (20, 3, 2) and run["yaw"].shape == (20, 3)
    assert np.allclose(run["positions"][0], sysid_run.starts(3), atol=1e-6)
    assert np.allclose(run["positions"][2], run["positions"][0], atol=1e-4)  # the command is 2 steps away
    assert np.max(np.abs(run["positions"] - run["positions"][0])) > 0.01  # then the robots drive
    sysid_run.write(str(tmp_path / "bag"), run)
    log = sysid.read_log(str(tmp_path / "bag"), cfg.episode.ctrl_dt, cfg.arena,
                         command_topic=sysid_run.COMMAND_TOPIC)
    assert np.allclose(log["positions"], run["positions"], atol=1e-9)
    steps = np.diff(np.concatenate([np.zeros((1, 3, 2)), run["setpoints"]]), axis=0) / cfg.episode.ctrl_dt
    assert np.allclose(log["commands"], steps, atol=1e-6)
