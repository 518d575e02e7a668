import pytest

from mjx_isli.config import FOOT, default_config, from_dict


def test_default_is_the_real_robot_experiment():
    cfg = default_config()
    assert cfg.arena.width == pytest.approx(16 * FOOT) and cfg.arena.height == pytest.approx(14 * FOOT)
    assert cfg.swarm.n_agents == 6 and cfg.prober.interaction_radius == 0.25
    assert cfg.episode.length == 1024 and cfg.prober.action_bins == 11


@pytest.mark.parametrize("n", [6, 10, 20, 30])
def test_supported_sizes(n):
    assert default_config(n).swarm.n_agents == n


@pytest.mark.parametrize("override, field", [
    ({"swarm.n_agents": 1}, "swarm.n_agents"),
    ({"prober.interaction_radius": 0.0}, "prober.interaction_radius"),
    ({"prober.sensing_radius": -1.0}, "prober.sensing_radius"),
    ({"episode.ctrl_dt": 0}, "episode.ctrl_dt"),
    ({"swarm.leader": 6}, "swarm.leader"),
    ({"swarm.leader": -1}, "swarm.leader"),
    ({"episode.action_mode": "gaussian"}, "episode.action_mode"),
    ({"flocking.spacing": float("nan")}, "flocking.spacing"),
    ({"mjx.sim_dt": 0.03}, "mjx.sim_dt"),
])
def test_invalid_values_name_the_field(override, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        from_dict(override)


def test_unknown_keys_are_rejected():
    with pytest.raises(ValueError, match="unknown key"):
        from_dict({"swarm.n_agent": 6})
    with pytest.raises(ValueError, match="unknown key"):
        from_dict({"physics": {}})


def test_overrides_nested_and_dotted_agree_and_are_immutable():
    a = default_config().with_overrides({"swarm": {"n_agents": 10}, "prober.max_speed": 0.4})
    b = from_dict({"swarm.n_agents": 10, "prober": {"max_speed": 0.4}})
    assert a == b and a.swarm.n_agents == 10
    with pytest.raises(AttributeError):
        a.swarm.n_agents = 3  # frozen
