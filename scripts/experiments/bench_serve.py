"""The prober node's latency budget on this CPU: the NumPy policy's step and the node's whole tick (poses
in, command out, no transport), per call, as percentiles; with the policy's work per step (multiply-adds
and the bytes of weights it reads), from which docs/DEPLOY.md estimates a Raspberry Pi 4. Then the
served latency (``served_latency``, SERVED_ROWS): ``isli serve`` in a process of its own on loopback DDS,
fed a PoseArray stream stamped with the system clock, each command's arrival minus the stamp of the poses
it answers, for each way of ticking (``--tick timer`` and ``pose``, a stream at the rate and one three
times as fast).

    python scripts/experiments/bench_serve.py models/pointmass-n6 2000 results/bench/RUN-ID/bench_serve.json

Single-threaded as the robot would run it (OMP/OpenBLAS threads 1, set here before NumPy loads, and
inherited by the served process).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from mjx_isli.deploy import dds, serve  # noqa: E402
from mjx_isli.deploy.numpy_policy import NumpyPolicy, array_shapes  # noqa: E402
from mjx_isli.records.atomic import write_json  # noqa: E402
from mjx_isli.records.provenance import code_identity, cpu_device  # noqa: E402


def work_per_step(meta: dict[str, Any]) -> dict[str, int]:
    """Multiply-adds and bytes of float32 weights one step reads: every matrix once, the embedding table's
    N + 1 looked-up rows only (an attention-pooled export's token MLP runs once per agent)."""
    shapes = array_shapes(meta)
    rows, macs, weights = int(meta["n_agents"]) + 1, 0, 0
    for name, shape in shapes.items():
        size = int(np.prod(shape))
        if name == "embed.table":
            weights += rows * shape[1] * 4
            continue
        weights += size * 4
        if name.endswith(("kernel", ".b_bar", ".c")):
            per = rows - 1 if name.startswith("pool.token") else 1
            macs += size * per
    return {"macs": macs, "weight_bytes": weights}


def node_ticks(policy: NumpyPolicy, n_agents: int, steps: int) -> np.ndarray:
    """(steps,) s: the node's tick (every robot's pose taken, then one tick), the swarm drifting at random."""
    node = serve.ProberNode(policy, n_agents, log=lambda line: None)
    rng = np.random.default_rng(0)
    pos = rng.uniform(-1.0, 1.0, (n_agents + 1, 2))
    out = []
    for k in range(steps):
        pos += rng.normal(0.0, 0.01, pos.shape)
        t0 = time.perf_counter()
        for i, (x, y) in enumerate(pos):
            node.on_pose(i, 0.1 * k, float(x), float(y), (0.0, 0.0, 0.0, 1.0), 0.1 * k)
        node.tick(0.1 * k + 0.05)
        out.append(time.perf_counter() - t0)
    return np.asarray(out)


def ms(values: np.ndarray) -> dict[str, float]:
    """p50, p90, p99 and max of ``values`` (s) in ms."""
    out = {f"p{q}": float(1e3 * np.percentile(values, q)) for q in (50, 90, 99)}
    return out | {"max": float(1e3 * values.max())}


SERVED_ROWS = (("timer", 1), ("pose", 1), ("pose", 3))  # (--tick, pose rate over command rate)
SERVED_COMMANDS = 300  # commands timed a row; chosen here: 30 s at 10 Hz, the p90 from 30 above it
SERVED_WARMUP = 10  # commands answered before the timed ones (discovery, the first ticks); chosen here
SERVED_DOMAIN = 89  # the DDS domain of the measurement, loopback only; chosen here: no test's
SERVED_TOPIC = "/bench/poses"
SERVED_START_S = 60.0  # s (wall) the served process may take to answer its first poses; chosen here
SERVED_DRIFT = 0.002  # m, the s.d. of each robot's step between pose sets; chosen here: the swarm moves
SERVED_SLACK = 10  # stream periods a timed command may take on average before the row gives up; chosen here


def served_latency(export: str, n_agents: int, tick: str, rate_hz: float, pose_ratio: int, commands: int,
                   domain: int = SERVED_DOMAIN) -> dict[str, Any]:
    """Pose stamp to command arrival (ms percentiles) over loopback DDS on ``domain``: ``isli serve --tick
    TICK --rate RATE_HZ`` in a process of its own, fed PoseArrays at ``pose_ratio`` times the rate, each
    stamped with the system clock as it is written; a command's latency is this process's system clock
    when a WaitSet wakes on its TwistStamped minus that message's stamp (the newest pose stamp it was
    computed from), its first arrival only, ``commands`` of them after SERVED_WARMUP. With the served
    node's own measurements (``--stats-out``)."""
    from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet

    from mjx_isli.deploy import ros_msgs as m

    with tempfile.TemporaryDirectory() as folder:
        stats_out = os.path.join(folder, "serve.json")
        proc = subprocess.Popen([sys.executable, "-m", "mjx_isli.cli", "serve", "--export", export, "--n",
                                 str(n_agents), "--loopback", "--domain", str(domain), "--pose-array",
                                 SERVED_TOPIC, "--rate", repr(rate_hz), "--tick", tick, "--stats-out",
                                 stats_out], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            dp = dds.participant(domain, dds.LOOPBACK)
            poses_w = dds.writer(dp, SERVED_TOPIC, m.PoseArray)
            answers = dds.reader(dp, dds.CMD_STAMPED_TOPIC, m.TwistStamped)
            waitset = WaitSet(dp)
            condition = ReadCondition(answers, SampleState.Any | ViewState.Any | InstanceState.Any)
            waitset.attach(condition)
            latency = _stream(m, proc, poses_w, answers, waitset, n_agents, rate_hz * pose_ratio,
                              SERVED_WARMUP + commands)[SERVED_WARMUP:]
        finally:
            proc.terminate()
            _, err = proc.communicate(timeout=30)
        if proc.returncode != 0:
            raise RuntimeError(f"isli serve exited {proc.returncode}: {err.strip()[-400:]}")
        with open(stats_out) as f:
            node = json.load(f)
    keep = ("ticks", "policy_steps", "missed_deadlines", "compute_ms", "late_ms", "pose_age_ms")
    return {"tick": tick, "rate_hz": rate_hz, "pose_rate_hz": rate_hz * pose_ratio, "commands": len(latency),
            "latency_ms": ms(np.asarray(latency)), "node": {k: node[k] for k in keep}}


def _stream(m: Any, proc: subprocess.Popen, poses_w: Any, answers: Any, waitset: Any, n_agents: int,
            pose_rate_hz: float, count: int) -> list[float]:
    """Publish poses at ``pose_rate_hz`` and time ``count`` first answers (s), once the served process
    answers at all."""
    give_up = time.monotonic() + SERVED_START_S
    while not dds.take(answers):  # its zero commands: up and matched
        if proc.poll() is not None or time.monotonic() > give_up:
            raise RuntimeError(f"isli serve gave no command within {SERVED_START_S} s (exit {proc.poll()})")
        time.sleep(0.05)
    time.sleep(0.5)  # wall s: its reader matches this writer (discovery runs both ways)
    rng = np.random.default_rng(0)
    pos = rng.uniform(-1.0, 1.0, (n_agents + 1, 2))
    period, latency, answered = 1.0 / pose_rate_hz, [], set()
    due = time.monotonic()
    give_up = due + count * SERVED_SLACK * period
    while len(latency) < count:
        if time.monotonic() > give_up:
            raise RuntimeError(f"{len(latency)} of {count} commands answered in time")
        if time.monotonic() >= due:
            pos = np.clip(pos + rng.normal(0.0, SERVED_DRIFT, pos.shape), -1.0, 1.0)
            poses = [m.Pose(position=m.Point(x=float(x), y=float(y))) for x, y in pos]
            poses_w.write(m.PoseArray(header=m.Header(stamp=m.stamp(time.time()), frame_id=dds.FRAME_ID),
                                      poses=poses))
            due += period
        waitset.wait(max(1, int(1e9 * (due - time.monotonic()))))
        arrived = time.time()
        for msg in dds.take(answers):
            stamp = m.seconds(msg.header.stamp)
            if stamp > 0 and stamp not in answered:  # holds and zero commands repeat a stamp
                answered.add(stamp)
                latency.append(arrived - stamp)
    return latency


def measure(policy: NumpyPolicy, steps: int) -> dict[str, Any]:
    n = policy.n_agents
    serve.step_times(policy, n, 50)  # warm-up: caches, allocator
    return {"n_agents": n, "steps": steps, "policy_step_ms": ms(serve.step_times(policy, n, steps)),
            "node_tick_ms": ms(node_ticks(policy, n, steps)), **work_per_step(policy.meta)}


def main(model: str, steps: int, out_path: str) -> None:
    from mjx_isli.deploy.numpy_policy import export_policy

    with tempfile.TemporaryDirectory() as folder:
        export = os.path.join(folder, "policy.npz")
        export_policy(model, export)
        policy = NumpyPolicy.load(export)
        result = measure(policy, steps)
        result["served"] = [served_latency(export, policy.n_agents, tick, serve.RATE_HZ, ratio,
                                           SERVED_COMMANDS) for tick, ratio in SERVED_ROWS]
    result.update(model=model, argv=["python", "scripts/experiments/bench_serve.py", *sys.argv[1:]],
                  code=code_identity(),
                  device=cpu_device(), numpy=np.__version__, python=platform.python_version())
    write_json(out_path, result)
    print(f"policy step p50 {result['policy_step_ms']['p50']:.3f} ms, node tick p50 "
          f"{result['node_tick_ms']['p50']:.3f} ms; {result['macs']} multiply-adds, "
          f"{result['weight_bytes'] / 2**20:.2f} MiB of weights a step")
    for row in result["served"]:
        print(f"served, --tick {row['tick']}, poses at {row['pose_rate_hz']:g} Hz: pose stamp to command "
              f"p50 {row['latency_ms']['p50']:.2f} ms, p90 {row['latency_ms']['p90']:.2f} ms")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3])
