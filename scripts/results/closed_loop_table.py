"""The closed loop's headline table of docs/REFERENCE_ROBOT.md, from the committed records: on the lab's
robots (the reference robot of one hidden seed under the deployed loop) the point-mass prober, the wheels
prober as shipped and the wheels prober retrained around the fit, each beside its accuracy on its own
training model under the deployed loop; the gap between the two, the fraction of the point-mass prober's
gap that each closes, and each against the shipped wheels prober on the episodes both played (McNemar).

    python scripts/results/closed_loop_table.py [--check]

Rewrites the block between ``<!-- BEGIN closed-loop -->`` and ``<!-- END closed-loop -->`` (``--check``:
exit 1, changing nothing, if it is not what the records give). The lab's cells are the ``isli eval``
summaries under results/closed-loop/ (scripts/gpu/gpu_closed_loop.sh) with their episodes.npz; every cell
of one hidden seed plays episodes 0, 1, ... of seed 0, so two cells pair on their common first episodes.
The own-model cells are the transfer table's (scripts/results/transfer_table.py: the record with the most
episodes), and for a fine-tune that the transfer table does not list, its own closed-loop gap record.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts" / "results"))

import transfer_table  # noqa: E402

from mjx_isli.evaluation import stats  # noqa: E402

RUNS = ROOT / "results" / "closed-loop"
PROBERS = ("models/pointmass-n6", "models/mjx-wheels-n6", "models/mjx-wheels-n6-fitted")
BASELINE = "models/pointmass-n6"  # whose gap the others close
PAIRED_WITH = "models/mjx-wheels-n6"  # the shipped wheels prober


def _relative(path: Path) -> str:
    """``path`` relative to the repository where it is inside it (the committed records)."""
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def hidden_seed(rec: dict) -> int | None:
    for item in rec.get("overrides") or []:
        if isinstance(item, str) and item.startswith("reference.hidden_seed="):
            return int(item.split("=", 1)[1])
    return None


def lab_cells(runs: Path = RUNS) -> dict[tuple[int, str], tuple[dict, np.ndarray, str]]:
    """(hidden seed, prober) -> (summary, identified (E,) bool, path) of every lab cell; the most episodes
    wins where a prober has several."""
    out: dict = {}
    for path in sorted(runs.glob("*/*/summary.json")):
        rec = json.loads(path.read_text())
        seed = hidden_seed(rec)
        if rec.get("backend") != "reference" or seed is None or rec.get("seed") != 0:
            continue
        hits = np.load(path.parent / "episodes.npz")["identified"].astype(bool)
        key = (seed, rec["checkpoint"].rstrip("/"))
        if key not in out or rec["episodes"] > out[key][0]["episodes"]:
            out[key] = (rec, hits, _relative(path))
    return out


def own_cell(prober: str, found: dict, runs: Path = RUNS) -> tuple[dict, str] | None:
    """The prober's own-model cell under the deployed loop (transfer_table.cells), else its row of a
    closed-loop own-model gap record."""
    own = transfer_table.training_model(prober)
    cell = found.get((prober, "deployed", *own)) if own else None
    if cell is not None:
        return cell
    best = None
    for path in sorted(runs.glob("*/own/gap.json")):
        rec = json.loads(path.read_text())
        for row in rec.get("rows", []):
            c = row["cells"].get("deployed")
            better = c and (best is None or c["episodes"] > best[0]["episodes"])
            if row["source"].rstrip("/") == prober and better:
                best = ({"accuracy": c["accuracy"], "ci": c["accuracy_ci95"], "episodes": c["episodes"],
                         "device": transfer_table.layout_device(rec)}, _relative(path))
    return best


def _cite(path: str, sources: list[str]) -> int:
    if path not in sources:
        sources.append(path)
    return sources.index(path) + 1


def table(records: list[tuple[str, dict]], runs: Path = RUNS) -> str:
    found, labs, sources = transfer_table.cells(records), lab_cells(runs), []
    lines = []
    for seed in sorted({s for s, _ in labs}):
        lines += [f"The lab of `reference.hidden_seed={seed}`, deployed loop:", "",
                  "| prober | own model, deployed | the lab | gap | of the point-mass gap closed | "
                  "against the shipped wheels prober |", "| --- | --- | --- | --- | --- | --- |"]
        own_cells = {prober: own_cell(prober, found, runs) for prober in PROBERS}
        gaps = {prober: own[0]["accuracy"] - labs[(seed, prober)][0]["accuracy"]
                for prober, own in own_cells.items() if own is not None and (seed, prober) in labs}
        for prober in PROBERS:
            lab, own = labs.get((seed, prober)), own_cells[prober]
            if lab is None:
                continue
            rec, hits, path = lab
            lo, hi = rec["accuracy_ci95"]
            lab_txt = (f"{rec['accuracy']:.3f} [{lo:.3f}, {hi:.3f}] ({rec['episodes']:,}, "
                       f"{transfer_table.layout_device(rec)}) [{_cite(path, sources)}]")
            own_txt = "not run" if own is None else (
                f"{own[0]['accuracy']:.3f} ({own[0]['episodes']:,}, {own[0]['device']}) "
                f"[{_cite(own[1], sources)}]")
            gap = gaps.get(prober)
            gap_txt = "-" if gap is None else f"{100 * gap:+.1f} pt"
            base = gaps.get(BASELINE)
            closed = ("-" if gap is None or base is None or prober == BASELINE or base <= 0
                      else f"{(base - gap) / base:.0%}")
            paired = "-"
            other = labs.get((seed, PAIRED_WITH))
            if other is not None and prober != PAIRED_WITH:
                k = min(len(hits), len(other[1]))
                only_here, only_there = stats.discordant(hits[:k], other[1][:k])
                paired = (f"{100 * (hits[:k].mean() - other[1][:k].mean()):+.1f} pt on {k} episodes, "
                          f"p = {stats.mcnemar_exact(only_here, only_there):.2g}")
            lines.append(f"| `{prober}` | {own_txt} | {lab_txt} | {gap_txt} | {closed} | {paired} |")
        lines.append("")
    return "\n".join(lines + transfer_table.footnotes(sources)) + "\n"


def main(argv: list[str] | None = None) -> int:
    return transfer_table.rewrite_block("closed-loop", table, argv, __doc__.split("\n\n")[0])


if __name__ == "__main__":
    sys.exit(main())
