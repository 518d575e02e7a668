"""The headline numbers of an ``isli bench`` report across its sections, the performance targets judged on
them (``TARGETS``), and the short table ``isli bench`` prints."""

from __future__ import annotations

from typing import Any

# Performance targets (docs/PERFORMANCE.md, "Targets"), one H100: (key, description, comparison, limit).
TARGETS = (
    ("train_pointmass_n6_fast", "training, point mass, N=6, fast preset, env steps/s", ">=", 2e6),
    ("train_mjx_n6_fast", "training, MJX, N=6, fast preset, env steps/s", ">=", 5e5),
    ("eval_pointmass_10k_s5", "eval 10,000 x 1024 steps, point mass, S5 prober, s", "<=", 30.0),
    ("eval_pointmass_10k_baseline", "eval 10,000 x 1024 steps, point mass, baseline prober, s", "<=", 30.0),
    ("eval_mjx_10k_s5", "eval 10,000 x 1024 steps, MJX, S5 prober, s", "<=", 120.0),
    ("mjx_n30_over_n6", "MJX cost per env step, N=30 / N=6 at the same batch (worst batch)", "<=", 5.0),
    ("policy_step_cpu_ms", "policy step, CPU, batch 1 (device-resident inputs), ms", "<=", 1.0),
    ("env_wheels_n6_b4096", "env, wheels robot, N=6, B=4096, env steps/s", ">=", 3e5),
    ("env_wheels_n6_b16384", "env, wheels robot, N=6, B=16384, env steps/s", ">=", 3e5),
)
# Targets of a CPU run (docs/PERFORMANCE.md, "The wheels robot against the planar one"), judged only where
# the bench ran on a CPU: the ratio of two rates of one run, so that the machine's speed and load cancel.
CPU_TARGETS = (
    ("wheels_over_planar_n6", "wheels robot's cost per env step / planar robot's, N=6, worst batch", "<=",
     1.5),
)


def _judge(targets, measured: dict[str, Any]) -> list[dict[str, Any]]:
    out = []
    for key, what, op, limit in targets:
        value = measured.get(key)
        met = None if value is None else (value >= limit if op == ">=" else value <= limit)
        out.append({"key": key, "what": what, "target": f"{op} {limit:g}", "measured": value, "met": met})
    return out


def ok_rows(doc: dict[str, Any], section: str) -> list[dict[str, Any]]:
    """The rows of ``section`` that measured something (neither an error nor skipped)."""
    rows = doc["sections"].get(section, {}).get("results", [])
    return [r for r in rows if "error" not in r and "skipped" not in r]


def headline(doc: dict[str, Any]) -> dict[str, Any]:
    """Headline numbers across sections: best env rates, MJX N=30/N=6 cost, MJX/C, training split and
    FLOP rate as a fraction of the measured matmul rate, eval times, latency; the performance targets."""
    s: dict[str, Any] = {}
    pairs = [r for r in ok_rows(doc, "env") if "models" in r]  # env.paired_throughput's rows
    env = [r for r in ok_rows(doc, "env") if "models" not in r] + [m for r in pairs
                                                                   for m in r["models"].values()]
    best: dict[str, dict[str, Any]] = {}
    for r in env:
        key = f"{r['backend']}_n{r['n_agents']}"
        if key not in best or r["env_steps_per_s"] > best[key]["env_steps_per_s"]:
            best[key] = {"env_steps_per_s": r["env_steps_per_s"], "batch": r["batch"]}
    s["env_best"] = best
    mjx = {(r["n_agents"], r["batch"]): r["env_steps_per_s"] for r in env if r["backend"] == "mjx"}
    n_lo, n_hi = (min(n for n, _ in mjx), max(n for n, _ in mjx)) if mjx else (None, None)
    ratio = {str(b): mjx[(n_lo, b)] / mjx[(n_hi, b)] for (n, b) in mjx if n == n_lo and (n_hi, b) in mjx
             and n_hi != n_lo}
    s["mjx_cost_ratio"] = {"n_small": n_lo, "n_large": n_hi, "by_batch": ratio}
    wheels = {(r["n_agents"], r["batch"]): r["env_steps_per_s"] for r in env if r["backend"] == "wheels"}
    # cost per env step, wheels / planar: a pair's own (alternating calls), else the two rows' rates
    over = {(n, b): mjx[(n, b)] / rate for (n, b), rate in wheels.items() if (n, b) in mjx}
    over.update({(r["n_agents"], r["batch"]): r["wheels_cost_over_planar"] for r in pairs})
    s["wheels_cost_over_planar"] = {f"n{n}_b{b}": v for (n, b), v in sorted(over.items())}
    wheels_n6 = [v for (n, _), v in over.items() if n == 6]
    c = {r["n_agents"]: r["env_steps_per_s"] for r in ok_rows(doc, "mjc")}
    s["mjx_over_c"] = {f"n{n}": {"best_mjx_batch": best[f"mjx_n{n}"]["batch"],
                                 "ratio": best[f"mjx_n{n}"]["env_steps_per_s"] / rate}
                       for n, rate in c.items() if f"mjx_n{n}" in best}
    flops = ok_rows(doc, "flops")
    peak = {r["dtype"]: r["flop_per_s"] for r in flops if r.get("what") == "matmul"}
    policy = {r["preset"]: r for r in flops if r.get("what") == "policy"}
    s["matmul_flop_per_s"] = peak
    s["copy_bytes_per_s"] = next((r["bytes_per_s"] for r in flops if r.get("what") == "copy"), None)
    train = {}
    for r in ok_rows(doc, "train"):
        row = {"env_steps_per_s": r["env_steps_per_s"], "rollout_env_steps_per_s":
               r["rollout"]["env_steps_per_s"], "rollout_fraction": r["rollout"]["fraction_of_update"]}
        per_step = policy.get(r["preset"], {}).get("train", {}).get("flops_per_env_step")
        if per_step:
            row["policy_flop_per_s"] = per_step * r["env_steps_per_s"]
            for dtype, rate in peak.items():
                row[f"fraction_of_{dtype}_matmul"] = row["policy_flop_per_s"] / rate
        train[f"{r['backend']}_{r['preset']}"] = row
    s["train"] = train
    s["eval_s_per_10k_episodes"] = {f"{r['backend']}_{r['prober_kind']}": r["s_per_10k_episodes"]
                                    for r in ok_rows(doc, "eval")}
    # keyed by platform, then "<pooling>_n<N>"; the target reads the paper's network at N = 6
    lat: dict[str, dict[str, float]] = {}
    numpy_lat: dict[str, dict[str, dict[str, float]]] = {}
    for r in ok_rows(doc, "latency"):
        key = f"{r.get('pooling', 'flatten')}_n{r.get('n_agents', 6)}"
        lat.setdefault(r["platform"], {})[key] = r["device_resident"]["median_ms"]
        if "numpy_deploy" in r:
            numpy_lat.setdefault(r["platform"], {})[key] = {k: r["numpy_deploy"][k]
                                                            for k in ("median_ms", "p90_ms")}
    s["policy_step_ms"] = lat
    s["policy_step_numpy_ms"] = numpy_lat
    s["policy_flops_per_env_step"] = {k: {"act": v["act"]["flops_per_env_step"],
                                          "update": v["update"]["flops_per_env_step"]}
                                      for k, v in policy.items()}
    measured = {
        "train_pointmass_n6_fast": train.get("pointmass_fast", {}).get("env_steps_per_s"),
        "train_mjx_n6_fast": train.get("mjx_fast", {}).get("env_steps_per_s"),
        "eval_pointmass_10k_s5": s["eval_s_per_10k_episodes"].get("pointmass_s5"),
        "eval_pointmass_10k_baseline": s["eval_s_per_10k_episodes"].get("pointmass_baseline"),
        "eval_mjx_10k_s5": s["eval_s_per_10k_episodes"].get("mjx_s5"),
        "mjx_n30_over_n6": max(ratio.values()) if ratio and (n_lo, n_hi) == (6, 30) else None,
        "policy_step_cpu_ms": lat.get("cpu", {}).get("flatten_n6"),
        "env_wheels_n6_b4096": wheels.get((6, 4096)),
        "env_wheels_n6_b16384": wheels.get((6, 16384)),
    }
    s["targets"] = _judge(TARGETS, measured)
    on_cpu = doc.get("device", {}).get("platform") == "cpu"
    s["cpu_targets"] = _judge(CPU_TARGETS, {"wheels_over_planar_n6": max(wheels_n6) if on_cpu and wheels_n6
                                            else None})
    return s


def _fmt(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.3g}"
    return str(x)


def table(doc: dict[str, Any]) -> str:
    """The short table printed last."""
    s = doc.get("summary", {})
    dev = doc["device"]
    lines = [f"isli bench: {dev['device_kind']} ({dev['platform']}) x{dev['device_count']}, profile "
             f"{doc['profile_name']}, {doc.get('wall_s', 0):.0f} s"]
    for name, sec in doc["sections"].items():
        rows = sec["results"]
        lines.append(f"  {name:8s} {sec['status']:8s} {len(rows)} rows, "
                     f"{sum('error' in r for r in rows)} errors, {sum('skipped' in r for r in rows)} skipped")
    for key, v in s.get("env_best", {}).items():
        lines.append(f"  env {key:16s} {_fmt(v['env_steps_per_s']):>9s} env steps/s (B={v['batch']})")
    for b, v in s.get("mjx_cost_ratio", {}).get("by_batch", {}).items():
        lines.append(f"  mjx cost N={s['mjx_cost_ratio']['n_large']}/N={s['mjx_cost_ratio']['n_small']} "
                     f"B={b}: {_fmt(v)}")
    for key, v in s.get("wheels_cost_over_planar", {}).items():
        lines.append(f"  wheels / planar cost per env step {key}: {_fmt(v)}")
    for key, v in s.get("mjx_over_c", {}).items():
        lines.append(f"  mjx / MuJoCo C {key}: {_fmt(v['ratio'])} (B={v['best_mjx_batch']})")
    for key, v in s.get("train", {}).items():
        frac = v.get("fraction_of_float32_matmul")
        lines.append(f"  train {key:14s} {_fmt(v['env_steps_per_s']):>9s} env steps/s, rollout "
                     f"{_fmt(v['rollout_fraction'])} of the time, {_fmt(frac)} of f32 matmul rate")
    for key, v in s.get("eval_s_per_10k_episodes", {}).items():
        lines.append(f"  eval {key:18s} {_fmt(v):>7s} s per 10k x 1024 steps")
    for platform_name, by_net in s.get("policy_step_ms", {}).items():
        for net, v in by_net.items():
            lines.append(f"  policy step batch 1, {net}, {platform_name}: {_fmt(v)} ms")
    for platform_name, by_net in s.get("policy_step_numpy_ms", {}).items():
        for net, v in by_net.items():
            lines.append(f"  policy step batch 1, {net}, numpy deploy ({platform_name}): "
                         f"{_fmt(v['median_ms'])} ms (p90 {_fmt(v['p90_ms'])})")
    for key, v in s.get("policy_flops_per_env_step", {}).items():
        lines.append(f"  FLOPs/env step {key}: act {_fmt(v['act'])}, update {_fmt(v['update'])}")
    for dtype, v in s.get("matmul_flop_per_s", {}).items():
        lines.append(f"  matmul {dtype}: {_fmt(v)} FLOP/s")
    for title, key in (("the performance targets are for one H100:", "targets"),
                       ("the CPU targets (ratios of one run):", "cpu_targets")):
        if s.get(key):
            lines.append(f"  {title}")
        for t in s.get(key, []):
            met = {True: "met", False: "NOT met", None: "not measured"}[t["met"]]
            lines.append(f"  target {t['key']:28s} {t['target']:>9s}  measured {_fmt(t['measured']):>9s}  "
                         f"{met}")
    return "\n".join(lines)
