"""``isli hil`` (deploy/hil.py): a short episode end to end over loopback DDS, two processes, against the same
episode run in process; and its pieces. No timing is asserted."""

import json
import os

import numpy as np
import pytest

from mjx_isli.cli import main
from mjx_isli.deploy import dds
from mjx_isli.evaluation import calibration

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODEL = os.path.join(ROOT, "models", "pointmass-n6")


def test_choice_is_the_unique_maximum():  # the choice hil reports (calibration.unique_argmax)
    assert calibration.unique_argmax(np.array([0, 5, 2])) == 1
    assert calibration.unique_argmax(np.array([4, 1, 4])) == -1
    assert calibration.unique_argmax(np.zeros(3, int)) == -1  # never touching the swarm is a miss


def test_percentiles_in_ms():  # hil's and the served loop's latency figures (dds.percentiles)
    p = dds.percentiles([0.001] * 98 + [0.010, 0.020])
    assert p["p50"] == pytest.approx(1.0) and p["max"] == pytest.approx(20.0)
    assert dds.percentiles([]) == {"p50": 0.0, "p90": 0.0, "p99": 0.0, "max": 0.0}


@pytest.mark.parametrize("argv, message", [(["--latency", "-0.1"], "--latency=-0.1 is invalid"),
                                           (["--jitter", "nan"], "--jitter=nan is invalid"),
                                           (["--commit", "1.5"], "--commit=1.5 is invalid")])
def test_bad_flags_are_one_line(tmp_path, capsys, argv, message):
    assert main(["hil", "--export", "none.npz", "--out", str(tmp_path / "out"), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_mocap_adds_noise_and_holds_a_dropped_fix():
    from mjx_isli.deploy.hil import Mocap

    true = np.array([[0.1, 0.2, 0.3], [-0.4, 0.5, -0.6]])
    assert np.array_equal(Mocap(0.0, 0.0, np.random.default_rng(0)).fix(true), true)  # ideal: exact
    noisy = Mocap(0.01, 0.0, np.random.default_rng(0))
    errors = np.concatenate([noisy.fix(true)[:, :2] - true[:, :2] for _ in range(2000)])
    assert np.std(errors) == pytest.approx(0.01, rel=0.05) and abs(np.mean(errors)) < 1e-3
    lost = Mocap(0.0, 1.0, np.random.default_rng(0))  # every fix after the first dropped: the first held
    first = lost.fix(true)
    assert np.array_equal(lost.fix(true + 1.0), first)
    half = Mocap(0.0, 0.5, np.random.default_rng(1))
    half.fix(true)
    held = np.mean([np.array_equal(half.fix(true + k)[0], half.last[0]) and half.last[0, 0] != true[0, 0] + k
                    for k in range(1, 2001)])
    assert held == pytest.approx(0.5, abs=0.05)


def test_the_published_yaw_is_the_robots_and_a_twist_replaces_the_setpoint():
    """The reference robot's true heading goes out (a point mass publishes yaw 0), and the action hil
    gives a Twist moves the robot's velocity setpoint onto it, not the measured velocity."""
    import jax

    from mjx_isli.config import default_config
    from mjx_isli.deploy.hil import prober_setpoint, sim_env, true_poses

    cfg = default_config(n_agents=2)
    point = sim_env(cfg, "pointmass")
    state = point.reset(jax.random.PRNGKey(0))
    poses = true_poses(point, state)
    assert poses.shape == (3, 3) and np.all(poses[:, 2] == 0)
    assert np.array_equal(prober_setpoint(state, 2), np.asarray(state.pipeline_state.velocities)[2])
    ref = sim_env(cfg.with_overrides({"loop.position_noise": 0.01, "loop.dropout": 0.1}), "reference")
    assert ref.cfg.loop.position_noise == 0 and ref.cfg.loop.dropout == 0  # they act on the mocap stream
    state = ref.reset(jax.random.PRNGKey(0))
    step = jax.jit(ref.step)
    for _ in range(3):
        state = step(state, np.array([1.0, 0.0], np.float32))
    yaw = np.asarray(ref.physics.yaw(state.pipeline_state.physics))
    assert np.array_equal(true_poses(ref, state)[:, 2], yaw.astype(np.float64)) and np.any(yaw != 0)
    setpoint = prober_setpoint(state, 2)
    assert np.allclose(setpoint, [3 * cfg.prober.max_accel * cfg.episode.ctrl_dt, 0.0], atol=1e-6)
    assert not np.allclose(setpoint, np.asarray(state.pipeline_state.velocities)[2], atol=1e-4)


@pytest.mark.slow
def test_an_episode_on_the_reference_robot_over_loopback_dds(tmp_path):
    """hil with the reference robot as the robots (hidden parameters from a seed), its motion capture
    noisy and lossy, at real time: every step's poses go out with the robots' real headings, most steps
    go round the loop, and the bag holds poses and commands. Bounded as the test above."""
    from rosbags.rosbag2 import Reader

    from mjx_isli.deploy import ros_msgs as m
    from mjx_isli.deploy.numpy_policy import export_policy

    export = str(tmp_path / "policy.npz")
    export_policy(MODEL, export)
    out = tmp_path / "hil"
    assert main(["hil", "--export", export, "--backend", "reference", "--set", "reference.hidden_seed=3",
                 "--set", "loop.position_noise=0.005", "--set", "loop.dropout=0.05", "--steps", "100",
                 "--domain", "94", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    ep = summary["episode_results"][0]
    assert summary["backend"] == "reference" and ep["answered"] > 60 and ep["serve"]["policy_steps"] >= 60
    with Reader(str(out / "bag")) as bag:
        arrays = [m.PoseArray.deserialize(raw).poses for c, _, raw in bag.messages()
                  if c.topic == "/mocap/poses"]
    assert len(arrays) == 100 and all(len(a) == 7 for a in arrays)
    quat = np.array([[p.orientation.z, p.orientation.w] for p in arrays[-1]])
    assert np.allclose(np.hypot(quat[:, 0], quat[:, 1]), 1.0, atol=1e-6) and np.any(quat[:, 0] != 0)


@pytest.mark.slow
def test_a_short_episode_over_loopback_dds_identifies_as_in_process(tmp_path, capsys):
    """200 steps (10 s of sim time) at twice real time with 50 ms of injected latency and 20 ms of jitter,
    the served prober in its own process, DDS on 127.0.0.1 only (domain 93): the identification is one
    that the in-process run of the same episode gives with 0 to 3 steps of actuation delay, and the bag
    holds what went over the wire. Bounded: the served prober's first command within 60 s, the episode 5 s
    of wall time."""
    from rosbags.rosbag2 import Reader

    from mjx_isli.deploy import ros_msgs as m
    from mjx_isli.deploy.numpy_policy import export_policy

    export = str(tmp_path / "policy.npz")
    export_policy(MODEL, export)
    out = tmp_path / "hil"
    assert main(["hil", "--export", export, "--steps", "200", "--speed", "2", "--latency", "0.05",
                 "--jitter", "0.02", "--domain", "93", "--out", str(out), "--json"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert json.loads(capsys.readouterr().out) == summary  # --json: the summary alone on stdout
    ep = summary["episode_results"][0]
    assert ep["in_process"]["act_latency"] == [0, 1, 2, 3]
    assert ep["in_process"]["choice"][0] == ep["leader"]  # the case is one the policy solves in 10 s
    assert ep["matches_in_process"] and ep["choice"] in ep["in_process"]["choice"]
    assert summary["accuracy"] == float(ep["identified"]) and summary["argv"][0] == "isli"
    assert summary["export_source"]["checkpoint"] == os.path.normpath(MODEL)
    assert ep["answered"] > 150 and ep["serve"]["policy_steps"] >= 150  # most steps went round the loop
    assert ep["sim_step_ms"]["p50"] > 0 and 0 <= ep["sim_behind_steps"] <= 200
    with Reader(str(out / "bag")) as bag:
        counts = {c.topic: c.msgcount for c in bag.connections}
        assert counts["/mocap/poses"] == 200 and counts["/cmd_vel"] > 150 and counts["/leader_belief"] > 150
        first = next(raw for c, _, raw in bag.messages() if c.topic == "/mocap/poses")
    poses = m.PoseArray.deserialize(first).poses
    assert len(poses) == 7 and all(np.isfinite([p.position.x, p.position.y]).all() for p in poses)


def test_results_table_has_a_row_per_hil_run(repo_script, tmp_path, monkeypatch):
    table = repo_script("scripts/results/results_table.py")
    folder = tmp_path / "results" / "hil" / "2026-12-22-0123456"
    (folder / "bag").mkdir(parents=True)
    (folder / "bag" / "bag.db3.zstd").write_bytes(b"x" * 2048)
    ep = {"latency_sim_ms": {"p50": 31.0, "p99": 44.3}, "serve": {"compute_ms": {"p50": 2.05, "p99": 6.77}}}
    summary = {"backend": "pointmass", "n_agents": 6, "episodes": 2, "steps": 1024, "speed": 2.0,
               "latency_s": 0.05, "jitter_s": 0.02, "accuracy": 0.5, "matches_in_process": 2, "held_steps": 7,
               "serve_missed_deadlines": 1, "episode_results": [ep, ep], "device": {"device_kind": "cpu"},
               "argv": ["isli", "hil", "--export", "p.npz"],
               "export_source": {"checkpoint": "models/pointmass-n6", "update": 736}}
    (folder / "summary.json").write_text(json.dumps(summary))
    monkeypatch.setattr(table, "ROOT", str(tmp_path))
    lines = table.hil_runs()  # the rows between RESULTS.md's markers; the heading and prose are by hand
    assert lines[0].startswith("| run | robots |")
    assert lines[-1] == ("| ../results/hil/2026-12-22-0123456 | pointmass, N = 6 | 2 x 1024 | x2 "
                         "| 50 + U[0, 20] ms "
                         "| 0.500 | 2 of 2 | 31.0 / 44.3 ms | 7 of 2048 | 2.05 / 6.77 ms | 1 | 2 KiB | cpu "
                         "| `isli hil --export p.npz`, the export of `models/pointmass-n6` (update 736) |")


@pytest.mark.slow
def test_a_committing_prober_over_loopback_dds_commits_and_publishes_its_estimate(tmp_path):
    """``--commit 0.8`` with the shipped N = 30 leader-head prober, 300 steps at twice real time (domain
    95, 127.0.0.1 only; at four times a loaded 2-core CPU failed serve's rate check, N = 30's step taking
    over half the 12.5 ms period): the served prober and the in-process one each commit inside the episode
    (seed 0's commits at steps 87 to 121 on a 2-core CPU), and the bag holds the head's posterior; an
    export without a leader head is refused in one line before any process starts."""
    from rosbags.rosbag2 import Reader

    from mjx_isli.deploy import ros_msgs as m
    from mjx_isli.deploy.numpy_policy import export_policy

    export = str(tmp_path / "leader.npz")
    export_policy(os.path.join(ROOT, "models", "pointmass-n30-leader"), export)
    out = tmp_path / "hil"
    assert main(["hil", "--export", export, "--commit", "0.8", "--steps", "300", "--speed", "2",
                 "--domain", "95", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    ep = summary["episode_results"][0]
    assert summary["commit"] == 0.8 and summary["n_agents"] == 30
    assert ep["committed_at"] is not None and 0 <= ep["committed_at"] < 300
    assert len(ep["in_process"]["committed_at"]) == len(ep["in_process"]["act_latency"])
    assert ep["in_process"]["committed_at"][0] is not None
    with Reader(str(out / "bag")) as bag:
        counts = {c.topic: c.msgcount for c in bag.connections}
        raw = next(raw for c, _, raw in bag.messages() if c.topic == "/leader_estimate")
    estimates = counts["/leader_estimate"]
    assert estimates > 200 and abs(estimates - counts["/leader_belief"]) <= 1  # one a policy step
    posterior = np.asarray(m.Float32MultiArray.deserialize(raw).data)
    assert posterior.shape == (30,) and posterior.sum() == pytest.approx(1.0, abs=1e-4)

    plain = str(tmp_path / "plain.npz")
    export_policy(MODEL, plain)
    assert main(["hil", "--export", plain, "--commit", "0.8", "--out", str(tmp_path / "refused")]) == 2
    assert not (tmp_path / "refused").exists()
