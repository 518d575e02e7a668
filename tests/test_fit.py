"""System identification (mjx_isli/evaluation/sysid.py, ``isli fit``): the log formats and their refusals, the
standard errors, the excitation, and (slow tier) known parameters recovered from a log that the
simulator generated with noise."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_isli.cli import main
from mjx_isli.config import default_config
from mjx_isli.evaluation import sysid

DT = default_config().episode.ctrl_dt


def _log(steps: int = 5, robots: int = 2) -> dict:
    rng = np.random.default_rng(0)
    return {"t": np.arange(steps) * DT, "positions": rng.normal(size=(steps, robots, 2)),
            "commands": rng.normal(size=(steps, robots, 2))}


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_a_log_reads_back_as_written(tmp_path, suffix):
    log = _log()
    path = str(tmp_path / f"run{suffix}")
    sysid.write_log(path, log["t"], log["positions"], log["commands"])
    back = sysid.read_log(path, DT)
    for k in log:
        np.testing.assert_allclose(back[k], log[k], rtol=1e-8, atol=1e-12)


def _npz(tmp_path, **arrays) -> str:
    path = str(tmp_path / "bad.npz")
    np.savez(path, **arrays)
    return path


def test_bad_logs_are_refused_naming_the_file_and_the_fault(tmp_path):
    log = _log()
    cases = {
        "missing array\\(s\\) \\['commands'\\]": dict(t=log["t"], positions=log["positions"]),
        "unequal lengths: t has 4 steps, positions 5": dict(t=log["t"][:4], positions=log["positions"],
                                                           commands=log["commands"]),
        "time is not increasing at step 2": dict(t=log["t"][[0, 1, 1, 3, 4]], positions=log["positions"],
                                                 commands=log["commands"]),
        "expected episode.ctrl_dt=0.05 s": dict(t=log["t"] * 2, positions=log["positions"],
                                                commands=log["commands"]),
        "non-finite values in positions": dict(t=log["t"], positions=log["positions"] * np.nan,
                                               commands=log["commands"]),
        "at least 3 steps of 1 robot": dict(t=log["t"][:2], positions=log["positions"][:2],
                                            commands=log["commands"][:2]),
    }
    for message, arrays in cases.items():
        with pytest.raises(ValueError, match=f"log .*bad.npz: .*{message}"):
            sysid.read_log(_npz(tmp_path, **arrays), DT)


def test_a_csv_with_a_missing_column_or_row_is_refused(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("t,robot,x,y,ax\n0,0,0,0,0\n")
    with pytest.raises(ValueError, match=r"missing column\(s\) \['ay'\]"):
        sysid.read_log(str(path), DT)
    path.write_text("t,robot,x,y,ax,ay\n0,0,0,0,0,0\n0,1,0,0,0,0\n0.05,0,0,0,0,0\n")
    with pytest.raises(ValueError, match="unequal lengths: 3 rows for 2 robots at 2 times"):
        sysid.read_log(str(path), DT)


def test_parameter_names_are_checked_against_the_robot_model():
    assert sysid.check_names(["latency", "floor_friction"], "planar") == ["floor_friction", "latency"]
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['grip'\]"):
        sysid.check_names(["grip"], "planar")
    with pytest.raises(ValueError, match="roller_friction: a parameter of the wheels robot only"):
        sysid.check_names(["roller_friction"], "planar")


def test_standard_errors_are_those_of_least_squares_and_inf_where_unexcited():
    """A linear model r = a x - y: the Gauss-Newton error of a is sigma / |x|; b has no effect."""
    x = jnp.linspace(-1.0, 1.0, 50)
    noise = jnp.asarray(np.random.default_rng(0).normal(0.0, 0.1, 50), jnp.float32)
    y = 2.0 * x + noise

    def residuals(p):
        return p[0] * x + 0.0 * p[1] - y

    a_hat = float(jnp.sum(x * y) / jnp.sum(x * x))
    errors = sysid._standard_errors(residuals, np.array([a_hat, 0.3]), 2)
    r = np.asarray(residuals(jnp.array([a_hat, 0.3])))
    expected = np.sqrt(r @ r / (50 - 2) / float(jnp.sum(x * x)))
    assert errors[0] == pytest.approx(expected, rel=1e-3) and errors[1] == float("inf")


def test_standard_errors_fall_back_to_differences_where_the_derivatives_are_nan():
    """The same linear model with a term whose forward derivative is NaN at zero though its value is not
    (sqrt at 0, as MJX's contact normals give the wheels robot): the errors by central differences."""
    x = jnp.linspace(-1.0, 1.0, 50)
    y = 2.0 * x + jnp.asarray(np.random.default_rng(0).normal(0.0, 0.1, 50), jnp.float32)

    def residuals(p):
        return p[0] * x + 0.0 * jnp.sqrt(p[1] - 0.3) - y

    a_hat = float(jnp.sum(x * y) / jnp.sum(x * x))
    assert np.isnan(np.asarray(jax.jacfwd(residuals)(jnp.array([a_hat, 0.3])))).any()
    errors = sysid._standard_errors(lambda p: residuals(p.at[1].set(0.3)), np.array([a_hat, 0.3]), 2)
    r = np.asarray(residuals(jnp.array([a_hat, 0.3])))
    expected = np.sqrt(r @ r / (50 - 2) / float(jnp.sum(x * x)))
    assert errors[0] == pytest.approx(expected, rel=1e-2) and errors[1] == float("inf")


def test_a_log_is_cut_where_every_robot_rested_long_enough():
    """Pieces start at 0 and where the velocity command leaves zero after REST_STEPS at zero for every
    robot; a shorter rest, or one robot still commanded, does not cut."""
    dt, rest = 0.05, sysid.REST_STEPS
    v = np.zeros((60, 2, 2))
    v[0:5, 0] = 0.1                      # robot 0 moves, then all rest for `rest` steps
    v[5 + rest:10 + rest, 1] = -0.2      # robot 1 moves: a cut at 5 + rest
    v[10 + rest + rest - 1:, 0] = 0.1    # after one step too few at rest: no cut
    accel = np.diff(v, axis=0, prepend=0.0) / dt
    assert sysid.rest_segments(accel, dt) == [(0, 5 + rest), (5 + rest, 60)]
    assert sysid.rest_segments(accel, dt, rest=rest - 1) == [(0, 5 + rest), (5 + rest, 19 + 2 * rest - 10),
                                                             (19 + 2 * rest - 10, 60)]
    assert sysid.rest_segments(np.zeros((7, 1, 2)), dt) == [(0, 7)]


def test_the_excitation_holds_each_block_then_its_negative_within_the_bound():
    cmd = sysid.excitation(3, 45, 2.0, seed=1, hold_steps=5)
    assert cmd.shape == (45, 3, 2)
    np.testing.assert_array_equal(cmd[0:5], np.repeat(cmd[:1], 5, 0))
    np.testing.assert_array_equal(cmd[5:10], -cmd[0:5])
    norms = np.linalg.norm(cmd, axis=-1)
    assert norms.max() <= 2.0 + 1e-9 and norms.min() >= 0.4 - 1e-9


@pytest.mark.parametrize("argv, message", [
    (["--params", "grip"], "unknown parameter"),
    (["--params", "mass", "--bounds", "mass=2,1"], "LO < HI"),
    (["--params", "mass", "--log", "missing.npz"], "missing.npz"),
])
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys, tmp_path):
    log = str(tmp_path / "run.npz")
    sysid.write_log(log, *_log().values())
    assert main(["fit", "--log", log, *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def _broken_bag(folder, how: str) -> str:
    """A rosbag2 folder damaged as ``how`` says: "empty" (no metadata.yaml), "yaml" (metadata that does not
    parse), "utf8" (metadata that is no UTF-8), "truncated" (its storage file cut to a third)."""
    from mjx_isli.records import rosbag

    bag = folder / how
    if how == "empty":
        bag.mkdir()
    elif how in ("yaml", "utf8"):
        bag.mkdir()
        broken = b"rosbag2_bagfile_information: [\n" if how == "yaml" else b"\xff\xfe"
        (bag / "metadata.yaml").write_bytes(broken)
    else:
        rosbag.write_bag(str(bag), np.arange(5) * DT, np.zeros((5, 2, 2)), np.zeros((5, 2, 2)))
        store = next(bag.glob("*.db3"))
        store.write_bytes(store.read_bytes()[:store.stat().st_size // 3])
    return str(bag)


def _damaged_file(folder, how: str) -> str:
    path = folder / ("run.csv" if how == "latin1" else "run.npz")
    log = _log()
    if how == "empty":
        path.write_bytes(b"")
    elif how == "truncated":
        np.savez(path, **log)
        path.write_bytes(path.read_bytes()[:200])
    elif how == "objects":
        np.savez(path, **{**log, "t": np.array([None] * 5, dtype=object)})
    elif how == "npy":
        with open(path, "wb") as f:
            np.save(f, log["t"])
    elif how == "text":
        np.savez(path, **{**log, "t": np.array(["0"] * 5)})
    else:
        path.write_bytes(b"t,robot,x,y,ax,ay\n0,0,\xe9,0,0,0\n")
    return str(path)


@pytest.mark.parametrize("make, how", [
    *((_damaged_file, how) for how in ("empty", "truncated", "objects", "npy", "text", "latin1")),
    *((_broken_bag, how) for how in ("empty", "yaml", "utf8", "truncated"))])
def test_a_damaged_log_is_one_line_naming_it(tmp_path, capsys, make, how):
    path = make(tmp_path, how)
    assert main(["fit", "--log", path, "--params", "mass"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"isli fit: error: log {path}: "), err


@pytest.mark.parametrize("scale", [1e6, 1e300])
def test_positions_outside_the_arena_are_refused_naming_the_file_and_field(tmp_path, capsys, scale):
    """Positions in another unit (1e6: micrometres read as metres) or overflowing ones (1e300): the fit
    would run on them and write a friction beside a NaN; refused before anything compiles."""
    log = _log()
    log["positions"][3, 1] = (scale, 0.5)
    path = str(tmp_path / "run.npz")
    sysid.write_log(path, *log.values())
    assert main(["fit", "--log", path, "--params", "mass"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"log {path}: positions: robot 1 at step 3 is at" in err[0], err
    assert "more than 0.3 m outside the 4.877 x 4.267 m arena" in err[0]
    inside = _log()
    inside["positions"][3, 1] = (2.4384 + 0.29, 0.0)  # within the margin: taken
    sysid.write_log(path, *inside.values())
    sysid.read_log(path, DT, default_config().arena)


def test_a_fit_that_is_not_finite_is_refused_naming_the_field():
    with pytest.raises(ValueError, match=r"the fit gave rms_error_m=nan, not a finite number"):
        sysid.check_finite({"fitted": {"floor_friction": 0.4}, "rms_error_m": float("nan")})
    with pytest.raises(ValueError, match=r"fitted.floor_friction=inf"):
        sysid.check_finite({"fitted": {"floor_friction": float("inf")}})
    sysid.check_finite({"fitted": {"latency": 2}, "bounds": {"mass": [0.5, 1.5]}, "standard_error": {}})
    shown = sysid.format_result({"parameters": ["mass"], "fitted": {"mass": 0.9},
                                 "standard_error": {"mass": None}, "not_excited": ["mass"],
                                 "nominal": {"mass": 0.9}, "rms_error_m": 0.001,
                                 "rms_error_at_nominal_m": 0.001, "robots": 2, "steps": 5})
    assert "mass: 0.9 +- inf (not excited) kg" in shown


@pytest.mark.slow
def test_known_parameters_are_recovered_from_a_simulated_noisy_log(tmp_path, capsys):
    """Planar robots, friction low enough that the traction limit binds on some blocks, a weak motor and
    two steps of actuation latency, 2 mm of position noise: each within 10% of the truth, latency exact."""
    cfg = default_config()
    truth = {"floor_friction": 0.1, "motor_gain": 0.8, "latency": 2}
    log = sysid.synthetic_log(cfg, truth, np.array([[-1.0, 0.0], [1.0, 0.5]]), steps=60, max_accel=2.0,
                            noise=0.002, seed=0)
    path, out = str(tmp_path / "run.csv"), str(tmp_path / "fit.json")
    sysid.write_log(path, log["t"], log["positions"], log["commands"])
    assert main(["fit", "--log", path, "--params", "floor_friction,motor_gain,latency", "--popsize", "8",
                 "--maxiter", "15", "--out", out]) == 0
    result = json.loads(open(out).read())
    assert result["fitted"]["latency"] == 2
    for name in ("floor_friction", "motor_gain"):
        assert abs(result["fitted"][name] / truth[name] - 1) < 0.1, (name, result["fitted"])
        assert 0 < result["standard_error"][name] < 0.1 * truth[name]
    assert result["rms_error_m"] < 0.004 < result["rms_error_at_nominal_m"]
    assert result["argv"][:2] == ["isli", "fit"] and result["log"] == "run.csv"
    shown = capsys.readouterr()
    assert "latency: 2 control steps" in shown.out
    lines = [line for line in shown.err.splitlines() if line.startswith("generation ")]
    rms = [float(line.split("error ")[1].split(" mm")[0]) for line in lines]
    assert lines[0].startswith("generation 1/15: ") and rms == sorted(rms, reverse=True)  # the best so far


def test_a_rosbag2_log_reads_back_at_the_control_step(tmp_path):
    """Fixes at 100 Hz, as a motion-capture system stamps them, and a command that changes every control
    step: resampled at ctrl_dt, the positions interpolated, each command held from its stamp."""
    from mjx_isli.records import rosbag

    t = np.arange(101) * 0.01
    positions = np.stack([np.stack([t, 2 * t], -1), np.stack([-t, t ** 2], -1)], 1)  # (101, 2, 2)
    per_step = np.random.default_rng(0).normal(size=(21, 2, 2))
    commands = per_step[np.floor(t / DT + 1e-9).astype(int)]
    bag = str(tmp_path / "run")
    rosbag.write_bag(bag, t, positions, commands)
    log = sysid.read_log(bag, DT)
    np.testing.assert_allclose(log["t"], np.arange(21) * DT, atol=1e-9)
    np.testing.assert_allclose(log["positions"], positions[::5], atol=1e-9)
    np.testing.assert_allclose(log["commands"], per_step, atol=1e-12)
    np.testing.assert_array_equal(log["robots"], [0, 1])
    assert not len(log["uncommanded"]) and sysid.uncommanded_note(bag, log) is None


def test_robots_without_commands_are_left_out_of_a_bag_log_saying_so(tmp_path):
    """Commands for robot 1 of 3 only (as a hil bag holds the prober's alone): robots 0 and 2 are not
    fitted, and the note names them."""
    from mjx_isli.records import rosbag

    t = np.arange(6) * DT
    positions = np.random.default_rng(0).uniform(-1, 1, (6, 3, 2))
    commands = np.random.default_rng(1).normal(size=(6, 3, 2))
    bag = str(tmp_path / "run")
    rosbag.write_bag(bag, t, positions, commands, command_topic="/robot1/cmd_accel", command_robot=1)
    log = sysid.read_log(bag, DT)
    np.testing.assert_array_equal(log["robots"], [1])
    np.testing.assert_allclose(log["positions"], positions[:, 1:2], atol=1e-9)
    np.testing.assert_allclose(log["commands"], commands[:, 1:2], atol=1e-9)
    assert sysid.uncommanded_note(bag, log) == (
        f"log {bag}: fitting robot(s) [1] only; robot(s) 0, 2 have no commands in it (in an isli hil bag, "
        "the swarm ran its own controller)")


def test_velocity_commands_become_the_accelerations_that_integrate_to_them():
    """The zero-order-hold integral from rest of accel_of_velocity's accelerations is the velocities."""
    velocity = np.random.default_rng(0).normal(size=(20, 2, 2))
    accel = sysid.accel_of_velocity(velocity, DT)
    np.testing.assert_allclose(np.cumsum(accel, axis=0) * DT, velocity, atol=1e-12)
    np.testing.assert_allclose(accel[0], velocity[0] / DT)


HIL_BAG = "results/hil/2026-12-22-71fc495/bag"  # isli hil, 6 agents and the prober, pose row 6


def test_a_hil_bag_is_the_prober_alone_its_twists_as_accelerations():
    """Without flags: the prober (row 6) only, at rest at the start, its accelerations integrating to the
    Twists the bag holds (records.rosbag.read_bag's world-frame velocities)."""
    from mjx_isli.records import rosbag

    log = sysid.read_log(HIL_BAG, DT, default_config().arena)
    raw = rosbag.read_bag(HIL_BAG, DT)
    np.testing.assert_array_equal(log["robots"], [6])
    np.testing.assert_array_equal(log["uncommanded"], np.arange(6))
    np.testing.assert_allclose(log["positions"], raw["positions"][:, 6:])
    np.testing.assert_allclose(np.cumsum(log["commands"], axis=0) * DT, raw["commands"][:, 6:], atol=1e-9)


@pytest.mark.parametrize("argv, message", [
    (["--pose-topic", "/mocap/nothing"], "--pose-topic '/mocap/nothing': no such topic"),
    (["--command-topic", "/leader_belief"], "--command-topic '/leader_belief': topic /leader_belief "
                                            "carries std_msgs/msg/Float32MultiArray"),
    (["--command-robot", "7"], "--command-robot 7: no such robot; the poses hold robots 0 .. 6"),
])
def test_bad_bag_flags_are_one_line_naming_the_flag_and_exit_2(argv, message, capsys):
    assert main(["fit", "--log", HIL_BAG, "--params", "latency", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"isli fit: error: {message}"), err


def test_bag_flags_on_a_file_log_are_refused_naming_the_flag(tmp_path, capsys):
    log = str(tmp_path / "run.npz")
    sysid.write_log(log, *_log().values())
    assert main(["fit", "--log", log, "--params", "mass", "--command-robot", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"isli fit: error: --command-robot: only for a rosbag2 log, and {log} is no folder"]


@pytest.mark.slow
def test_isli_fit_runs_on_the_committed_hil_bag(tmp_path, capsys):
    """The bag isli hil wrote, without flags, one cheap parameter: a finite result for the prober alone."""
    out = str(tmp_path / "fit.json")
    assert main(["fit", "--log", HIL_BAG, "--params", "latency", "--popsize", "2", "--maxiter", "1",
                 "--out", out]) == 0
    result = json.loads(open(out).read())
    assert result["robots"] == 1 and result["log_robots"] == [6] and result["log"] == "bag"
    assert result["steps"] == 1024 and 0 <= result["fitted"]["latency"] <= sysid.MAX_FIT_LATENCY
    assert np.isfinite(result["rms_error_m"]) and np.isfinite(result["rms_error_at_nominal_m"])
    assert "fitting robot(s) [6] only" in capsys.readouterr().out


@pytest.mark.slow
def test_twist_commands_replay_a_velocity_commanded_robot_better_than_measured_velocities(tmp_path):
    """The measurement behind accel_of_velocity (docs/LOOP.md). A planar robot driven as isli hil drives
    its prober, a = clip((v_cmd - v) / ctrl_dt, +-prober.max_accel) on its true velocity v, by velocity
    commands as isli serve makes them (the integral of accelerations within max_accel, a fifth of them
    lost, so the robot holds the one before); logged as a PoseArray and a Twist, read back with
    read_log and replayed at the same parameters: within 2 mm rms (measured 0.87 mm), where the
    finite-difference conversion, clip((v_cmd - v_meas) / ctrl_dt, +-max_accel), is over 20 mm off
    (measured 61 mm) without any noise on the fixes."""
    import jax

    from mjx_isli.records import rosbag

    cfg = default_config()
    dt, amax, steps = cfg.episode.ctrl_dt, cfg.prober.max_accel, 160
    sim = sysid.Simulator(cfg, 1, steps)
    backend, params = sim.backend, sim.params({})
    accel, v_cmd, v = sysid.excitation(1, steps, amax, seed=3, hold_steps=20), np.zeros((steps, 1, 2)), 0.0
    for k in range(steps):  # the served node's integral, its speed clipped (NumpyPolicy.velocity_command)
        v = v + accel[k] * dt
        v_cmd[k] = v * min(1.0, cfg.prober.max_speed / max(float(np.linalg.norm(v)), 1e-12))
        v = v_cmd[k]
    lost = np.random.default_rng(5).random(steps - 1) < 0.2  # for steps 1 .. steps - 1
    for k in np.flatnonzero(lost) + 1:
        v_cmd[k] = v_cmd[k - 1]
    pos0 = jnp.zeros((1, 2), jnp.float32)

    def body(phys, v):
        a = jnp.clip((v - backend.velocities(phys)[:1]) / dt, -amax, amax)
        phys = backend.step(phys, jnp.pad(a, ((0, 2), (0, 0))), params)
        return phys, backend.positions(phys)[:1]

    start = backend.init(jnp.concatenate([pos0, sim.parked]), params, jax.random.PRNGKey(0))
    _, track = jax.jit(lambda p: jax.lax.scan(body, p, jnp.asarray(v_cmd[:-1], jnp.float32)))(start)
    track = np.concatenate([np.zeros((1, 1, 2)), np.asarray(track, np.float64)])
    bag = str(tmp_path / "run")
    rosbag.write_bag(bag, np.arange(steps) * dt, track, v_cmd, "/mocap/poses", "/cmd_vel", rosbag.TWIST_TYPE)
    log = sysid.read_log(bag, dt)
    measured = np.concatenate([np.zeros((1, 1, 2)), np.diff(track, axis=0) / dt])
    replay = jax.jit(sim.run)

    def rms(commands: np.ndarray) -> float:
        out = replay(pos0, jnp.asarray(commands, jnp.float32), {}, jnp.int32(0))
        return float(np.sqrt(np.mean(np.sum((np.asarray(out, np.float64) - track) ** 2, -1))))

    setpoint, finite_difference = rms(log["commands"]), rms(np.clip((v_cmd - measured) / dt, -amax, amax))
    print(f"rms: setpoint {setpoint * 1000:.2f} mm, finite differences {finite_difference * 1000:.2f} mm")
    assert setpoint < 0.002 and finite_difference > 0.02
