"""``mjx_isli.deploy``: the numpy export acts as the JAX policy does, imports without JAX, and rejects bad
input by name. No timing is asserted."""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_isli import actions
from mjx_isli.cli import main
from mjx_isli.config import default_config
from mjx_isli.deploy import EXPORT_FORMAT, NumpyPolicy, export_arrays, export_policy
from mjx_isli.env import make_env
from mjx_isli.networks.actor_critic import NetworkConfig, init_params, make_network
from mjx_isli.ppo.prober import NetworkProber, load_prober

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODELS = {"s5": os.path.join(ROOT, "models", "pointmass-n6"),
          "ff": os.path.join(ROOT, "models", "pointmass-n6-ff")}
STEPS = 50  # control steps of the comparison rollout
RESET_AT = 30  # the env is reset here (first=True mid-rollout), so both policies must zero their state


@pytest.fixture(scope="module")
def env():
    return make_env(default_config(6))


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Both shipped checkpoints exported: kind -> (path of the .npz, the metadata export_policy returned)."""
    folder = tmp_path_factory.mktemp("export")
    out = {}
    for kind, model in MODELS.items():
        path = str(folder / f"{kind}.npz")
        out[kind] = path, export_policy(model, path)
    return out


def _rollout(env, prober: NetworkProber, policy: NumpyPolicy, seed: int = 0) -> dict:
    """Drive the env with the JAX prober's greedy actions; feed the numpy policy the same observations."""
    fn, step = jax.jit(prober.policy_fn), jax.jit(env.step)
    state = env.reset(jax.random.PRNGKey(seed))
    carry_j, carry_n, first = prober.init_carry(1), policy.reset(), True
    same, carry_err, actions_j = [], [], []
    for t in range(STEPS):
        if t == RESET_AT:
            state, first = env.reset(jax.random.PRNGKey(seed + 1)), True
        obs = np.asarray(state.obs)
        carry_j, a_j = fn(prober.params, carry_j, jnp.asarray(obs[None]), jnp.array([first]))
        carry_n, a_n = policy.step(carry_n, obs, first)
        a_j = np.asarray(a_j)[0]
        same.append(bool(np.array_equal(a_j, a_n)) and a_n.dtype == a_j.dtype)
        carry_err.append(max((float(np.abs(np.asarray(cj)[0] - cn).max()) for cj, cn in
                              zip(carry_j, carry_n, strict=True)), default=0.0))
        actions_j.append(a_j)
        state, first = step(state, a_j), False
    return {"same": np.asarray(same), "carry_err": np.asarray(carry_err), "actions": np.asarray(actions_j)}


@pytest.fixture(scope="module")
def rollouts(env, exported):
    return {kind: _rollout(env, load_prober(MODELS[kind], env), NumpyPolicy.load(path))
            for kind, (path, _) in exported.items()}


@pytest.mark.parametrize("kind", ["s5", "ff"])
def test_numpy_policy_acts_as_the_jax_policy_on_a_real_rollout(rollouts, kind):
    r = rollouts[kind]
    assert r["same"].mean() >= 0.98, np.flatnonzero(~r["same"])
    assert r["carry_err"].max() < 1e-4
    assert len({tuple(a) for a in r["actions"]}) > 1  # a policy that moves: the comparison means something


def test_export_metadata(exported):
    (path, meta), (_, ff) = exported["s5"], exported["ff"]
    with open(os.path.join(MODELS["s5"], "meta.json")) as f:
        ck = json.load(f)
    assert meta["format"] == EXPORT_FORMAT and meta["n_agents"] == 6 and meta["action_mode"] == "discrete"
    assert meta["source"]["env_steps"] == ck["env_steps"] and meta["source"]["backend"] == "pointmass"
    assert meta["source"]["update"] == ck["update"]
    np.testing.assert_allclose(meta["obs_low"], ck["obs_low"])
    np.testing.assert_allclose(meta["obs_high"], ck["obs_high"])
    assert meta["network"]["memory"] is True and meta["network"]["d_model"] == 256
    assert ff["network"]["memory"] is False
    assert np.allclose(meta["accel_bins"], np.asarray(actions.bin_values(default_config(6).prober)))
    with np.load(path, allow_pickle=False) as data:  # plain arrays: no pickles needed
        assert json.loads(str(data["meta"])) == meta
        assert all(data[k].dtype == np.float32 for k in data.files if k != "meta")
        assert "encoder.layers_4.lambda_bar" in data.files and not any("critic" in k for k in data.files)
    assert not [n for n in os.listdir(os.path.dirname(path)) if n.startswith(".tmp")]  # atomic write


def test_first_resets_the_carry(exported, env):
    policy = NumpyPolicy.load(exported["s5"][0])
    obs = [np.asarray(env.reset(jax.random.PRNGKey(k)).obs) for k in range(3)]
    carry = policy.reset()
    for o in obs[:2]:
        carry, _ = policy.step(carry, o, first=False)
    assert all(np.abs(x).max() > 0 for x in carry)
    from_used, a_used = policy.step(carry, obs[2], first=True)
    from_zero, a_zero = policy.step(policy.reset(), obs[2], first=True)
    kept, _ = policy.step(carry, obs[2], first=False)
    assert all(np.array_equal(x, y) for x, y in zip(from_used, from_zero, strict=True))
    assert np.array_equal(a_used, a_zero)
    assert not all(np.allclose(x, y) for x, y in zip(kept, from_zero, strict=True))


@pytest.mark.parametrize("mode, embedding", [("continuous", "coordinate"), ("discrete", "grid")])
def test_fresh_tiny_network_matches_in_both_action_modes(env, mode, embedding):
    """A fresh small network through ``export_arrays`` (no checkpoint): continuous actions and the
    coordinate embedding, which the shipped checkpoints do not use."""
    cfg = NetworkConfig(embedding=embedding, n_buckets=64, embed_dim=4, d_model=16, ssm_size=16,
                        ssm_blocks=2, n_layers=2, actor_hidden=(16,), critic_hidden=(16,))
    network = make_network(cfg, env.obs_low, env.obs_high, mode, env.action_bins)
    params = init_params(network, jax.random.PRNGKey(3), env.n_agents + 1)
    prober = NetworkProber(network, params, greedy=True, name="tiny")
    policy = NumpyPolicy(export_arrays(network, params, env.cfg, {"checkpoint": None}))
    fn = jax.jit(prober.policy_fn)
    rng = np.random.default_rng(0)
    carry_j, carry_n = prober.init_carry(1), policy.reset()
    for t in range(20):
        obs = (rng.uniform(-1.1, 1.1, env.obs_low.shape) * env.obs_high).astype(np.float32)  # edges too
        first = t in (0, 12)
        carry_j, a_j = fn(params, carry_j, jnp.asarray(obs[None]), jnp.array([first]))
        carry_n, a_n = policy.step(carry_n, obs, first)
        a_j = np.asarray(a_j)[0]
        assert a_n.dtype == a_j.dtype and a_n.shape == (2,)
        if mode == "discrete":
            assert np.array_equal(a_n, a_j), t
        else:
            np.testing.assert_allclose(a_n, a_j, atol=1e-5)
        for cj, cn in zip(carry_j, carry_n, strict=True):
            np.testing.assert_allclose(cn, np.asarray(cj)[0], atol=1e-4)


def test_accel_and_velocity_command_follow_the_env(exported, env):
    policy = NumpyPolicy.load(exported["s5"][0])
    cfg = env.cfg
    bins = np.arange(cfg.prober.action_bins)
    grid = np.stack(np.meshgrid(bins, bins), -1).reshape(-1, 2).astype(np.int32)
    want = np.asarray(jax.vmap(lambda a: actions.to_accel(a, cfg.prober, "discrete"))(grid))
    assert np.array_equal(np.stack([policy.accel(a) for a in grid]), want)
    # from rest near the arena centre, accelerating past the speed clip, then turning: the env's velocity
    step = jax.jit(env.step)
    state = env.reset(jax.random.PRNGKey(0))
    v, top = np.zeros(2, np.float32), 0.0
    for a in [[10, 10]] * 20 + [[10, 0]] * 5 + [[0, 5]] * 5:
        a = np.asarray(a, np.int32)
        state = step(state, a)
        v_env = np.asarray(state.pipeline_state.velocities)[-1]
        v = policy.velocity_command(v, a)
        np.testing.assert_allclose(v, v_env, atol=1e-6)
        top = max(top, float(np.linalg.norm(v)))
    assert np.isclose(top, cfg.prober.max_speed)  # the clip was reached and held


def test_numpy_policy_runs_without_jax(exported):
    path = exported["s5"][0]
    code = ("import sys, json; sys.modules['jax'] = None; sys.modules['flax'] = None\n"
            "import numpy as np\n"
            "from mjx_isli.deploy import NumpyPolicy\n"
            f"p = NumpyPolicy.load({path!r})\n"
            "c = p.reset()\n"
            "obs = np.zeros((7, 2)); obs[:6] = 0.3 * np.arange(12).reshape(6, 2) - 1.5\n"
            "c, a = p.step(c, obs, True)\n"
            "c, a = p.step(c, obs, False)\n"
            "assert 'jax' not in [m.split('.')[0] for m in sys.modules if sys.modules[m] is not None]\n"
            "print(json.dumps(a.tolist()))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert res.returncode == 0, res.stderr
    policy = NumpyPolicy.load(path)
    obs = np.zeros((7, 2))
    obs[:6] = 0.3 * np.arange(12).reshape(6, 2) - 1.5
    c, _ = policy.step(policy.reset(), obs, True)
    assert json.loads(res.stdout) == policy.step(c, obs, False)[1].tolist()


@pytest.mark.parametrize("obs_shape, field", [((6, 2), "obs has shape"), ((1, 7, 2), "obs has shape")])
def test_bad_observation_names_the_field(exported, obs_shape, field):
    policy = NumpyPolicy.load(exported["s5"][0])
    with pytest.raises(ValueError, match=field):
        policy.step(policy.reset(), np.zeros(obs_shape), True)


def test_bad_step_inputs_name_the_field(exported):
    policy = NumpyPolicy.load(exported["s5"][0])
    obs = np.zeros((7, 2))
    with pytest.raises(ValueError, match="non-finite"):
        policy.step(policy.reset(), np.full((7, 2), np.nan), True)
    with pytest.raises(ValueError, match="carry must be a tuple of 5"):
        policy.step(policy.reset()[:4], obs, True)
    with pytest.raises(ValueError, match=r"carry\[2\] must be a complex64"):
        carry = policy.reset()
        policy.step((*carry[:2], np.zeros(128, np.float64), *carry[3:]), obs, True)
    with pytest.raises(ValueError, match="first must be a bool"):
        policy.step(policy.reset(), obs, np.ones(1, bool))


def test_files_that_are_not_exports_are_rejected_by_name(exported, tmp_path):
    text = tmp_path / "notes.npz"
    text.write_text("not an archive")
    with pytest.raises(ValueError, match="not an isli policy export"):
        NumpyPolicy.load(str(text))
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(ValueError, match="no 'meta' entry"):
        NumpyPolicy.load(str(other))
    with np.load(exported["s5"][0], allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["meta"]))
    with pytest.raises(ValueError, match="format=99"):
        NumpyPolicy({**arrays, "meta": np.array(json.dumps({**meta, "format": 99}))})
    with pytest.raises(ValueError, match="meta field 'ctrl_dt' is missing"):
        partial = {k: v for k, v in meta.items() if k != "ctrl_dt"}
        NumpyPolicy({**arrays, "meta": np.array(json.dumps(partial))})
    with pytest.raises(ValueError, match="array 'encoder.layers_3.c' is missing"):
        NumpyPolicy({k: v for k, v in arrays.items() if k != "encoder.layers_3.c"})
    with pytest.raises(ValueError, match=r"array 'actor.dense_0.kernel' is float32\[256, 127\]"):
        NumpyPolicy({**arrays, "actor.dense_0.kernel": arrays["actor.dense_0.kernel"][:, :127]})


def test_cli_export_and_its_errors(tmp_path, capsys):
    out = tmp_path / "sub" / "policy.npz"
    assert main(["export", "--checkpoint", MODELS["ff"], "--out", str(out)]) == 0
    assert "feed-forward policy, N=6" in capsys.readouterr().out
    assert NumpyPolicy.load(str(out)).meta["network"]["memory"] is False
    assert main(["export", "--checkpoint", str(tmp_path / "none"), "--out", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--checkpoint" in err[0] and not (tmp_path / "x.npz").exists()


def test_bench_latency_reports_the_numpy_policy():
    from mjx_isli import bench

    row = bench.policy_latency(jax.devices("cpu")[0], calls=5, network_preset="smoke")
    assert set(row) >= {"device_resident", "numpy_io", "numpy_deploy"}
    deploy = row["numpy_deploy"]
    assert all(np.isfinite(deploy[k]) and deploy[k] > 0 for k in ("median_ms", "p90_ms"))
    doc = {"device": {"device_kind": "cpu", "platform": "cpu", "device_count": 1}, "profile_name": "test",
           "sections": {"latency": {"status": "ok", "results": [{"platform": "cpu", **row}]}}}
    doc["summary"] = bench.summarise(doc)
    assert doc["summary"]["policy_step_numpy_ms"]["cpu"]["median_ms"] == row["numpy_deploy"]["median_ms"]
    assert "numpy deploy (cpu)" in bench.table(doc)
