"""scripts/results/closed_loop_table.py: the closed loop's table in docs/REFERENCE_ROBOT.md is what the
committed records give, and it pairs the lab's cells on their common episodes."""

import json

import numpy as np


def test_the_doc_holds_the_table_the_records_give(repo_script):
    assert repo_script("scripts/results/closed_loop_table.py").main(["--check"]) == 0


def test_cells_pair_on_their_common_first_episodes(repo_script, tmp_path):
    table = repo_script("scripts/results/closed_loop_table.py")
    run = tmp_path / "2026-12-25-0123456"
    for name, hits in (("pm", [1, 0, 0, 1, 1, 1]), ("wheels", [1, 1, 1, 1])):
        cell = run / f"reference_{name}"
        cell.mkdir(parents=True)
        source = {"pm": "models/pointmass-n6", "wheels": "models/mjx-wheels-n6"}[name]
        rec = {"backend": "reference", "seed": 0, "overrides": ["reference.hidden_seed=3"],
               "checkpoint": source, "episodes": len(hits), "accuracy": float(np.mean(hits)),
               "accuracy_ci95": [0.0, 1.0], "device": {"platform": "cpu", "host_cpu": "X", "host_cores": 2}}
        (cell / "summary.json").write_text(json.dumps(rec))
        np.savez(cell / "episodes.npz", identified=np.array(hits, bool))
    cells = table.lab_cells(tmp_path)
    assert set(cells) == {(3, "models/pointmass-n6"), (3, "models/mjx-wheels-n6")}
    text = table.table([], tmp_path)
    assert "-50.0 pt on 4 episodes, p = 0.5" in text  # the first 4 of pm's 6 against wheels' 4
