"""Nothing lost, nothing mixed: run folders that hold one run, and logs that hold every host call once
however often a run is killed and resumed (ppo/runner.py, ppo/checkpoint.py; docs/RELIABILITY.md)."""

from __future__ import annotations

import json
import os
import shutil
import struct

import jax
import numpy as np
import pytest
from tensorboardX.proto import event_pb2

from mjx_isli.ppo import checkpoint
from mjx_isli.ppo.config import preset
from mjx_isli.ppo.cue_env import CueEnv
from mjx_isli.ppo.runner import run_meta, run_training
from mjx_isli.ppo.train import make_train

# 4 host calls of one update, a checkpoint after calls 2 and 4: calls 3 and 4 log before any checkpoint
CFG = preset("smoke").with_overrides({"network.n_buckets": 16, "total_steps": 8 * 16 * 4,
                                      "updates_per_call": 1, "checkpoint_every": 2, "eval_every": 2})


@pytest.fixture(scope="module")
def trainer():
    env = CueEnv(length=6)
    return make_train(env, CFG, env.spec)


@pytest.fixture(scope="module")
def full_run(trainer, tmp_path_factory):
    out = str(tmp_path_factory.mktemp("full"))
    return out, run_training(trainer, out, run_meta(trainer, "cue", None, seed=3), progress=False)


def _meta(trainer, seed=3):
    return run_meta(trainer, "cue", None, seed=seed)


def _metrics(folder):
    with open(os.path.join(folder, "metrics.jsonl")) as f:
        return [json.loads(line) for line in f]


def tensorboard_scalars(folder: str) -> dict[tuple[str, int], int]:
    """{(tag, step): how many times TensorBoard shows it} over the event files of ``folder``/tb, read as
    TensorBoard reads them: files in name (creation-time) order, and a session START at step s (a
    writer's purge_step) drops the events at steps >= s read before it."""
    seen: list[tuple[str, int]] = []
    for name in sorted(os.listdir(os.path.join(folder, "tb"))):
        with open(os.path.join(folder, "tb", name), "rb") as f:
            data = f.read()
        pos = 0
        while pos < len(data):  # TFRecord: u64 length, u32 crc, payload, u32 crc
            (length,) = struct.unpack_from("<Q", data, pos)
            event = event_pb2.Event.FromString(data[pos + 12:pos + 12 + length])
            pos += 16 + length
            if event.HasField("session_log") and event.session_log.status == event_pb2.SessionLog.START:
                seen = [(tag, step) for tag, step in seen if step < event.step]
            seen += [(v.tag, event.step) for v in event.summary.value]
    counts: dict[tuple[str, int], int] = {}
    for key in seen:
        counts[key] = counts.get(key, 0) + 1
    return counts


def test_a_fresh_run_refuses_a_folder_that_holds_a_run_unless_overwriting(trainer, full_run, tmp_path):
    full_dir, _ = full_run
    out = str(tmp_path / "reused")
    shutil.copytree(full_dir, out)
    before = sorted(os.listdir(out))
    with pytest.raises(ValueError, match=r"holds a run .*--resume .*--overwrite"):
        run_training(trainer, out, _meta(trainer, seed=1), progress=False)
    assert sorted(os.listdir(out)) == before  # nothing touched
    run_training(trainer, out, _meta(trainer, seed=1), max_seconds=0.0, progress=False, overwrite=True)
    assert [os.path.basename(p) for p in checkpoint.list_checkpoints(out)] == ["ckpt_000000001"]
    assert len(_metrics(out)) == 1  # the old run's lines went with it
    (tmp_path / "a_file").write_text("")
    with pytest.raises(ValueError, match="is a file"):
        run_training(trainer, str(tmp_path / "a_file"), _meta(trainer), progress=False)


def test_a_resume_refuses_a_fork_and_another_runs_folder(trainer, full_run, tmp_path):
    full_dir, _ = full_run
    older = checkpoint.list_checkpoints(full_dir)[0]  # update 2 of 4
    with pytest.raises(ValueError, match="newer than the resumed update 2"):
        run_training(trainer, full_dir, _meta(trainer), resume=older, progress=False)
    other = str(tmp_path / "other")
    run_training(trainer, other, _meta(trainer, seed=1), max_seconds=0.0, progress=False)
    with pytest.raises(ValueError, match="another run"):
        run_training(trainer, other, _meta(trainer), resume=older, progress=False)
    with pytest.raises(ValueError, match="--overwrite applies to a fresh run"):
        run_training(trainer, str(tmp_path / "new"), _meta(trainer), resume=older, overwrite=True)
    assert len(checkpoint.list_checkpoints(full_dir)) == 2 and len(_metrics(full_dir)) == 4


def test_pruning_keeps_to_its_own_run(trainer, full_run, tmp_path):
    _, runner = full_run
    for run, updates in (("a", range(5, 9)), ("b", range(1, 5))):
        for u in updates:
            checkpoint.save_checkpoint(str(tmp_path), runner, runner.train.params,
                                       dict(_meta(trainer), update=u, run_id=run), keep=2)
    kept = {os.path.basename(p): checkpoint.run_id(p) for p in checkpoint.list_checkpoints(str(tmp_path))}
    assert kept == {"ckpt_000000003": "b", "ckpt_000000004": "b",
                    "ckpt_000000007": "a", "ckpt_000000008": "a"}
    with pytest.raises(RuntimeError, match="another run"):
        checkpoint.save_checkpoint(str(tmp_path), runner, runner.train.params,
                                   dict(_meta(trainer), update=8, run_id="b"))


def test_kill_and_resume_logs_every_host_call_once(trainer, full_run, tmp_path):
    """What a kill after call 4 had logged but before its checkpoint leaves (ckpt 2, 4 lines, 4 calls of
    TensorBoard events, a line cut short, a temporary checkpoint folder), resumed: the uninterrupted run."""
    full_dir, full = full_run
    killed = str(tmp_path / "killed")
    shutil.copytree(full_dir, killed)
    shutil.rmtree(checkpoint.list_checkpoints(killed)[-1])
    os.makedirs(os.path.join(killed, checkpoint.TMP_PREFIX + "abc"))
    with open(os.path.join(killed, "metrics.jsonl"), "a") as f:
        f.write('{"env_steps": 6')
    resumed = run_training(trainer, killed, _meta(trainer), resume=killed, progress=False)
    for a, b in zip(jax.tree.leaves(resumed), jax.tree.leaves(full), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    steps = [line["env_steps"] for line in _metrics(killed)]
    assert steps == [line["env_steps"] for line in _metrics(full_dir)] == [128, 256, 384, 512]
    assert not [n for n in os.listdir(killed) if n.startswith(checkpoint.TMP_PREFIX)]
    shown = tensorboard_scalars(killed)
    assert set(shown) == set(tensorboard_scalars(full_dir)) and set(shown.values()) == {1}
