"""Re-run on this CPU every CPU evaluation filed for one shipped prober, and the reports that quote them.

    python eval/refresh_cpu.py pointmass-n6          # list the commands, in the order they would run
    python eval/refresh_cpu.py pointmass-n6 --run    # run them

When a new checkpoint replaces models/NAME, eval/ingest.py files the GPU evaluations that came with it,
but the CPU files under eval/ still describe the old parameters: the `isli eval` summaries
(eval/results/NAME/summary_*.json), the pairings that name models/NAME (eval/results/*/paired_*.json), the
memory ablation (eval/ablations/memory_NAME.json), the policy-entropy files that list it
(eval/ablations/policy_entropy_*.json) and its `isli sweep` folders (eval/results/*/sweep_*/). Each
command here is rebuilt from the file it replaces (its episodes, seeds, leader, backend, temperature,
grid), so the same file comes back with the new prober's figures. The device is the file's: a file
written on a GPU is left to eval/ingest.py. Then the model card (every summary filed for the model, those
on a GPU first: ``summaries``), the figures and eval/RESULTS.md.

Each `isli eval` writes into a scratch folder beside its file, whose summary.json then replaces the file
(os.replace; a sweep's three files likewise, its sweep.json last), and the scripts write atomically; so a
refresh stopped part way leaves every file whole, some new, the rest old: run it again. It is long on a
CPU: for the point-mass N = 6 prober, the CPU summaries' own wall times add to 32 minutes (21 of them for
1,000 MJX episodes), and each of its nine pairings runs both probers on 20,000 episodes, about 9 minutes
greedy and 14 sampled on this 2-core CPU by those summaries' times (10,000 episodes greedy: 145 to 172 s
for the S5 prober, 101 to 128 s for the feed-forward; sampled: 290 and 142 s), and its MJX sweep of 12
points x 200 episodes 41 minutes, so about three hours in all: run it in the background.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import shlex
import shutil
import subprocess
import sys
import tempfile

from mjx_isli.provenance import (
    ROOT,
    committed_sweeps,
    device_kind,
    paired_command,
    repeat_command,
    sweep_command,
)


def _load(path: str) -> dict:
    with open(path) as f:
        return json.load(f)


def _on_cpu(record: dict) -> bool:
    """Whether a result was computed on a CPU (``provenance.device_kind``)."""
    return device_kind(record) == "cpu"


def _rel(path: str) -> str:
    return os.path.relpath(path, ROOT)


def summaries(name: str) -> list[str]:
    """eval/results/NAME's `isli eval` summaries, in the model card's order: those computed on a GPU
    first, then those on a CPU; within each, on the prober's own backend before a transfer, a random
    leader before a fixed one, greedy before sampled (eval/ingest.py's order), more episodes first, then
    by seed and name."""
    def key(path: str) -> tuple:
        s = _load(path)
        return (_on_cpu(s), bool(s.get("transfer")), s.get("leader") is not None, bool(s.get("sample")),
                -s["episodes"], s["seed"], os.path.basename(path))

    return sorted(glob.glob(os.path.join(ROOT, "eval", "results", name, "summary_*.json")), key=key)


def eval_jobs(name: str) -> list[tuple[list[str], str]]:
    """(command, the file its summary.json replaces) for each CPU summary of eval/results/NAME."""
    jobs = []
    for path in summaries(name):
        s = _load(path)
        if _on_cpu(s):
            jobs.append((shlex.split(repeat_command(name, s)) + ["--no-progress"], path))
    return jobs


def sweep_jobs(name: str) -> list[tuple[list[str], str]]:
    """(command, the folder its files replace) for each CPU sweep of models/NAME
    (eval/results/*/sweep_*/sweep.json, ``provenance.sweep_command``)."""
    jobs = []
    for path, s in committed_sweeps(ROOT):
        if _on_cpu(s) and (s.get("checkpoint") or "").rstrip("/") == f"models/{name}":
            jobs.append((shlex.split(sweep_command(s)) + ["--no-progress"], os.path.dirname(path)))
    return jobs


def script_jobs(name: str) -> list[list[str]]:
    """The eval/ scripts' commands for the CPU pairings and ablations that name models/NAME, each writing
    the file it was rebuilt from."""
    checkpoint, py = f"models/{name}", "python"
    jobs = []
    for path in sorted(glob.glob(os.path.join(ROOT, "eval", "results", "*", "paired_*.json"))):
        p = _load(path)
        if _on_cpu(p) and checkpoint in p["checkpoints"]:
            jobs.append(shlex.split(paired_command(_rel(path), p)))
    memory = os.path.join(ROOT, "eval", "ablations", f"memory_{name}.json")
    if os.path.exists(memory) and _on_cpu(m := _load(memory)):
        jobs.append([py, "eval/memory_ablation.py", checkpoint, str(m["episodes"]), _rel(memory)])
    for path in sorted(glob.glob(os.path.join(ROOT, "eval", "ablations", "policy_entropy_*.json"))):
        e = _load(path)
        if _on_cpu(e) and checkpoint in e["probers"]:
            jobs.append([py, "eval/policy_entropy.py", str(e["episodes"]), _rel(path), *e["probers"]])
    return jobs


def report_jobs(name: str) -> list[list[str]]:
    """The model card (its hardware and training command kept from the current card), figures, table."""
    card = ["python", "eval/model_card.py", f"models/{name}", "--eval", *map(_rel, summaries(name))]
    return [card, ["python", "eval/figures.py"], ["python", "eval/results_table.py"]]


def _run(cmd: list[str]) -> None:
    """One command from the repository root; ``python`` is this interpreter and ``isli`` its package's."""
    argv = ([sys.executable, *cmd[1:]] if cmd[0] == "python"
            else [sys.executable, "-m", "mjx_isli.cli", *cmd[1:]] if cmd[0] == "isli" else cmd)
    subprocess.run(argv, check=True, cwd=ROOT)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("name", help="the model's folder under models/, e.g. pointmass-n6")
    ap.add_argument("--run", action="store_true", help="run the commands (default: list them)")
    args = ap.parse_args(argv)
    if not os.path.isfile(os.path.join(ROOT, "models", args.name, "meta.json")):
        ap.error(f"name={args.name!r}: no models/{args.name}/meta.json")
    evals, scripts, reports = eval_jobs(args.name), script_jobs(args.name), report_jobs(args.name)
    sweeps = sweep_jobs(args.name)
    if not args.run:
        for cmd, path in evals + sweeps:
            print(shlex.join(cmd), "  #", _rel(path))
        for cmd in scripts + reports:
            print(shlex.join(cmd))
        return 0
    for cmd, path in evals:
        scratch = tempfile.mkdtemp(prefix=".refresh_", dir=os.path.dirname(path))
        try:
            print("+", shlex.join(cmd), flush=True)
            _run(cmd + ["--out", scratch])
            os.replace(os.path.join(scratch, "summary.json"), path)
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
    for cmd, folder in sweeps:
        scratch = tempfile.mkdtemp(prefix=".refresh_", dir=os.path.dirname(folder))
        try:
            print("+", shlex.join(cmd), flush=True)
            _run(cmd + ["--out", scratch])
            for file in ("sweep.npz", "sweep.png", "sweep.json"):  # the table reads the json: last
                os.replace(os.path.join(scratch, file), os.path.join(folder, file))
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
    for cmd in scripts + reports:
        print("+", shlex.join(cmd), flush=True)
        _run(cmd)
    return 0


if __name__ == "__main__":
    sys.exit(main())
