"""Policy networks: observation embedding, S5 encoder, actor-critic heads."""

from mjx_isli.networks.actor_critic import (
    ActorCritic,
    Categorical,
    DiagGaussian,
    NetworkConfig,
    init_params,
    initial_carry,
    make_network,
    param_count,
    size_independent,
    to_env_action,
)

__all__ = ["ActorCritic", "Categorical", "DiagGaussian", "NetworkConfig", "init_params", "initial_carry",
           "make_network", "param_count", "size_independent", "to_env_action"]
