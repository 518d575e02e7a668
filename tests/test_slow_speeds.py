"""scripts/experiments/slow_speeds.py: the speed-against-command table of docs/MECANUM.md."""

import numpy as np


def test_commands_cover_each_speed_and_direction_and_fractions_project_on_them(repo_script):
    script = repo_script("scripts/experiments/slow_speeds.py")
    cmd = script.commands()
    assert cmd.shape == (9, 2)
    np.testing.assert_allclose(np.linalg.norm(cmd, axis=-1), np.repeat(script.SPEEDS, 3))
    np.testing.assert_allclose(cmd[1] / np.linalg.norm(cmd[1]), [np.sqrt(0.5)] * 2)  # the diagonal
    velocity = np.stack([0.5 * cmd + np.array([[-cmd[i, 1], cmd[i, 0]] for i in range(9)])] * 4)
    np.testing.assert_allclose(script.fractions(velocity, cmd), [0.5] * 9)  # the sideways part left out


def test_a_bad_override_is_one_line_and_exit_2(repo_script, capsys):
    script = repo_script("scripts/experiments/slow_speeds.py")
    assert script.main(["--set", "mjx.wheels.static_friction=-1"]) == 2
    assert "mjx.wheels.static_friction" in capsys.readouterr().err
