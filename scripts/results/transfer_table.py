"""The transfer table of docs/REFERENCE_ROBOT.md, from the committed records: each prober's accuracy on the
reference robot beside its accuracy on the model it was trained on, under the nominal and the deployed
loop (the suite's sim-to-sim gap).

    python scripts/results/transfer_table.py [--check]

Rewrites the block between ``<!-- BEGIN transfer -->`` and ``<!-- END transfer -->`` in
docs/REFERENCE_ROBOT.md (``--check``: exit 1, changing nothing, if the block is not what the records give).
Records are found by their fields (mjx_isli/records/layout.py), never by file name: ``isli gap`` records
(a row per prober, a cell per loop condition) and ``isli eval`` summaries (the nominal loop only, where
they set no ``loop.*`` field). A cell takes the record with the most episodes (then the latest path); the
own model is the prober's training backend and robot (its meta.json).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from mjx_isli.records import layout  # noqa: E402

DOC = ROOT / "docs" / "REFERENCE_ROBOT.md"
PROBERS = ("oracle", "models/pointmass-n6", "models/mjx-n6", "models/mjx-wheels-n6")  # the four
CONDITIONS = ("nominal", "deployed")


def training_model(prober: str) -> tuple[str, str | None] | None:
    """(backend, MJX robot or None) a checkpoint was trained on; None for a baseline."""
    if not prober.startswith("models/"):
        return None
    meta = json.loads((ROOT / prober / "meta.json").read_text())
    robot = ((meta.get("scenario") or {}).get("mjx") or {}).get("robot", "planar")
    return meta["backend"], robot if meta["backend"] == "mjx" else None


def is_current(prober: str, name: str | None) -> bool:
    """Whether a record's prober ``name`` is the checkpoint now at ``prober`` (its name ends with the update
    count of the checkpoint's meta.json: ppo-s5-736), so that a record of an earlier version, filed before
    the model was re-filed as its lineage (models/README.md), is not taken for it; a baseline by name."""
    if not prober.startswith("models/"):
        return name == prober
    meta = json.loads((ROOT / prober / "meta.json").read_text())
    return isinstance(name, str) and name.startswith("ppo-") and name.endswith(f"-{meta['update']}")


def _greedy_random_leader(record: dict) -> bool:
    """The table's episodes: greedy (no sampling), the leader drawn per episode, seed 0, no commit rule."""
    return (not record.get("sample") and record.get("leader") is None and record.get("seed") == 0
            and record.get("commit") is None)


def _robot_of(record: dict) -> str | None:
    for item in record.get("overrides") or []:
        if isinstance(item, str) and item.startswith("mjx.robot="):
            return item.split("=", 1)[1]
    return record.get("robot") or ("planar" if record.get("backend") == "mjx" else None)


def cells(records: list[tuple[str, dict]]) -> dict[tuple[str, str, str, str | None], tuple[dict, str]]:
    """(prober, condition, backend, robot) -> (cell: accuracy, accuracy_ci95, episodes, device; path)."""
    out: dict = {}

    def offer(key, cell, path):
        best = out.get(key)
        if best is None or (cell["episodes"], path) > (best[0]["episodes"], best[1]):
            out[key] = (cell, path)

    for path, rec in records:
        if not isinstance(rec, dict) or rec.get("n_agents") != 6 or not _greedy_random_leader(rec):
            continue
        device = layout_device(rec)
        name = layout.command_name(rec)
        if name == "gap":
            for row in rec.get("rows", []):
                if not is_current(row["source"], row.get("prober")):
                    continue
                for cond in CONDITIONS:
                    c = row["cells"].get(cond)
                    if c is not None:
                        offer((row["source"], cond, rec["backend"], _robot_of(rec)),
                              {"accuracy": c["accuracy"], "ci": c["accuracy_ci95"], "episodes": c["episodes"],
                               "device": device}, path)
        elif name == "eval" and "accuracy" in rec and not any(
                str(o).startswith(("loop.", "randomise.")) for o in rec.get("overrides") or []):
            source = (rec.get("checkpoint") or rec.get("prober") or "").rstrip("/")
            if source and is_current(source, rec.get("prober")):
                offer((source, "nominal", rec.get("backend"), _robot_of(rec)),
                      {"accuracy": rec["accuracy"], "ci": rec["accuracy_ci95"], "episodes": rec["episodes"],
                       "device": device}, path)
    return out


def layout_device(rec: dict) -> str:
    d = rec.get("device")
    if not isinstance(d, dict):
        return str(d)
    if d.get("platform") == "cpu":
        return f"{d.get('host_cores', '?')}-core {d.get('host_cpu', 'CPU')}" if d.get("host_cpu") else "CPU"
    return d.get("device_kind", "?")


def _fmt(entry: tuple[dict, str] | None, sources: list[str]) -> str:
    if entry is None:
        return "not run"
    cell, path = entry
    if path not in sources:
        sources.append(path)
    lo, hi = cell["ci"]
    return (f"{cell['accuracy']:.3f} [{lo:.3f}, {hi:.3f}] ({cell['episodes']:,}, "
            f"{cell['device']}) [{sources.index(path) + 1}]")


def table(records: list[tuple[str, dict]]) -> str:
    found, sources = cells(records), []
    lines = ["| prober | trained on | own model, nominal | own model, deployed | reference, nominal | "
             "reference, deployed |", "| --- | --- | --- | --- | --- | --- |"]
    for prober in PROBERS:
        own = training_model(prober)
        own_cells = ["(no training model)"] * 2 if own is None else [
            _fmt(found.get((prober, c, *own)), sources) for c in CONDITIONS]
        ref_cells = [_fmt(found.get((prober, c, "reference", None)), sources) for c in CONDITIONS]
        trained = "-" if own is None else own[0] + (f" ({own[1]})" if own[1] else "")
        lines.append(f"| `{prober}` | {trained} | " + " | ".join(own_cells + ref_cells) + " |")
    lines.append("")
    return "\n".join(lines + footnotes(sources)) + "\n"


def footnotes(sources: list[str]) -> list[str]:
    """The numbered source lines under a table, each but the last ending in a markdown line break."""
    return [f"[{k}] {path}" + ("  " if k < len(sources) else "") for k, path in enumerate(sources, 1)]


def rewrite_block(name: str, make_table, argv: list[str] | None, description: str) -> int:
    """A table script's command line: rewrite the block between ``<!-- BEGIN name -->`` and ``<!-- END
    name -->`` of docs/REFERENCE_ROBOT.md with ``make_table(layout.walk(ROOT))``, or with ``--check`` exit
    1, changing nothing, if it differs; exit 2 where the doc has no such block."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--check", action="store_true",
                   help="exit 1 if the doc's table is not what the records give")
    args = p.parse_args(argv)
    block = re.compile(rf"(<!-- BEGIN {name} -->\n).*?(<!-- END {name} -->)", re.S)
    text = DOC.read_text()
    if not block.search(text):
        print(f"{DOC.relative_to(ROOT)}: no <!-- BEGIN {name} --> ... <!-- END {name} --> block",
              file=sys.stderr)
        return 2
    new = block.sub(lambda m: m.group(1) + make_table(layout.walk(ROOT)) + m.group(2), text)
    if args.check:
        return 0 if new == text else 1
    DOC.write_text(new)
    return 0


def main(argv: list[str] | None = None) -> int:
    return rewrite_block("transfer", table, argv, __doc__.split("\n\n")[0])


if __name__ == "__main__":
    sys.exit(main())
