"""``isli bench``: how fast the env, training, evaluation and the policy run on this machine, as JSON.

    isli bench --out bench.json [--quick | --profile cpu|gpu] [--sections env,train] [--max-seconds S]
               [--set FIELD=VALUE ...]

Sections (``--sections``; the first six by default, run in this order), one module each in
mjx_isli/benchmarks/:
  env      env steps/s of ``jax.vmap(env.step)`` over B envs, T steps scanned in one jit, per env model
           (``ENV_MODELS``: pointmass, mjx with the planar robot, wheels: mjx with mjx.robot=wheels), N
           and B: the real swarm controller, random prober actions, no resets; the planar and the
           wheels robot as a pair, their calls alternating, with the wheels' cost over the planar's.
  mjc      MuJoCo C (``mujoco.mj_step``, one thread) on the MJX backend's MJCF with the same drive-force
           law under random commands (physics only), and the ratio MJX / C.
  train    end-to-end PPO env steps/s per backend and preset (``Trainer.run`` calls after a warm-up call,
           updates included), split into the rollout (``collect_rollout`` alone, jitted) and the rest.
  eval     wall time of ``runner.make_runner`` over E full-length episodes with a baseline
           prober and a freshly initialised S5 prober, scaled to 10,000 episodes where fewer ran
           (``extrapolated``).
  latency  one greedy step of the paper-sized policy (``NetworkProber.policy_fn``), batch 1, on the CPU,
           and of its numpy export (``numpy_policy.NumpyPolicy``): the paper's flattened network at N = 6, and
           (``latency_networks``) the attention-pooled one at N = 6 and 30.
  flops    XLA's count of FLOPs and bytes per env step (act step, PPO update, point-mass env step), the
           device's measured float32 (default precision) and bf16 matmul rates and copy bandwidth.
  physics  the MJX backend's physics alone (no controller, no env) under random accelerations: env and
           physics steps/s and the contacts MJX evaluates (``--sections physics`` only).

Method (docs/PERFORMANCE.md): compile apart and first, warm up, then the median of repeats, each call
closed by ``block_until_ready``. A profile sizes the run (``PROFILES``): ``quick`` for this CPU and the
test (a minute or two), ``cpu``, and ``gpu`` (picked when a GPU is present, about four minutes);
``--set`` overrides one of its fields (``--set batch=[1024,4096]``). ``--max-seconds`` is a deadline:
no measurement starts after it (one that started runs to its end), and those left are recorded as
skipped. Lists of sizes are measured ends first (``profiles.coarse_to_fine``), so that a deadline cuts an
even spread. The JSON is rewritten atomically after every measurement, so an interrupted run keeps what
it measured, and an exception in one measurement is recorded in its place while the others still run.
"""


from __future__ import annotations

import dataclasses
import datetime
import math
import os
import platform
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

from mjx_isli.benchmarks import env, evaluation, flops, latency, mjc, physics, training
from mjx_isli.benchmarks.profiles import PROFILES, Measurement, Profile
from mjx_isli.benchmarks.summary import headline
from mjx_isli.records.atomic import write_json
from mjx_isli.records.provenance import code_identity

# section name -> its measurements under a profile, in the order they run
SECTIONS: dict[str, Callable[[Profile], Iterator[Measurement]]] = {
    "env": env.measurements, "mjc": mjc.measurements, "train": training.measurements,
    "eval": evaluation.measurements, "latency": latency.measurements, "flops": flops.measurements,
    "physics": physics.measurements,
}
DEFAULT_SECTIONS = ("env", "mjc", "train", "eval", "latency", "flops")


def _jsonable(x: Any) -> Any:
    """JSON-safe copy: numpy scalars to Python, tuples to lists, non-finite floats to None."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _portable_argv(argv: Sequence[str]) -> list[str]:
    """argv with the script's path made relative to the repository (no machine's paths in the JSON)."""
    root = Path(__file__).resolve().parents[2]
    script = Path(argv[0]).resolve() if argv else None
    if script is not None and script.is_relative_to(root):
        return [script.relative_to(root).as_posix(), *argv[1:]]
    return [Path(argv[0]).name, *argv[1:]] if argv else []


def detect_profile() -> str:
    """gpu where JAX finds a GPU, else cpu."""
    return "gpu" if jax.default_backend() in ("gpu", "cuda", "rocm") else "cpu"


def profile_with_overrides(name: str, overrides: dict[str, Any]) -> Profile:
    """The named profile with ``--set`` overrides (lists become tuples); ValueError on an unknown field."""
    if name not in PROFILES:
        raise ValueError(f"unknown bench profile {name!r}; valid profiles: {sorted(PROFILES)}")
    fields = {f.name for f in dataclasses.fields(Profile)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"unknown bench field(s) {unknown}; valid fields: {sorted(fields)}")
    return dataclasses.replace(PROFILES[name], **{k: tuple(v) if isinstance(v, list) else v
                                                  for k, v in overrides.items()})


def measure(items: Iterable[Measurement], deadline: float, rows: list[dict[str, Any]],
            flush: Callable[[], None]) -> None:
    """Run each measurement that starts before ``deadline`` (``time.monotonic``), the rest recorded as
    skipped; an exception recorded in its row, the next still run; ``flush`` after every row."""
    for label, fn in items:
        t0 = time.monotonic()
        if t0 >= deadline:
            rows.append({**label, "skipped": "time budget (--max-seconds)"})
            flush()
            continue
        try:
            row = {**label, **fn()}
        except Exception as e:  # recorded, and the run goes on
            row = {**label, "error": f"{type(e).__name__}: {e}"[:2000],
                   "traceback": traceback.format_exc(limit=6)[-4000:]}
        row["wall_s"] = time.monotonic() - t0
        rows.append(row)
        flush()


def status(rows: list[dict[str, Any]]) -> str:
    """ok; partial where a measurement failed or was skipped; error where every one failed."""
    errors = sum("error" in r for r in rows)
    skipped = sum("skipped" in r for r in rows)
    return "error" if errors and errors == len(rows) else "partial" if errors or skipped else "ok"


def run_bench(out: str, profile: Profile, sections: Sequence[str] = DEFAULT_SECTIONS,
              profile_name: str = "custom", arguments: dict[str, Any] | None = None) -> dict[str, Any]:
    """Measure ``sections`` under ``profile``; write the JSON to ``out`` as it goes. Returns the document.

    ``arguments`` (the parsed command line) is stored with the process's ``sys.argv``."""
    from mjx_isli.records.provenance import device_info, package_versions

    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        raise ValueError(f"unknown bench section(s) {unknown}; valid sections: {list(SECTIONS)}")
    sections = [s for s in SECTIONS if s in sections]
    t0 = time.monotonic()
    deadline = t0 + profile.max_seconds
    doc: dict[str, Any] = {
        "schema": "isli-bench/1",
        "created_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "argv": _portable_argv(sys.argv), "arguments": arguments,
        "profile_name": profile_name, "profile": dataclasses.asdict(profile), "sections_requested": sections,
        "device": {**device_info(), "devices": [str(d) for d in jax.devices()],
                   "local_device_count": jax.local_device_count()},
        "host": {"platform": platform.platform(), "processor": platform.processor(),
                 "cpu_count": os.cpu_count(), "python": sys.version.split()[0],
                 "load_average_1_5_15_min": list(os.getloadavg())},  # other work on the host skews timings
        "versions": package_versions(), "code": code_identity(), "complete": False, "sections": {},
    }

    def flush() -> None:
        write_json(out, _jsonable(doc), indent=1)

    flush()
    for name in sections:
        rows: list[dict[str, Any]] = []
        doc["sections"][name] = sec = {"status": "running", "results": rows}
        flush()
        t = time.monotonic()
        try:
            measure(SECTIONS[name](profile), deadline, rows, flush)
        except Exception as e:  # a failure outside any one measurement (none expected): keep going
            sec["error"] = f"{type(e).__name__}: {e}"[:2000]
        sec.update(status=status(rows), seconds=time.monotonic() - t)
        flush()
    doc["wall_s"] = time.monotonic() - t0
    try:
        doc["summary"] = headline(doc)
    except Exception as e:  # the measurements are on disk already; say why no summary
        doc["summary"] = {"error": f"{type(e).__name__}: {e}"}
    doc["complete"] = True
    flush()
    return doc
