"""eval/refresh_cpu.py: which files of a model it re-runs on the CPU, with which commands, in which order,
and that a run replaces each summary whole (the commands themselves are faked: no evaluation runs)."""

import json
import os
import shlex

import pytest

from mjx_isli.cli import build_parser
from mjx_isli.provenance import repeat_command

CPU = {"platform": "cpu", "device_kind": "cpu"}
GPU = {"platform": "gpu", "device_kind": "NVIDIA H100 80GB HBM3"}


def _summary(device, episodes=10000, seed=0, leader=None, sample=False, temperature=None, transfer=False,
             backend="pointmass"):
    return {"device": device, "episodes": episodes, "seed": seed, "leader": leader, "sample": sample,
            "temperature": temperature, "transfer": transfer, "backend": backend, "n_agents": 6}


def _write(root, relative, record):
    path = root / relative
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record))
    return str(path)


@pytest.fixture
def tree(tmp_path, repo_script, monkeypatch):
    """A repository with the files of model m: summaries on a GPU and on the CPU, pairings, ablations."""
    refresh = repo_script("eval/refresh_cpu.py")
    monkeypatch.setattr(refresh, "ROOT", str(tmp_path))
    (tmp_path / "models" / "m").mkdir(parents=True)
    (tmp_path / "models" / "m" / "meta.json").write_text("{}")
    r = "eval/results/m/"
    _write(tmp_path, r + "summary_random.json", _summary(GPU))
    _write(tmp_path, r + "summary_leader3.json", _summary(GPU, leader=3))
    _write(tmp_path, r + "summary_sampled.json", _summary(GPU, sample=True, temperature=1.0))
    _write(tmp_path, r + "summary_mjx_cpu.json", _summary(CPU, 1000, transfer=True, backend="mjx"))
    _write(tmp_path, r + "summary_cpu1000.json", _summary(CPU, 1000))
    _write(tmp_path, r + "summary_seed1.json", _summary(CPU, seed=1))
    _write(tmp_path, r + "summary_t2.json", _summary(CPU, sample=True, temperature=2.0, leader=3))

    def pairing(device, checkpoints, seeds, temperature=None, episodes=20000):
        return {"device": device, "checkpoints": checkpoints, "seeds": {s: {} for s in seeds},
                "pooled": {"episodes": episodes}, "temperature": temperature}

    pair = ["models/m", "models/ff"]
    _write(tmp_path, r + "paired_cpu.json", pairing(CPU, pair, "01"))
    _write(tmp_path, r + "paired_cpu_T1.json", pairing(CPU, pair, "23", 1.0))
    _write(tmp_path, r + "paired_gpu.json", pairing(GPU, pair, "01"))
    _write(tmp_path, "eval/results/x/paired_cpu.json", pairing(CPU, ["models/x", "models/y"], "0", None, 10))
    _write(tmp_path, "eval/ablations/memory_m.json", {"device": CPU, "episodes": 1000})
    _write(tmp_path, "eval/ablations/policy_entropy_m.json", {"device": CPU, "episodes": 500,
                                                              "probers": {"models/m": {}, "models/ff": {}}})
    _write(tmp_path, "eval/ablations/policy_entropy_x.json", {"device": CPU, "episodes": 500,
                                                              "probers": {"models/x": {}}})

    def swept(device, checkpoint):
        return {"device": device, "checkpoint": checkpoint, "prober": "ppo", "backend": "mjx", "n_agents": 6,
                "axes": {"mass": [0.7, 0.9]}, "episodes_per_point": 200, "seed": 0, "leader": None,
                "max_batch": 16384, "transfer": False, "sample": False}

    _write(tmp_path, r + "sweep_mass_cpu/sweep.json", swept(CPU, "models/m"))
    _write(tmp_path, r + "sweep_mass_gpu/sweep.json", swept(GPU, "models/m"))
    _write(tmp_path, "eval/results/x/sweep_mass/sweep.json", swept(CPU, "models/x"))
    return refresh, tmp_path


def test_only_the_cpu_sweeps_of_the_model_are_rebuilt(tree):
    refresh, root = tree
    assert [(" ".join(cmd), folder) for cmd, folder in refresh.sweep_jobs("m")] == [
        ("isli sweep --checkpoint models/m --backend mjx --n 6 --axis mass=0.7,0.9 --episodes 200 --seed 0 "
         "--max-batch 16384 --no-progress", str(root / "eval/results/m/sweep_mass_cpu"))]


def test_the_table_command_spells_out_every_setting():
    s = _summary(CPU, 1000, seed=2, leader=3, sample=True, temperature=2.0, transfer=True, backend="mjx")
    assert repeat_command("m", s) == ("isli eval --checkpoint models/m --backend mjx --n 6 --episodes 1000 "
                                      "--seed 2 --leader 3 --transfer --temperature 2")
    assert repeat_command("m", _summary(CPU)) == ("isli eval --checkpoint models/m --backend pointmass "
                                                  "--n 6 --episodes 10000 --seed 0")
    randomised = dict(_summary(CPU, backend="mjx"),
                      overrides=["randomise.mass=[0.7,1.2]", "mjx.sim_dt=0.005"])
    command = repeat_command("m", randomised)
    assert command.endswith(" --set 'randomise.mass=[0.7,1.2]' --set mjx.sim_dt=0.005")  # quoted for a shell
    args = build_parser().parse_args(shlex.split(command)[1:])
    assert args.set == ["randomise.mass=[0.7,1.2]", "mjx.sim_dt=0.005"] and args.backend == "mjx"


def test_summaries_gpu_first_then_in_the_cards_order(tree):
    refresh, _ = tree
    names = [os.path.basename(p) for p in refresh.summaries("m")]
    assert names == ["summary_random.json", "summary_sampled.json", "summary_leader3.json",  # on a GPU
                     "summary_seed1.json", "summary_cpu1000.json", "summary_t2.json", "summary_mjx_cpu.json"]


def test_only_the_cpu_files_are_rebuilt(tree):
    refresh, root = tree
    evals = {os.path.basename(path): " ".join(cmd) for cmd, path in refresh.eval_jobs("m")}
    assert set(evals) == {"summary_seed1.json", "summary_cpu1000.json", "summary_t2.json",
                          "summary_mjx_cpu.json"}
    assert evals["summary_mjx_cpu.json"] == ("isli eval --checkpoint models/m --backend mjx --n 6 --episodes "
                                             "1000 --seed 0 --transfer --no-progress")
    assert evals["summary_t2.json"].endswith("--leader 3 --temperature 2 --no-progress")
    r = "eval/results/m/"
    assert [" ".join(c) for c in refresh.script_jobs("m")] == [
        f"python eval/paired.py models/m models/ff 10000 0 1 {r}paired_cpu.json",
        f"python eval/paired.py models/m models/ff 10000 2 3 {r}paired_cpu_T1.json --temperature 1",
        "python eval/memory_ablation.py models/m 1000 eval/ablations/memory_m.json",
        "python eval/policy_entropy.py 500 eval/ablations/policy_entropy_m.json models/m models/ff"]
    card = refresh.report_jobs("m")[0]
    assert card[:5] == ["python", "eval/model_card.py", "models/m", "--eval", f"{r}summary_random.json"]
    assert len(card) == 4 + 7


def test_a_run_replaces_each_summary_whole(tree, monkeypatch):
    refresh, root = tree
    ran = []

    def fake(cmd):
        ran.append(cmd)
        if "--out" in cmd:
            out, seed = cmd[cmd.index("--out") + 1], cmd[cmd.index("--seed") + 1]
            names = ["sweep.json", "sweep.npz", "sweep.png"] if cmd[1] == "sweep" else ["summary.json"]
            for name in names:
                (root / out).joinpath(name).write_text(json.dumps({"new": seed}))

    monkeypatch.setattr(refresh, "_run", fake)
    assert refresh.main(["m", "--run"]) == 0
    assert json.loads((root / "eval/results/m/summary_seed1.json").read_text()) == {"new": "1"}
    assert json.loads((root / "eval/results/m/summary_random.json").read_text())["device"] == GPU  # kept
    assert len(ran) == 4 + 1 + 4 + 3 and ran[-1] == ["python", "eval/results_table.py"]
    for name in ("sweep.json", "sweep.npz", "sweep.png"):
        assert json.loads((root / "eval/results/m/sweep_mass_cpu" / name).read_text()) == {"new": "0"}
    assert json.loads((root / "eval/results/m/sweep_mass_gpu/sweep.json").read_text())["device"] == GPU
    assert not [p for p in os.listdir(root / "eval/results/m") if p.startswith(".refresh_")]


def test_a_failed_command_leaves_the_file_and_no_scratch(tree, monkeypatch):
    refresh, root = tree
    before = (root / "eval/results/m/summary_seed1.json").read_text()

    def fail(cmd):
        raise RuntimeError("evaluation failed")

    monkeypatch.setattr(refresh, "_run", fail)
    with pytest.raises(RuntimeError, match="evaluation failed"):
        refresh.main(["m", "--run"])
    assert (root / "eval/results/m/summary_seed1.json").read_text() == before
    assert not [p for p in os.listdir(root / "eval/results/m") if p.startswith(".refresh_")]


def test_an_unknown_model_is_refused_by_name(tree, capsys):
    refresh, _ = tree
    with pytest.raises(SystemExit):
        refresh.main(["nope"])
    assert "name='nope'" in capsys.readouterr().err
