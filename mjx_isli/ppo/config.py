"""PPO configuration and presets: frozen dataclasses, a unit and a source on every number.

Sources: "paper" (ICRA 2025, III-D), "precursor" (the author's earlier PaxRL code, REFERENCE.md: the
PPO settings the paper leaves out), "chosen here" with the reason.

Presets:
  paper  the paper's run: 128 envs x 512-step rollouts, 500 M steps, lr 5e-4 -> 5e-6, precursor rest.
  fast   the same objective sized for one H100: 4096 envs x 128-step rollouts (524 K steps per update
         instead of 65 K), 8 minibatches of 512 whole env sequences instead of 32 of 4. Why: a batched
         env step and a policy step cost about the same from 128 to a few thousand envs on the GPU
         (REFERENCE.md), so 32x the envs is ~32x the throughput; the shorter rollout keeps updates
         frequent (~950 updates over 500 M steps) and backpropagates through 128-step windows of the
         1024-step episode (the S5 state itself is carried across rollouts); fewer, larger minibatches keep
         the device busy. Everything else is the paper's.
  smoke  a tiny network and batch for CPU tests: 8 envs x 16 steps, H = 32, P = 32, one S5 block.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from mjx_isli.networks.actor_critic import NetworkConfig


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    num_envs: int = 128  # parallel envs; paper
    rollout_length: int = 512  # env steps per env per update; paper
    total_steps: int = 500_000_000  # env steps (all envs) over the run; paper
    gamma: float = 0.99  # discount per control step; paper
    gae_lambda: float = 0.95  # GAE lambda; paper
    lr_start: float = 5e-4  # Adam step size at the first gradient step; paper
    lr_end: float = 5e-6  # step size at the last gradient step, linear in between; paper
    lr_warmup_updates: int = 0  # PPO updates over which the step size rises linearly from 0 to the
    # schedule's (the schedule times min(1, (g + 1) / warm-up gradient steps)); 0 = the paper's schedule.
    # Chosen here for fine-tuning (--init), where Adam starts afresh on converged parameters: its first
    # steps move every coordinate by about the full step size whatever the gradient's noise (Liu et al.
    # 2020, "On the variance of the adaptive learning rate and beyond", the reason for warm-up)
    clip_eps: float = 0.2  # PPO ratio clip; precursor
    update_epochs: int = 4  # passes over each rollout; precursor
    num_minibatches: int = 32  # minibatches per epoch, split along the env axis (whole sequences); precursor
    ent_coef: float = 0.005  # entropy bonus weight; precursor
    leader_coef: float = 1.0  # weight of the leader head's cross-entropy (nats) beside the PPO loss, used
    # only with network.leader_head; chosen here, of the order of the value loss's weight
    vf_coef: float = 0.5  # value-loss weight; precursor
    max_grad_norm: float = 1.0  # global gradient-norm clip; precursor
    adam_eps: float = 1e-5  # Adam epsilon; precursor
    normalize_advantages: bool = True  # per minibatch; purejaxrl, brax
    reward_scaling: float = 0.01  # rewards are multiplied by this before GAE (brax's reward_scaling);
    # chosen here: Table I's distance term (-0.1 per paper length unit) makes per-step rewards of order
    # -40 far from the leader, and value targets of order 1e3 would swamp the shared encoder's gradient
    updates_per_call: int = 4  # K, PPO updates per jitted host call (host logs and checkpoints between
    # calls); chosen here (262 K env steps per call), not measured
    eval_every: int = 8  # host calls between greedy evaluations; chosen here
    eval_envs: int = 256  # envs (= episodes) per evaluation; chosen here: accuracy to +-3 % (1 sigma)
    checkpoint_every: int = 8  # host calls between checkpoints (one is also written at the end); chosen here
    network: NetworkConfig = NetworkConfig()

    def __post_init__(self):
        validate_ppo(self)

    @property
    def steps_per_update(self) -> int:
        return self.num_envs * self.rollout_length

    @property
    def num_updates(self) -> int:
        return self.total_steps // self.steps_per_update

    def with_overrides(self, overrides: Mapping[str, Any]) -> PPOConfig:
        """A validated copy; keys are field names, or ``network.<field>`` for the network block."""
        return ppo_from_dict(overrides, base=self)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _int_at_least(v: Any, minimum: int) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= minimum


def validate_ppo(cfg: PPOConfig) -> None:
    """Raise ValueError naming the first invalid field."""
    for name in ("num_envs", "rollout_length", "total_steps", "update_epochs", "num_minibatches",
                 "updates_per_call", "eval_every", "eval_envs", "checkpoint_every"):
        v = getattr(cfg, name)
        if not _int_at_least(v, 1):
            raise ValueError(f"ppo.{name}={v!r} is invalid: must be an integer >= 1")
    if not _int_at_least(warmup := cfg.lr_warmup_updates, 0):
        raise ValueError(f"ppo.lr_warmup_updates={warmup!r} is invalid: must be an integer >= 0")
    for name in ("lr_start", "lr_end", "clip_eps", "max_grad_norm", "adam_eps", "reward_scaling"):
        v = getattr(cfg, name)
        if not isinstance(v, int | float) or not v > 0:
            raise ValueError(f"ppo.{name}={v!r} is invalid: must be a number > 0")
    for name in ("ent_coef", "vf_coef", "leader_coef"):
        v = getattr(cfg, name)
        if not isinstance(v, int | float) or v < 0:
            raise ValueError(f"ppo.{name}={v!r} is invalid: must be a number >= 0")
    for name in ("gamma", "gae_lambda"):
        v = getattr(cfg, name)
        if not isinstance(v, int | float) or not 0 <= v <= 1:
            raise ValueError(f"ppo.{name}={v!r} is invalid: must be a number in [0, 1]")
    if cfg.num_envs % cfg.num_minibatches:
        raise ValueError(f"ppo.num_minibatches={cfg.num_minibatches} is invalid: must divide "
                         f"ppo.num_envs={cfg.num_envs} (minibatches split the env axis)")
    if cfg.total_steps < cfg.steps_per_update:
        raise ValueError(f"ppo.total_steps={cfg.total_steps} is invalid: must be at least one update "
                         f"(num_envs x rollout_length = {cfg.steps_per_update})")
    if not isinstance(cfg.network, NetworkConfig):
        raise ValueError(f"ppo.network must be a NetworkConfig, got {type(cfg.network).__name__}")


PRESETS: dict[str, PPOConfig] = {
    "paper": PPOConfig(),
    "fast": PPOConfig(
        num_envs=4096,  # chosen here for one H100 (see module docstring)
        rollout_length=128,  # chosen here (see module docstring)
        num_minibatches=8,  # 512 envs x 128 steps = 65 K samples each; chosen here
        updates_per_call=8,  # ~4 M env steps per host call; chosen here
        eval_every=4,  # host calls; chosen here
        checkpoint_every=4,  # host calls; chosen here
    ),
    "smoke": PPOConfig(
        num_envs=8,  # CPU tests
        rollout_length=16,  # CPU tests
        total_steps=8 * 16 * 4,  # four updates
        update_epochs=2,  # CPU tests
        num_minibatches=2,  # CPU tests
        updates_per_call=2,  # two host calls
        eval_every=1,  # every host call
        eval_envs=8,  # CPU tests
        checkpoint_every=1,  # every host call
        network=NetworkConfig(d_model=32, ssm_size=32, ssm_blocks=2, n_layers=1, n_buckets=256,
                              actor_hidden=(32, 16), critic_hidden=(32, 16)),  # CPU tests
    ),
}


def preset(name: str) -> PPOConfig:
    """The named preset; ValueError naming the valid ones otherwise."""
    if name not in PRESETS:
        raise ValueError(f"unknown ppo preset {name!r}: valid presets are {sorted(PRESETS)}")
    return PRESETS[name]


def ppo_from_dict(values: Mapping[str, Any], base: PPOConfig | None = None) -> PPOConfig:
    """A validated PPOConfig from flat keys (``"num_envs"``) and a ``network`` mapping or dotted
    ``network.<field>`` keys over ``base`` (the paper preset by default). Lists become tuples (JSON)."""
    base = base if base is not None else PPOConfig()
    top = {f.name for f in dataclasses.fields(PPOConfig)}
    net_fields = {f.name for f in dataclasses.fields(NetworkConfig)}
    flat: dict[str, Any] = {}
    net: dict[str, Any] = {}
    for key, v in values.items():
        if key == "network":
            if not isinstance(v, Mapping):
                raise ValueError(f"ppo block 'network' must be a mapping, got {type(v).__name__}")
            net.update(v)
        elif key.startswith("network."):
            net[key.split(".", 1)[1]] = v
        elif key in top:
            flat[key] = v
        else:
            raise ValueError(f"unknown ppo key {key!r}; valid keys: {sorted(top)}")
    unknown = sorted(set(net) - net_fields)
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in ppo block 'network'; valid keys: {sorted(net_fields)}")
    net = {k: tuple(v) if isinstance(v, list) else v for k, v in net.items()}
    network = dataclasses.replace(base.network, **net)
    return dataclasses.replace(base, **flat, network=network)
