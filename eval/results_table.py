"""Build eval/RESULTS.md from the committed result JSON files (nothing typed in by hand).

    python eval/results_table.py

Rows: every `isli rollout --json` file in eval/baselines/ and every `isli eval` summary in
eval/results/<model>/summary_*.json, with the command that regenerates it; the paper's row last.
"""

from __future__ import annotations

import glob
import json
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER_ROW = ("S5 + PPO, the paper (Bachoumas and Artemiadis 2025)", "point mass", 6, "RTX A5500", "0.957",
             "about 3000 (its units)", "0.97 (3000 / 3100)", "not reported", "500 M, about 3 h",
             "from the paper's text")


def _oracle_returns() -> dict[tuple[str, int], float]:
    out = {}
    for path in glob.glob(os.path.join(ROOT, "eval", "baselines", "*_oracle_n*.json")):
        with open(path) as f:
            s = json.load(f)
        out[(s["backend"], s["n_agents"])] = s["return_mean"]
    return out


def _training(model: str) -> str:
    meta_path = os.path.join(ROOT, "models", model, "meta.json")
    log_path = os.path.join(ROOT, "models", model, "metrics.jsonl")
    if not os.path.exists(meta_path):
        return ""
    with open(meta_path) as f:
        meta = json.load(f)
    wall = ""
    if os.path.exists(log_path):
        with open(log_path) as f:
            rows = [json.loads(x) for x in f if x.strip()]
        if rows:
            wall = f", {rows[-1]['wall_s'] / 60:.0f} min"
    return f"{meta['env_steps'] / 1e6:.1f} M{wall}"


def _row(s: dict, prober: str, command: str, training: str, oracle: dict) -> tuple:
    lo, hi = s["accuracy_ci95"]
    ref = oracle.get((s["backend"], s["n_agents"]))
    # a ratio to a negative oracle return (MJX: the contact-limited oracle ends below zero) means nothing
    ratio = f"{s['return_mean'] / ref:.2f}" if ref and ref > 0 else ("n/a (oracle < 0)" if ref else "")
    tti = s["time_to_identification_s"]
    leader = "" if s.get("leader") is None else f" (leader {s['leader']})"
    device = s["device"]["device_kind"] if isinstance(s.get("device"), dict) else "cpu"
    return (prober + leader, s["backend"], s["n_agents"], device,
            f"{s['accuracy']:.3f} [{lo:.3f}, {hi:.3f}]", f"{s['return_mean']:.0f}", ratio,
            f"{tti:.1f} s" if tti is not None else "", training, f"`{command}`")


def _load(*parts: str) -> dict | None:
    path = os.path.join(ROOT, *parts)
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def targets(oracle: dict) -> list[str]:
    """Issue 5's targets, each with the measured figure it is judged on (computed, not typed in)."""
    rows = []

    def add(what: str, measured: str, met: bool | None) -> None:
        rows.append(f"| {what} | {measured} | {'yes' if met else 'no' if met is not None else 'not run'} |")

    s5 = _load("eval", "results", "pointmass-n6", "summary_random.json")
    s5_l3 = _load("eval", "results", "pointmass-n6", "summary_leader3.json")
    ff = _load("eval", "results", "pointmass-n6-ff", "summary_random.json")
    for label, s in (("point mass N = 6, random leader: accuracy >= 0.97", s5),
                     ("point mass N = 6, leader = agent 3: accuracy >= 0.97", s5_l3)):
        add(label, f"{s['accuracy']:.4f} ({s['episodes']:,} episodes)" if s else "",
            s["accuracy"] >= 0.97 if s else None)
    if s5:
        ratio = s5["return_mean"] / oracle[("pointmass", 6)]
        add("point mass N = 6: return >= 0.97 x the oracle's", f"{ratio:.2f} x", ratio >= 0.97)
    models = sorted(os.listdir(os.path.join(ROOT, "eval", "results")))
    found = (_load("eval", "results", m, f) for m in models
             for f in ("summary_random.json", "summary_mjx_transfer.json"))
    mjx = [x for x in found if x and x["backend"] == "mjx"]
    best = max(mjx, key=lambda x: (x["episodes"], x["accuracy"]), default=None)  # the largest evaluation
    add("MJX N = 6: accuracy >= 0.95", f"{best['accuracy']:.4f} (point-mass prober, no MJX training)"
        if best and best.get("transfer") else (f"{best['accuracy']:.4f}" if best else ""),
        best["accuracy"] >= 0.95 if best else None)
    for n in (10, 20, 30):
        s = _load("eval", "results", f"pointmass-n{n}", "summary_random.json")
        add(f"point mass N = {n}: accuracy >= 0.90", f"{s['accuracy']:.4f}" if s else "",
            s["accuracy"] >= 0.90 if s else None)
    if s5 and ff:
        add("S5 beats feed-forward (N = 6): accuracy", f"{s5['accuracy']:.4f} vs {ff['accuracy']:.4f}",
            s5["accuracy"] > ff["accuracy"])
        add("S5 beats feed-forward (N = 6): time to identification",
            f"{s5['time_to_identification_s']:.1f} s vs {ff['time_to_identification_s']:.1f} s",
            s5["time_to_identification_s"] < ff["time_to_identification_s"])
    for h in ("front-runner", "centre", "probe-in-turn"):
        b = _load("eval", "baselines", f"pointmass_{h}_n6.json")
        if s5 and b:
            add(f"S5 beats {h} (N = 6): accuracy; time to identification",
                f"{s5['accuracy']:.3f} vs {b['accuracy']:.3f}; {s5['time_to_identification_s']:.1f} s vs "
                f"{b['time_to_identification_s']:.1f} s",
                s5["accuracy"] > b["accuracy"]
                and s5["time_to_identification_s"] < b["time_to_identification_s"])
    return ["## Targets (issue 5)", "",
            "Time to identification is the mean over identified episodes only, so a prober that identifies "
            "few episodes can still show a short one.", "",
            "| target | measured | met |", "| --- | --- | --- |", *rows, ""]


def main() -> None:
    oracle = _oracle_returns()
    rows = []
    for path in sorted(glob.glob(os.path.join(ROOT, "eval", "results", "*", "summary_*.json"))):
        model = os.path.basename(os.path.dirname(path))
        with open(path) as f:
            s = json.load(f)
        transfer = bool(s.get("transfer"))
        cmd = (f"isli eval --checkpoint models/{model} --backend {s['backend']} --n {s['n_agents']} "
               f"--episodes {s['episodes']} --seed {s['seed']}"
               + ("" if s.get("leader") is None else f" --leader {s['leader']}")
               + (" --transfer" if transfer else ""))
        label = model + (" (trained on point masses)" if transfer else "")
        rows.append(_row(s, label, cmd, _training(model), oracle))
    for path in sorted(glob.glob(os.path.join(ROOT, "eval", "baselines", "*.json"))):
        with open(path) as f:
            s = json.load(f)
        cmd = (f"isli rollout --backend {s['backend']} --policy {s['policy']} --n {s['n_agents']} "
               f"--episodes {s['episodes']} --seed {s['seed']} --json")
        rows.append(_row(s, s["policy"], cmd, "none (hand-written)", oracle))
    header = ("prober", "backend", "N", "device", "accuracy [95% CI]", "return", "return / oracle",
              "time to identification", "training (steps, time)", "command")
    lines = ["# Results", "",
             "Generated by `python eval/results_table.py` from the JSON files under eval/baselines/ and "
             "eval/results/. Accuracy: the argmax of softmax(interaction counts) at the episode's end is "
             "the leader (a tie is a miss). Return: Table I's weighted sum (distance term in the paper's "
             "length unit). Time to identification: first step from which the argmax stays on the leader, "
             "over identified episodes.", "",
             "Figures (`python eval/figures.py`): [training return](figures/training_return_n6.png) "
             "(paper Fig. 3: the S5 prober and the feed-forward ablation, seed 0 each), "
             "[prober distance to the leader vs the other agents, "
             "leader = agent 3, 10,000 episodes](figures/distance_histogram_pointmass-n6.png) (Fig. 4), "
             "[belief over one episode](figures/belief_pointmass-n6.png) (Fig. 5), "
             "[accuracy vs N](figures/accuracy_vs_n.png).", "",
             "| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    lines.append("| " + " | ".join(str(c) for c in PAPER_ROW) + " |")
    lines += ["", *targets(oracle)]
    with open(os.path.join(ROOT, "eval", "RESULTS.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
