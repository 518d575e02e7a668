"""Did training help? Evaluate a run's newest checkpoint and a freshly initialised network of the same
configuration on the same episodes (greedy actions), and write both summaries as JSON.

    python eval/untrained_vs_trained.py RUN_DIR EPISODES OUT.json

The untrained network is initialised from the run's own seed.
"""

from __future__ import annotations

import json
import sys

import jax

from mjx_isli.atomic import write_json
from mjx_isli.evaluate import checkpoint_env, evaluate
from mjx_isli.networks.actor_critic import init_params, make_network
from mjx_isli.ppo.config import ppo_from_dict
from mjx_isli.ppo.prober import NetworkProber, load_prober

FIELDS = ("accuracy", "accuracy_ci95", "return_mean", "return_std", "leader_mean_distance_last_half",
          "time_to_identification_s")
EVAL_SEED = 123  # episodes drawn apart from training's seeds


def main(run: str, episodes: int, out_path: str) -> None:
    meta, env = checkpoint_env(run)
    network = make_network(ppo_from_dict(meta["ppo"]).network, env.obs_low, env.obs_high, env.action_mode,
                           env.action_bins)
    fresh = init_params(network, jax.random.PRNGKey(meta["seed"]), n_rows=env.n_agents + 1)
    out = {"run_env_steps": meta["env_steps"], "run_updates": meta["update"], "episodes": episodes,
           "eval_seed": EVAL_SEED}
    for name, prober in (("untrained", NetworkProber(network, fresh, True, "untrained")),
                         ("trained", load_prober(run, env))):
        summary, _ = evaluate(env, prober, episodes, seed=EVAL_SEED)
        out[name] = {k: summary[k] for k in FIELDS}
        out["device"] = summary["device"]
        print(name, json.dumps(out[name]), flush=True)
    write_json(out_path, out)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3])
