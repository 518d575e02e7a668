"""`isli train --distributed`: two processes (jax.distributed over gloo, 2 fake CPU devices each) train as
one 4-device run, stopped after one host call and resumed, against one process on 4 devices run through.

Process 0 alone writes the checkpoints and logs; the env state, split over both processes' devices, is
gathered for the checkpoint and placed again over them on resume.
"""

import json
import os
import socket
import subprocess
import sys

import jax
import numpy as np
import pytest
from flax import serialization

from mjx_isli.ppo import checkpoint

SMOKE = ["--preset", "smoke", "--set", "episode.length=24", "--no-progress"]  # 4 updates, 2 per host call


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _start(args: list[str], devices: int) -> subprocess.Popen:
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}", JAX_PLATFORMS="cpu")
    return subprocess.Popen([sys.executable, "-m", "mjx_isli.cli", "train", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait(procs: list[subprocess.Popen]) -> list[str]:
    outs = []
    for proc in procs:
        out, err = proc.communicate(timeout=900)
        assert proc.returncode == 0, err[-4000:]
        outs.append(out)
    return outs


def _distributed(out: str, extra: list[str]) -> list[subprocess.Popen]:
    cluster = ["--distributed", "--coordinator", f"localhost:{_free_port()}", "--num-processes", "2"]
    return [_start(["--out", out, *cluster, "--process-id", str(i), *extra], devices=2) for i in range(2)]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    ref, dist = str(tmp_path_factory.mktemp("one_process")), str(tmp_path_factory.mktemp("two_processes"))
    first = [_start(["--out", ref, *SMOKE], devices=4), *_distributed(dist, [*SMOKE, "--max-minutes", "0"])]
    _wait(first)
    stopped = checkpoint.list_checkpoints(dist)
    outs = _wait(_distributed(dist, ["--resume", dist, "--no-progress"]))
    return ref, dist, stopped, outs


def test_the_two_processes_stop_after_one_call_and_resume_to_the_end(runs):
    ref, dist, stopped, outs = runs
    assert [os.path.basename(p) for p in stopped] == ["ckpt_000000002"]
    assert all("updates 4 / 4" in out for out in outs)
    assert [os.path.basename(p) for p in checkpoint.list_checkpoints(dist)] == [
        os.path.basename(p) for p in checkpoint.list_checkpoints(ref)]
    assert not [n for n in os.listdir(dist) if n.startswith(".tmp_ckpt_")]


def test_process_zero_alone_logs(runs):
    ref, dist, _, _ = runs
    with open(os.path.join(ref, "metrics.jsonl")) as f:
        one = [json.loads(x) for x in f]
    with open(os.path.join(dist, "metrics.jsonl")) as f:
        two = [json.loads(x) for x in f]
    assert [r["env_steps"] for r in two] == [r["env_steps"] for r in one] == [256, 512]  # one line per call


def test_two_processes_train_as_one_process_on_as_many_devices(runs):
    ref, dist, _, _ = runs
    meta = checkpoint.load_meta(ref)
    assert checkpoint.load_meta(dist)["update"] == meta["update"] == 4
    final = [checkpoint.list_checkpoints(d)[-1] for d in (ref, dist)]
    one, two = (_params(os.path.join(path, "params.msgpack")) for path in final)
    assert jax.tree.structure(one) == jax.tree.structure(two) and len(jax.tree.leaves(one)) > 4
    for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(two), strict=True):
        # the gradient all-reduce runs through gloo in another order: equal up to float32 rounding
        np.testing.assert_allclose(b, a, rtol=2e-4, atol=2e-6)


def _params(path: str) -> dict:
    with open(path, "rb") as f:
        return serialization.msgpack_restore(f.read())
